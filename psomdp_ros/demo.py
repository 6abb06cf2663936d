"""
psomdp_demo: one closed-loop episode, rover_planner and satellite_checkin as separate processes.

Starts both nodes, watches satellite/episode_summary and rover/values, stops both with
SIGINT once the episode is over (goal reached or tick limit) and prints one line:
ticks, check-ins, goal reached, discounted return, the solver's U*(start) and the rover's
dilatory ticks. ``--miss-probability`` loses passes, ``--on-missed-pass`` says what the
rover does then, ``--schedule`` gives a pass schedule. Exit code 0 when the episode
finished and both nodes exited cleanly.
Unless ROS_DOMAIN_ID is set, the demo reserves a free domain (domain_coordinator) so that
parallel runs do not hear each other; discovery stays on this machine unless
ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

from psomdp_core.execution.executive import CONTINUE, ON_MISSED_PASS
from psomdp_ros import conversions, topics
from psomdp_ros.shared_memory import remove_stale_shared_memory
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, UInt32

NODES = ('rover_planner', 'satellite_checkin')
STOP_SECONDS = 15.0
LOG_TAIL_LINES = 40
STACK_DUMP_SECONDS = 0.5  # for a stuck node to write its stacks before it is killed
PR_SET_PDEATHSIG = 1  # prctl(2) option


class DemoObserver(Node):
    """Collects the first episode summary, the rover's values and its dilatory count."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__('psomdp_demo', **kwargs)
        self.summary: Optional[dict] = None
        self.values: Optional[List[float]] = None
        self.dilatory_ticks: Optional[int] = None
        topics.subscription(self, topics.EPISODE_SUMMARY, self._on_summary)
        topics.subscription(self, topics.VALUES, self._on_values)
        topics.subscription(self, topics.DILATORY_TICKS, self._on_dilatory)

    def _on_summary(self, message: Float64MultiArray) -> None:
        if self.summary is None:
            self.summary = conversions.summary_fields(message)

    def _on_values(self, message: Float64MultiArray) -> None:
        self.values = list(message.data)

    def _on_dilatory(self, message: UInt32) -> None:
        self.dilatory_ticks = message.data

    @property
    def done(self) -> bool:
        """Return whether the summary, the values and the dilatory count have all arrived."""
        return None not in (self.summary, self.values, self.dilatory_ticks)

    def summary_line(self) -> str:
        """Return the demo's one result line (call it once :attr:`done`)."""
        summary = self.summary
        predicted = self.values[int(summary['start_state'])]
        return (
            f'ticks={int(summary["ticks"])} check-ins={int(summary["checkins"])} '
            f'goal_reached={"yes" if summary["goal_reached"] else "no"} '
            f'discounted_return={summary["discounted_return"]:.3f} '
            f'predicted_U*(start)={predicted:.3f} '
            f'dilatory_ticks={self.dilatory_ticks}'
        )


def _arguments(argv):
    parser = argparse.ArgumentParser(
        prog='psomdp_demo', description=__doc__.strip().splitlines()[0]
    )
    parser.add_argument(
        '--map', default='', help="map YAML file (default: the package's rover_6x11.yaml)"
    )
    parser.add_argument('--kappa', type=int, help="check-in period (default: the map's)")
    parser.add_argument(
        '--schedule', help="pass schedule G0,G1,... instead of --kappa (default: the map's)"
    )
    parser.add_argument(
        '--miss-probability',
        type=float,
        default=0.0,
        help='probability that a pass is missed (default 0)',
    )
    parser.add_argument(
        '--on-missed-pass',
        choices=ON_MISSED_PASS,
        default=CONTINUE,
        help='the rover at a missed pass: plan from its belief (continue, the default) or wait',
    )
    parser.add_argument(
        '--tick-period', type=float, default=0.05, help='seconds per tick (default 0.05)'
    )
    parser.add_argument(
        '--max-ticks', type=int, default=1000, help='tick limit of the episode (default 1000)'
    )
    parser.add_argument(
        '--seed', type=int, default=0, help='seed of the simulated dynamics (default 0)'
    )
    parser.add_argument(
        '--policy-file', default='', help='policy cache (default: a temporary file)'
    )
    parser.add_argument(
        '--timeout', type=float, default=120.0, help='wall seconds before giving up (default 120)'
    )
    return parser.parse_args(argv)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Have the node get SIGTERM when the demo dies, even by SIGKILL (Linux's prctl)."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _terminated(signum, _frame) -> None:
    raise SystemExit(128 + signum)


def _node_command(node: str, parameters: dict) -> List[str]:
    command = [sys.executable, '-m', f'psomdp_ros.{node}', '--ros-args']
    for name, value in parameters.items():
        command += ['-p', f'{name}:={value}']
    return command


def stop_processes(
    processes: Dict[str, subprocess.Popen], timeout: float = STOP_SECONDS
) -> Dict[str, int]:
    """
    Send SIGINT to each process still running, wait for each, and return their exit codes.

    The exit codes are keyed by name. The processes go one at a time (rover first, so no two DDS
    participants are torn down at once); after ``timeout`` s a stuck one dumps its stacks and is
    killed.
    """
    codes = {}
    for name, process in processes.items():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            codes[name] = process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGUSR1)  # its stacks go to its log (node_runner.run)
            time.sleep(STACK_DUMP_SECONDS)
            process.kill()
            codes[name] = process.wait()
    return codes


