"""
colcon build puts the nodes where `ros2 run psomdp_ros <node>` looks, and they run from there.

The build uses the venv's colcon into a temporary build/install base; `ros2 run` resolves the
package prefix through the ament index (AMENT_PREFIX_PATH) and runs <prefix>/lib/psomdp_ros/<node>.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

from common import REPO_ROOT
from psomdp_ros import topics
from psomdp_ros.demo import stop_processes
import pytest

NODES = ('rover_planner', 'satellite_checkin')
COLCON = Path(sys.executable).with_name('colcon')


@pytest.fixture(scope='module')
def install_base(tmp_path_factory):
    base = tmp_path_factory.mktemp('colcon')
    command = [
        str(COLCON),
        '--log-base',
        str(base / 'log'),
        'build',
        '--paths',
        str(REPO_ROOT),
        '--build-base',
        str(base / 'build'),
        '--install-base',
        str(base / 'install'),
    ]
    result = subprocess.run(command, cwd=base, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return base / 'install'


@pytest.fixture
def installed(install_base, monkeypatch):
    """
    Return the environment `source install/setup.bash` gives.

    The package in the ament index and on sys.path.
    """
    prefix = install_base / 'psomdp_ros'
    site_packages = next(prefix.glob('lib/python3*/site-packages'))
    for variable, path in (('AMENT_PREFIX_PATH', prefix), ('PYTHONPATH', site_packages)):
        monkeypatch.setenv(
            variable, os.pathsep.join(filter(None, [str(path), os.environ.get(variable)]))
        )
    return prefix


def test_colcon_installs_the_executables_where_ros2_run_looks(installed):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix('psomdp_ros'))
    assert prefix == installed
    for node in NODES:
        executable = prefix / 'lib' / 'psomdp_ros' / node
        assert executable.is_file() and os.access(executable, os.X_OK), executable
    imported = subprocess.run(
        [
            sys.executable,
            '-c',
            'import psomdp_core.execution.executive, psomdp_ros.rover_planner as m;'
            ' print(m.__file__)',
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=installed,
    ).stdout.strip()
    assert Path(imported).is_relative_to(installed), (
        imported
    )  # the installed copy, not the source tree
    share = Path(get_package_share_directory('psomdp_ros'))
    for relative in (
        'config/maps/rover_6x11.yaml',
        'config/rover_planner.yaml',
        'config/satellite_checkin.yaml',
    ):
        assert (share / relative).is_file(), relative


def test_installed_nodes_come_up_talk_and_exit_cleanly_on_sigint(
    installed, ros_context, ros_domain_id, tmp_path
):
    from ament_index_python.packages import get_package_prefix
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    environment = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)}
    parameters = {
        'rover_planner': ['tick_period:=0.02', f'policy_file:={tmp_path / "policy.npz"}'],
        'satellite_checkin': ['episodes:=0'],
    }
    lib = Path(get_package_prefix('psomdp_ros')) / 'lib' / 'psomdp_ros'
    logs = {node: (tmp_path / f'{node}.log').open('w+') for node in NODES}
    processes = {}
    listener = rclpy.create_node('colcon_listener', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    heard = {topics.ACTION: 0, topics.CHECKIN: 0}

    def count(topic):
        def callback(_):
            heard[topic] += 1

        return callback

    for topic in heard:
        topics.subscription(listener, topic, count(topic))
    try:
        for node in NODES:
            command = [
                str(lib / node),
                '--ros-args',
                *(item for value in parameters[node] for item in ('-p', value)),
            ]
            processes[node] = subprocess.Popen(
                command, env=environment, stdout=logs[node], stderr=subprocess.STDOUT
            )
        deadline = time.monotonic() + 60
        while (
            heard[topics.ACTION] < 7 or heard[topics.CHECKIN] < 2
        ) and time.monotonic() < deadline:
            assert all(process.poll() is None for process in processes.values()), (
                'a node exited early'
            )
            executor.spin_once(timeout_sec=0.1)
        assert heard[topics.ACTION] >= 7 and heard[topics.CHECKIN] >= 2, heard
    finally:
        codes = stop_processes(processes, timeout=20)
        executor.shutdown()
        listener.destroy_node()
    output = {}
    for node, log in logs.items():
        log.seek(0)
        output[node] = log.read()
        log.close()
    logs_text = '\n'.join(f'--- {node}:\n{text}' for node, text in output.items())
    assert codes == dict.fromkeys(NODES, 0), f'exit codes {codes}\n{logs_text}'
    for node in NODES:
        assert 'Traceback' not in output[node] and '[ERROR]' not in output[node], output[node]
        # The default map came from the installed share directory, found through the ament index.
        assert f'from {installed}/share/psomdp_ros/config/maps/rover_6x11.yaml' in output[node], (
            output[node]
        )
    assert 'check-in #2' in output['rover_planner']
