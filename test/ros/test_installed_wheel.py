"""
A plain install (a wheel, no colcon, not editable) finds its default map from any directory.

setup.py installs the maps, parameter files and RViz config to ``<prefix>/share/psomdp_ros``;
without an ament index the nodes look there (psomdp_ros.map_loading.package_share). The test
builds the wheel from a copy of the sources, installs it into a fresh venv that sees the
project venv's packages for the dependencies, and starts a node from another directory.
"""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import sysconfig

from common import REPO_ROOT

SOURCES = (
    'setup.py',
    'setup.cfg',
    'package.xml',
    'resource',
    'config',
    'psomdp_core',
    'psomdp_ros',
)


def built_wheel(directory: Path) -> Path:
    """Return the wheel built from a copy of the sources setup.py reads."""
    source = directory / 'source'
    source.mkdir()
    for name in SOURCES:
        if (REPO_ROOT / name).is_dir():
            ignore = shutil.ignore_patterns('__pycache__')
            shutil.copytree(REPO_ROOT / name, source / name, ignore=ignore)
        else:
            shutil.copy2(REPO_ROOT / name, source / name)
    wheels = directory / 'dist'
    # As `pip install .` builds it: in an isolated environment with the build requirements
    # (setuptools, wheel) from pip's cache; the project venv keeps its editable install as is.
    command = [
        *(sys.executable, '-m', 'pip', 'wheel', '--quiet', '--no-deps'),
        *('--wheel-dir', str(wheels), str(source)),
    ]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    [wheel] = wheels.glob('psomdp_ros-*.whl')
    return wheel


def fresh_venv(directory: Path, wheel: Path) -> Path:
    """Return the prefix of a new venv with ``wheel`` installed; its dependencies are ours."""
    prefix = directory / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(prefix)], check=True)
    python = prefix / 'bin' / 'python'
    install = [
        *(sys.executable, '-m', 'pip', '--python', str(python), 'install', '--quiet'),
        *('--no-deps', '--no-index', str(wheel)),
    ]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    site_packages = subprocess.run(
        [str(python), '-c', 'import sysconfig; print(sysconfig.get_paths()["purelib"])'],
        check=True, capture_output=True, text=True,
    ).stdout.strip()
    # A path line, not a site dir: the project's editable install (a .pth there) stays unseen.
    Path(site_packages, 'project_dependencies.pth').write_text(sysconfig.get_paths()['purelib'])
    return prefix


def test_a_wheel_install_starts_a_node_from_another_directory(tmp_path, ros_domain_id):
    prefix = fresh_venv(tmp_path, built_wheel(tmp_path))
    share = prefix / 'share' / 'psomdp_ros'
    assert (share / 'config' / 'maps' / 'rover_6x11.yaml').is_file()
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    environment = {
        name: value for name, value in os.environ.items()
        if name not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')
    }
    environment['ROS_DOMAIN_ID'] = str(ros_domain_id)
    located = subprocess.run(
        [str(prefix / 'bin' / 'python'), '-c', 'import psomdp_ros; print(psomdp_ros.__file__)'],
        cwd=elsewhere, env=environment, check=True, capture_output=True, text=True,
    ).stdout
    assert located.startswith(str(prefix)), located  # the wheel's copy, not the source tree
    process = subprocess.Popen(
        [str(prefix / 'bin' / 'satellite_checkin')], cwd=elsewhere, env=environment,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        lines = []
        while not lines or 'rover starts at' not in lines[-1]:
            lines.append(process.stdout.readline())
            assert lines[-1], ''.join(lines)  # the node ended before it started
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 0, ''.join(lines) + output
    assert f"map 'rover_6x11' from {share / 'config' / 'maps' / 'rover_6x11.yaml'}" in lines[0]


def test_a_prefix_install_finds_its_own_share_directory(tmp_path):
    """`pip install --prefix` (or --user) put the maps where only sys.prefix was looked in."""
    wheel = built_wheel(tmp_path)
    prefix = fresh_venv(tmp_path, wheel)  # a wheel in sys.prefix too: the one not to find
    elsewhere = tmp_path / 'elsewhere'
    python = prefix / 'bin' / 'python'
    install = [  # into another prefix for the fresh venv's python, uninstalling nothing
        *(sys.executable, '-m', 'pip', '--python', str(python), 'install', '--quiet'),
        *('--no-deps', '--no-index', '--ignore-installed', '--prefix', str(elsewhere), str(wheel)),
    ]
    subprocess.run(install, check=True, capture_output=True, timeout=300)
    [site_packages] = elsewhere.glob('lib/python*/site-packages')
    environment = {
        name: value for name, value in os.environ.items()
        if name not in ('AMENT_PREFIX_PATH', 'PYTHONPATH')
    }
    environment['PYTHONPATH'] = str(site_packages)
    found = subprocess.run(
        [str(python), '-c',
         'from psomdp_ros.map_loading import default_map_path; print(default_map_path())'],
        cwd=tmp_path, env=environment, check=True, capture_output=True, text=True,
    ).stdout.strip()
    assert found == str(elsewhere / 'share' / 'psomdp_ros' / 'config' / 'maps' / 'rover_6x11.yaml')