def _report_failure(message: str, logs: Path) -> None:
    print(f'psomdp_demo: {message}', file=sys.stderr)
    for node in NODES:
        lines = (logs / f'{node}.log').read_text(errors='replace').splitlines()
        print(f'--- last lines of {node} ---', *lines[-LOG_TAIL_LINES:], sep='\n', file=sys.stderr)


def run_demo(arguments: argparse.Namespace, domain_id: int, workdir: Path) -> int:
    """
    Run one episode with both nodes on ``domain_id``, their logs in ``workdir``.

    Print the result line and return 0, or print why and the logs' last lines and return 1.
    """
    shared = {'map_file': arguments.map} if arguments.map else {}
    if arguments.kappa is not None:
        shared['kappa'] = arguments.kappa
    if arguments.schedule is not None:
        shared['checkin_schedule'] = f'[{arguments.schedule}]'
    parameters = {
        'rover_planner': {
            **shared,
            'tick_period': arguments.tick_period,
            'policy_file': arguments.policy_file or workdir / 'policy.npz',
            'on_missed_pass': arguments.on_missed_pass,
        },
        'satellite_checkin': {
            **shared,
            'seed': arguments.seed,
            'max_ticks': arguments.max_ticks,
            'miss_probability': arguments.miss_probability,
        },
    }
    environment = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id)}
    preexec = _die_with_parent if sys.platform.startswith('linux') else None
    processes = {}
    context = Context()
    observer = executor = None
    try:
        # The nodes start before rclpy.init, so no DDS thread exists yet when they fork; the
        # summaries and values are transient-local, so the observer still receives them.
        for node in NODES:
            with (workdir / f'{node}.log').open('w') as log:
                processes[node] = subprocess.Popen(
                    _node_command(node, parameters[node]),
                    env=environment,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    preexec_fn=preexec,
                )
        rclpy.init(context=context, domain_id=domain_id)
        observer = DemoObserver(context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(observer)
        deadline = time.monotonic() + arguments.timeout
        while not observer.done and time.monotonic() < deadline:
            if any(process.poll() is not None for process in processes.values()):
                break
            executor.spin_once(timeout_sec=0.1)
    finally:
        if executor is not None:
            executor.shutdown()
        if observer is not None:
            observer.destroy_node()
        rclpy.try_shutdown(context=context)
        context.destroy()
        codes = stop_processes(processes)
    if not observer.done:
        _report_failure(
            'the episode did not finish (a node failed or the timeout passed)', workdir
        )
        return 1
    if any(codes.values()):
        _report_failure(f'a node did not exit cleanly: exit codes {codes}', workdir)
        return 1
    print(observer.summary_line(), flush=True)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``psomdp_demo`` with the command line ``argv`` and return its exit code."""
    arguments = _arguments(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    signal.signal(signal.SIGTERM, _terminated)
    remove_stale_shared_memory()
    with contextlib.ExitStack() as stack:
        if os.environ.get('ROS_DOMAIN_ID'):
            domain_id = int(os.environ['ROS_DOMAIN_ID'])
        else:
            import domain_coordinator

            domain_id = stack.enter_context(domain_coordinator.domain_id())
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix='psomdp_demo_')))
        try:
            return run_demo(arguments, domain_id, workdir)
        except KeyboardInterrupt:
            return 130


if __name__ == '__main__':
    sys.exit(main())
