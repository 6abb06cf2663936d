"""Node parameters: descriptors, the shipped parameter files, and bad values failing cleanly."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

from common import REPO_ROOT
from psomdp_core.files.policy_cache import load_or_solve
from psomdp_core.maps.gridworld import load_map
from psomdp_ros.map_loading import default_map_path
from psomdp_ros.parameters import StartupError
from psomdp_ros.rover_planner import RoverPlanner
from psomdp_ros.satellite_checkin import SatelliteCheckin
import pytest
from rcl_interfaces.msg import ParameterType
import yaml

CONFIG = REPO_ROOT / 'config'
BUILT_IN = {'use_sim_time', 'start_type_description_service'}
MAP_DEFAULTS = {'kappa', 'checkin_schedule', 'discount'}  # not shipped: they come from the map
NODES = {'rover_planner': RoverPlanner, 'satellite_checkin': SatelliteCheckin}
SHARED_LIVE = {
    'map_file',
    'kappa',
    'checkin_schedule',
    'discount',
    'peer_timeout',
    'log_throttle',
    'diagnostics_period',
}
LIVE = {'rover_planner': SHARED_LIVE | {'tick_period'}, 'satellite_checkin': SHARED_LIVE}


@pytest.fixture(scope='module')
def files(tmp_path_factory):
    """
    Return a malformed map and a policy solved for rover_4x7.

    Another model than the default map.
    """
    directory = tmp_path_factory.mktemp('bad_files')
    malformed = directory / 'malformed.yaml'
    malformed.write_text('name: broken\ngrid: |\n  S.#\n  ..\n')
    other_policy = directory / 'other_model.npz'
    load_or_solve(load_map(CONFIG / 'maps' / 'rover_4x7.yaml', kappa=6).model, other_policy)
    return {
        'malformed': str(malformed),
        'other_policy': str(other_policy),
        'missing': str(directory / 'nope.yaml'),
    }


def declared(node) -> set:
    return set(node._parameters) - BUILT_IN


@pytest.mark.parametrize('name', sorted(NODES))
def test_parameters_are_described_read_only_unless_live_and_shipped_in_config(
    make_node, tmp_path, name
):
    node = make_node(
        NODES[name],
        **({'policy_file': str(tmp_path / 'p.npz')} if name == 'rover_planner' else {}),
    )
    for parameter in declared(node):
        descriptor = node.describe_parameter(parameter)
        assert descriptor.read_only == (parameter not in LIVE[name]), parameter
        assert descriptor.description, parameter
    kappa = node.describe_parameter('kappa')
    assert kappa.type == ParameterType.PARAMETER_INTEGER and kappa.integer_range[0].from_value == 1
    discount = node.describe_parameter('discount').floating_point_range[0]
    assert (discount.from_value, discount.to_value) == (0.0, 1.0)
    assert node.get_parameter('map_file').value == str(default_map_path())
    assert node.get_parameter('frame_id').value == 'map'
    shipped = yaml.safe_load((CONFIG / f'{name}.yaml').read_text())[name]['ros__parameters']
    assert set(shipped) == declared(node) - MAP_DEFAULTS


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_shipped_parameter_file_keeps_the_maps_kappa_and_discount(ros_context, tmp_path, name):
    counterexample = CONFIG / 'maps' / 'counterexample.yaml'
    arguments = [
        '--ros-args',
        '--params-file',
        str(CONFIG / f'{name}.yaml'),
        '-p',
        f'map_file:={counterexample}',
    ]
    if name == 'rover_planner':
        arguments += ['-p', f'policy_file:={tmp_path / "p.npz"}']
    node = NODES[name](context=ros_context, cli_args=arguments)
    try:
        assert (node.runtime.grid.model.kappa, node.runtime.grid.model.discount) == (3, 0.99)
    finally:
        node.destroy_node()


def test_integers_are_accepted_for_double_parameters(ros_context, tmp_path):
    arguments = [
        '--ros-args',
        '-p',
        'tick_period:=1',
        '-p',
        'discount:=0',
        '-p',
        'peer_timeout:=2',
        '-p',
        f'policy_file:={tmp_path / "p.npz"}',
    ]
    node = RoverPlanner(context=ros_context, cli_args=arguments)
    try:
        assert node.runtime.grid.model.discount == 0.0 and isinstance(
            node.runtime.grid.model.discount, float
        )
        assert node.tick_period == 1.0 and isinstance(node.tick_period, float)
    finally:
        node.destroy_node()


def test_kappa_has_no_ceiling_but_the_solvers(make_node, tmp_path):
    text = (CONFIG / 'maps' / 'rover_4x7.yaml').read_text()
    path = tmp_path / 'long_period.yaml'
    path.write_text(re.sub(r'(?m)^kappa: .*$', 'kappa: 13', text))
    node = make_node(SatelliteCheckin, map_file=str(path))  # no kappa parameter: the map's 13
    assert node.runtime.grid.model.kappa == 13
    with pytest.raises(
        StartupError, match='parameter kappa: sequences of 28 actions over 5 actions do not fit'
    ):
        make_node(SatelliteCheckin, kappa=28)


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_shipped_parameter_file_starts_the_node(ros_context, tmp_path, name):
    arguments = ['--ros-args', '--params-file', str(CONFIG / f'{name}.yaml')]
    if name == 'rover_planner':
        arguments += ['-p', f'policy_file:={tmp_path / "p.npz"}']
    node = NODES[name](context=ros_context, cli_args=arguments)
    try:
        assert node.runtime.grid.name == 'rover_6x11' and node.runtime.grid.model.kappa == 6
        if name == 'rover_planner':
            assert node.get_parameter('tick_period').value == 0.5
    finally:
        node.destroy_node()


BAD_ROVER = [
    ({'kappa': 0}, 'parameter kappa:.*out of range'),
    (
        {'kappa': 100},
        'parameter kappa: sequences of 100 actions over 5 actions do not fit in 64-bit codes',
    ),
    ({'tick_period': 'fast'}, "parameter tick_period: expected a number, got 'fast'"),
    ({'discount': 1.0}, r'parameter discount: discount must lie in \[0, 1\)'),
    ({'tick_period': 0.0}, 'parameter tick_period:.*out of range'),
    ({'tick_period': 0}, 'parameter tick_period:.*out of range'),
    ({'peer_timeout': 0.1}, 'parameter peer_timeout:.*out of range'),
    ({'map_file': 'missing'}, "map_file '.*nope.yaml' cannot be read: No such file or directory"),
    ({'map_file': 'malformed'}, 'map_file .*malformed.yaml: '),
    (
        {'policy_file': 'other_policy', 'resolve_on_mismatch': False},
        'policy_file: .*other_model.npz was not solved for this '
        'problem: 24 states in the file, 56 in the model',
    ),
    (
        {'on_missed_pass': 'hope'},
        "parameter on_missed_pass: on_missed_pass must be one of continue, wait, got 'hope'",
    ),
    (
        {'checkin_grace': 6},
        r'parameter checkin_grace: checkin_grace must be shorter than the shortest gap of '
        r'the schedule \(6 ticks\), got 6',
    ),
    (
        {'checkin_schedule': [4, 3], 'checkin_grace': 3},
        r'parameter checkin_grace: .*shortest gap of the schedule \(3 ticks\), got 3',
    ),
    ({'checkin_grace': -1}, 'parameter checkin_grace:.*out of range'),
    (
        {'map_topic': 'bad//name'},
        r"parameter map_topic: 'bad//name' is not a topic name \(topic name must not contain "
        r"repeated '/'\)",
    ),
    (
        {'kappa': 6, 'checkin_schedule': [4, 8]},
        'parameters kappa and checkin_schedule: give kappa or checkin_schedule, not both',
    ),
    ({'checkin_schedule': [4, 0]}, r'parameter checkin_schedule: .*got \[4, 0\]'),
    (
        {'checkin_schedule': [4, 30]},
        'parameter checkin_schedule: sequences of 30 actions over 5 actions do not fit',
    ),
]
BAD_SATELLITE = [
    ({'kappa': 0}, 'parameter kappa:.*out of range'),
    ({'map_file': 'missing'}, "map_file '.*nope.yaml' cannot be read"),
    (
        {'start_row': 1, 'start_col': 2},
        r"start_row, start_col: cell \(1, 2\) of map 'rover_6x11' is an obstacle",
    ),
    ({'start_row': 1}, 'set both, or neither'),
    ({'max_ticks': 0}, 'parameter max_ticks:.*out of range'),
    ({'miss_probability': 1.5}, 'parameter miss_probability:.*out of range'),
    ({'pass_delay': -1}, 'parameter pass_delay:.*out of range'),
    ({'map_topic': 'map with space'}, r"parameter map_topic: 'map with space' is not a topic"),
    ({'map_topic': '/'}, "parameter map_topic: '/' is not a topic name .*forward slash"),
    (
        {'kappa': 6, 'checkin_schedule': [4, 8]},
        'parameters kappa and checkin_schedule: give kappa or checkin_schedule, not both',
    ),
]
BAD = [('rover_planner', *case) for case in BAD_ROVER] + [
    ('satellite_checkin', *case) for case in BAD_SATELLITE
]


def resolved(parameters: dict, files: dict) -> dict:
    return {
        name: files.get(value, value) if isinstance(value, str) else value
        for name, value in parameters.items()
    }


@pytest.mark.parametrize(
    'name, parameters, message', BAD, ids=[f'{case[0]} {case[1]}' for case in BAD]
)
def test_bad_parameters_raise_one_clear_startup_error(make_node, files, name, parameters, message):
    with pytest.raises(StartupError, match=message) as error:
        make_node(NODES[name], **resolved(parameters, files))
    assert '\n' not in str(error.value)


def ros_argument(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def test_bad_parameters_exit_non_zero_with_one_error_line_and_no_traceback(
    files, ros_domain_id, started
):
    """Each bad case as its own process (`python -m psomdp_ros.<node>`), all started at once."""
    environment = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)}
    processes = []
    rover_cases = [
        BAD_ROVER[index] for index in (0, 4, 5, 6)
    ]  # kappa 0, missing/malformed map, other model
    satellite_cases = [BAD_SATELLITE[index] for index in (0, 2)]
    cases = [('rover_planner', *case) for case in rover_cases]
    cases += [('satellite_checkin', *case) for case in satellite_cases]
    for name, parameters, message in cases:
        command = [sys.executable, '-m', f'psomdp_ros.{name}', '--ros-args']
        for parameter, value in resolved(parameters, files).items():
            command += ['-p', f'{parameter}:={ros_argument(value)}']
        process = subprocess.Popen(
            command, env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        started.append(process)
        processes.append((name, parameters, message, process))
    for name, parameters, message, process in processes:
        output, _ = process.communicate(timeout=60)
        errors = [line for line in output.splitlines() if '[ERROR]' in line]
        assert process.returncode == 1, (name, parameters, output)
        assert 'Traceback' not in output, output
        assert len(errors) == 1 and f'[{name}]' in errors[0], output
        assert re.search(message, errors[0]), errors[0]


@pytest.fixture
def started():
    """Yield a list for the node processes a test starts; any still running at its end dies."""
    processes = []
    yield processes
    for process in processes:
        if process.poll() is None:
            process.kill()
            process.wait()


def run_node(name: str, arguments, ros_domain_id: int, started: list, environment=None, **popen):
    """Start ``python -m psomdp_ros.<name>`` in ``environment`` (default: this one's)."""
    environment = {**(os.environ if environment is None else environment)}
    environment['ROS_DOMAIN_ID'] = str(ros_domain_id)
    process = subprocess.Popen(
        [sys.executable, '-m', f'psomdp_ros.{name}', *arguments],
        env=environment,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **popen,
    )
    started.append(process)
    return process


@pytest.mark.parametrize(
    'arguments',
    [
        ['--ros-args', '-p', 'kappa'],
        ['--ros-args', '-p', 'kappa:=[1,'],
        ['--ros-args', '--params-file', '/nonexistent.yaml'],
        ['--ros-args', '--bogus'],
    ],
)
def test_a_malformed_command_line_is_one_error_line(ros_domain_id, started, arguments):
    process = run_node('satellite_checkin', arguments, ros_domain_id, started)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 1, output
    assert 'Traceback' not in output, output
    assert '[satellite_checkin]' in output and '[ERROR]' in output, output


@pytest.mark.parametrize('name', ['rover_planner', 'satellite_checkin'])
def test_help_lists_every_parameter_with_its_default_and_starts_nothing(
    ros_domain_id, started, tmp_path, name
):
    """--help was ignored: the node started (loaded its map, solved, served)."""
    environment = {**os.environ, 'ROS_HOME': str(tmp_path)}  # a policy cache would land here
    process = run_node(name, ['--help'], ros_domain_id, started, environment)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0 and output.startswith(f'usage: ros2 run psomdp_ros {name} ')
    listed = dict(re.findall(r'^  (\w+)(?: \(live\))? = (.*)$', output, re.MULTILINE))
    shipped = yaml.safe_load((REPO_ROOT / 'config' / f'{name}.yaml').read_text())
    own = shipped[name]['ros__parameters']
    assert set(own) | MAP_DEFAULTS <= set(listed)
    assert listed['autostart'] == 'True' and listed['kappa'] == 'unset'
    assert '[INFO]' not in output and not (tmp_path / 'psomdp').exists()


def test_sigterm_during_a_long_start_up_stops_at_once_and_cleanly(
    ros_domain_id, started, tmp_path
):
    """Kappa 22 on the default map takes about 10 s to solve: SIGTERM in the middle of it."""
    process = run_node(
        'rover_planner',
        ['--ros-args', '-p', 'kappa:=22', '-p', f'policy_file:={tmp_path / "p.npz"}'],
        ros_domain_id,
        started,
    )
    line = process.stdout.readline()
    assert "map 'rover_6x11'" in line, line  # the solve starts right after this line
    time.sleep(0.5)
    signalled = time.monotonic()
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=30)
    seconds = time.monotonic() - signalled
    print(f'\nexited {seconds:.2f} s after SIGTERM with code {process.returncode}')
    assert process.returncode == 0 and 'Traceback' not in output and 'RCLError' not in output, (
        output
    )
    assert not (tmp_path / 'p.npz').exists()  # stopped before the solve could finish


