"""Node parameters: descriptors, the shipped parameter files, and bad values failing cleanly."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.msg import ParameterType

from common import REPO_ROOT
from psomdp_core.gridworld import load_map
from psomdp_core.policy_cache import load_or_solve
from psomdp_ros.node_support import StartupError, default_map_path
from psomdp_ros.rover_planner import RoverPlanner
from psomdp_ros.satellite_checkin import SatelliteCheckin

CONFIG = REPO_ROOT / "config"
BUILT_IN = {"use_sim_time", "start_type_description_service"}
NODES = {"rover_planner": RoverPlanner, "satellite_checkin": SatelliteCheckin}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A malformed map and a policy solved for rover_4x7 (another model than the default map)."""
    directory = tmp_path_factory.mktemp("bad_files")
    malformed = directory / "malformed.yaml"
    malformed.write_text("name: broken\ngrid: |\n  S.#\n  ..\n")
    other_policy = directory / "other_model.npz"
    load_or_solve(load_map(CONFIG / "maps" / "rover_4x7.yaml", kappa=6).model, other_policy)
    return {"malformed": str(malformed), "other_policy": str(other_policy), "missing": str(directory / "nope.yaml")}


def declared(node) -> set:
    return set(node._parameters) - BUILT_IN


@pytest.mark.parametrize("name", sorted(NODES))
def test_parameters_are_read_only_described_and_shipped_in_config(make_node, tmp_path, name):
    node = make_node(NODES[name], **({"policy_file": str(tmp_path / "p.npz")} if name == "rover_planner" else {}))
    for parameter in declared(node):
        descriptor = node.describe_parameter(parameter)
        assert descriptor.read_only and descriptor.description, parameter
    kappa = node.describe_parameter("kappa")
    assert kappa.type == ParameterType.PARAMETER_INTEGER and kappa.integer_range[0].from_value == 1
    discount = node.describe_parameter("discount").floating_point_range[0]
    assert (discount.from_value, discount.to_value) == (0.0, 1.0)
    assert node.get_parameter("map_file").value == str(default_map_path())
    assert node.get_parameter("frame_id").value == "map"
    shipped = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())[name]["ros__parameters"]
    assert set(shipped) == declared(node)


@pytest.mark.parametrize("name", sorted(NODES))
def test_the_shipped_parameter_file_starts_the_node(ros_context, tmp_path, name):
    arguments = ["--ros-args", "--params-file", str(CONFIG / f"{name}.yaml")]
    if name == "rover_planner":
        arguments += ["-p", f"policy_file:={tmp_path / 'p.npz'}"]
    node = NODES[name](context=ros_context, cli_args=arguments)
    try:
        assert node.grid.name == "rover_6x11" and node.grid.model.kappa == 6
        if name == "rover_planner":
            assert node.get_parameter("tick_period").value == 0.5
    finally:
        node.destroy_node()


BAD_ROVER = [
    ({"kappa": 0}, "parameter kappa:.*out of range"),
    ({"kappa": 13}, "parameter kappa:.*out of range"),
    ({"discount": 1.0}, r"parameter discount: discount must lie in \[0, 1\)"),
    ({"tick_period": 0.0}, "parameter tick_period:.*out of range"),
    ({"map_file": "missing"}, "map_file '.*nope.yaml' cannot be read: No such file or directory"),
    ({"map_file": "malformed"}, "map_file .*malformed.yaml: "),
    ({"policy_file": "other_policy", "resolve_on_mismatch": False},
     "policy_file: .*other_model.npz was not solved for this problem: 24 states in the file, 56 in the model"),
]
BAD_SATELLITE = [
    ({"kappa": 0}, "parameter kappa:.*out of range"),
    ({"map_file": "missing"}, "map_file '.*nope.yaml' cannot be read"),
    ({"start_row": 1, "start_col": 2}, r"start_row, start_col: cell \(1, 2\) of map 'rover_6x11' is an obstacle"),
    ({"start_row": 1}, "set both, or neither"),
    ({"max_ticks": 0}, "parameter max_ticks:.*out of range"),
]
BAD = [("rover_planner", *case) for case in BAD_ROVER] + [("satellite_checkin", *case) for case in BAD_SATELLITE]


def resolved(parameters: dict, files: dict) -> dict:
    return {name: files.get(value, value) if isinstance(value, str) else value for name, value in parameters.items()}


@pytest.mark.parametrize("name, parameters, message", BAD, ids=[f"{case[0]} {case[1]}" for case in BAD])
def test_bad_parameters_raise_one_clear_startup_error(make_node, files, name, parameters, message):
    with pytest.raises(StartupError, match=message) as error:
        make_node(NODES[name], **resolved(parameters, files))
    assert "\n" not in str(error.value)


def ros_argument(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def test_bad_parameters_exit_non_zero_with_one_error_line_and_no_traceback(files, ros_domain_id):
    """Each bad case as its own process (`python -m psomdp_ros.<node>`), all started at once."""
    environment = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id)}
    processes = []
    rover_cases = [BAD_ROVER[index] for index in (0, 4, 5, 6)]  # kappa 0, missing/malformed map, other model
    satellite_cases = [BAD_SATELLITE[index] for index in (0, 2)]
    cases = [("rover_planner", *case) for case in rover_cases]
    cases += [("satellite_checkin", *case) for case in satellite_cases]
    for name, parameters, message in cases:
        command = [sys.executable, "-m", f"psomdp_ros.{name}", "--ros-args"]
        for parameter, value in resolved(parameters, files).items():
            command += ["-p", f"{parameter}:={ros_argument(value)}"]
        process = subprocess.Popen(
            command, env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        processes.append((name, parameters, message, process))
    for name, parameters, message, process in processes:
        output, _ = process.communicate(timeout=60)
        errors = [line for line in output.splitlines() if "[ERROR]" in line]
        assert process.returncode == 1, (name, parameters, output)
        assert "Traceback" not in output, output
        assert len(errors) == 1 and f"[{name}]" in errors[0], output
        assert re.search(message, errors[0]), errors[0]
