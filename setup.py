from glob import glob

from setuptools import find_packages, setup

package_name = 'psomdp_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['psomdp_core', 'psomdp_core.*', 'psomdp_ros']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + ['config/psomdp.rviz']),
        ('share/' + package_name + '/config/maps', glob('config/maps/*.yaml')),
        ('share/' + package_name + '/config/maps/occupancy', glob('config/maps/occupancy/*')),
    ],
    install_requires=[
        'setuptools', 'numpy', 'scipy', 'PyYAML', 'matplotlib', 'pillow', 'threadpoolctl'
    ],
    extras_require={'cluster': ['dask~=2026.11.0', 'distributed~=2026.11.0']},
    zip_safe=True,
    maintainer='psomdp maintainers',
    maintainer_email='maintainers@psomdp.org',
    description='Exact planning under periodic observations (PSO-MDP) for ROS 2.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'psomdp = psomdp_core.tools.cli:main',
            'rover_planner = psomdp_ros.rover_planner:main',
            'satellite_checkin = psomdp_ros.satellite_checkin:main',
        ],
    },
)