def test_a_map_without_a_goal_starts_with_a_warning(ros_domain_id, started, tmp_path):
    path = tmp_path / 'no_goal.yaml'
    path.write_text((CONFIG / 'maps' / 'rover_4x7.yaml').read_text().replace('G', '.'))
    process = run_node(
        'satellite_checkin', ['--ros-args', '-p', f'map_file:={path}'], ros_domain_id, started
    )
    line = warning = ''
    while 'rover starts at' not in line:
        line = process.stdout.readline()
        assert line, 'the node ended before it started'
        if '[WARN]' in line:
            warning = line
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 0, output
    assert "map 'rover_4x7' has no goal cell 'G'" in warning


def test_a_bad_live_map_parameter_is_refused_before_the_start_up_solve(
    make_node, tmp_path, monkeypatch
):
    def no_solve(*arguments, **keywords):
        raise AssertionError('solved before every parameter was checked')

    monkeypatch.setattr('psomdp_core.files.policy_cache.solve', no_solve)
    with pytest.raises(StartupError, match='parameter free_thresh:.*out of range'):
        make_node(RoverPlanner, free_thresh=2.0, policy_file=str(tmp_path / 'policy.npz'))
    assert not (tmp_path / 'policy.npz').exists()


def test_a_ros_home_that_is_a_file_is_named_in_one_error_line(ros_domain_id, started, tmp_path):
    ros_home = tmp_path / 'ros_home'
    ros_home.write_text('not a directory', encoding='utf-8')
    environment = {key: value for key, value in os.environ.items() if key != 'ROS_LOG_DIR'}
    environment['ROS_HOME'] = str(ros_home)
    process = run_node('rover_planner', [], ros_domain_id, started, environment)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 1, output
    assert output == (
        '[ERROR] [rover_planner]: cannot start: failed to initialize logging: Failed to create '
        f"log directory '{ros_home}/log': Not a directory (ROS_HOME='{ros_home}')\n"
    )


def test_a_checkin_schedule_replaces_the_maps_period_on_both_nodes(make_node, tmp_path):
    rover = make_node(
        NODES['rover_planner'], checkin_schedule=[4, 8, 6], policy_file=str(tmp_path / 'p.npz')
    )
    satellite = make_node(NODES['satellite_checkin'], checkin_schedule=[4, 8, 6])
    assert rover.runtime.grid.model.schedule == satellite.runtime.grid.model.schedule == (4, 8, 6)
    assert rover.runtime.executive.identity == satellite.runtime.link.identity
    assert rover.runtime.cached.policy.schedule == (4, 8, 6)
    periodic = make_node(NODES['satellite_checkin'], kappa=18)
    assert periodic.runtime.link.identity.differences(satellite.runtime.link.identity) == [
        'model fingerprint '
        f'{satellite.runtime.link.identity.fingerprint:013x} there, '
        f'{periodic.runtime.link.identity.fingerprint:013x} here (another map or placement of '
        'its cells, rewards, discount or checkin_schedule)'
    ]
