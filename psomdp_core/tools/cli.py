"""
The ``psomdp`` command: solve a PSO-MDP file, its bounds, check-in values, κ sweeps, plots.

``simulate`` runs the solved plans in the closed loop of the nodes
(:mod:`psomdp_core.execution.closed_loop`), passes missed with a probability, and prints the
mean return on one line: ``return=MEAN ci95=HALF_WIDTH loss=PERCENT%`` (``loss=n/a`` where
U*(start) is 0, ``ci95=inf`` for one episode).

Every subcommand reads a grid map (``.yaml``/``.yml``) or a generic model (``.npz``, see
:mod:`psomdp_core.files.problem`); ``--kappa`` or ``--schedule`` (the gaps of a pass
schedule) and ``--discount`` override the file's values.
Bad arguments and bad files end the command with one line ``psomdp: error: …`` on stderr
and a non-zero exit status; so does a problem too large for memory. ``sweep`` prints each
row as soon as its κ is solved.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from typing import List, NoReturn, Optional, Sequence, Tuple, Union

from psomdp_core import BranchAndBoundSolver, NaiveSolver, solve
from psomdp_core.bounds.lower_bounds import dilatory_lower_bound
from psomdp_core.bounds.upper_bounds import (
    announced_checkin_value,
    extra_checkin_upper_bound,
    general_upper_bound,
    unannounced_checkin_value,
)
from psomdp_core.execution.closed_loop import run_closed_loop
from psomdp_core.execution.executive import check_noop, CONTINUE, ON_MISSED_PASS, validated_grace
from psomdp_core.execution.simulation import truncation_bound
from psomdp_core.files.file_schema import check_output_not_input, check_output_target
from psomdp_core.files.policy_io import policy_from_solution, save_policy
from psomdp_core.files.problem import load_problem, Problem
from psomdp_core.model import PSOMDP
from psomdp_core.progress import DelayedLog
from psomdp_core.solution import Solution
from psomdp_core.solvers.parallel_search import (
    MissingClusterExtraError,
    validated_scheduler_address,
)
from psomdp_core.solvers.sequences import check_codable, format_sequence
from psomdp_core.validation import (
    validated_count,
    validated_kappa,
    validated_probability,
    validated_schedule,
)

PROGRAM = 'psomdp'
SOLVERS = {'bnb': BranchAndBoundSolver, 'naive': NaiveSolver}
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
ENDING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
"""The signals (besides Ctrl-C's SIGINT) that end a command as Ctrl-C does, with status 128 + N:
killed by them outright, its forked workers ran on as orphans and a half-written ``--out``
temporary file stayed."""


class UsageError(Exception):
    """Raised for a command line that does not parse."""


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM or SIGHUP, like KeyboardInterrupt by SIGINT."""

    def __init__(self, signal_number: int) -> None:
        super().__init__(signal.Signals(signal_number).name)
        self.signal_number = signal_number


def _raise_terminated(signal_number: int, frame) -> NoReturn:
    raise Terminated(signal_number)


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser that raises UsageError instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the ``psomdp`` command line and return its exit status.

    SIGTERM and SIGHUP end it as Ctrl-C does (the worker pools and a temporary ``--out`` file
    are let go on the way), with status 128 + the signal's number.
    """
    handled = threading.current_thread() is threading.main_thread()  # else Python refuses
    before = {ending: signal.getsignal(ending) for ending in ENDING_SIGNALS if handled}
    for ending, handler in before.items():
        if handler != signal.SIG_IGN:  # ignored stays ignored: ``nohup psomdp …``
            signal.signal(ending, _raise_terminated)
    try:
        arguments = build_parser().parse_args(argv)
        arguments.run(arguments)
    except BrokenPipeError:
        # The reader of stdout went away (e.g. ``| head``): stop quietly, as other tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_ERROR
    except (UsageError, ValueError, OSError, RuntimeError, MissingClusterExtraError) as error:
        print(f'{PROGRAM}: error: {" ".join(describe_error(error).split())}', file=sys.stderr)
        return EXIT_ERROR
    except MemoryError:
        print(
            f'{PROGRAM}: error: out of memory: the problem is too large for this machine '
            '(fewer states or a shorter kappa)',
            file=sys.stderr,
        )
        return EXIT_ERROR
    except KeyboardInterrupt:
        say_ended('interrupted')
        return EXIT_INTERRUPTED
    except Terminated as ended:
        say_ended(f'terminated ({ended})')
        return 128 + ended.signal_number
    finally:
        for ending, handler in before.items():
            signal.signal(ending, handler)
    return 0


def say_ended(how: str) -> None:
    """Say on stderr how the command ended, if stderr is still there (a terminal hung up)."""
    try:
        print(f'{PROGRAM}: {how}', file=sys.stderr)
    except OSError:
        pass


def describe_error(error: Exception) -> str:
    """Return one line for ``error``: an OSError as 'reason: file', others as their message."""
    if isinstance(error, OSError) and error.strerror and error.filename:
        return f'{error.strerror}: {error.filename}'
    return str(error) or type(error).__name__


def output_file(text: str) -> str:
    """Return ``--out``'s file name; an empty one is an error (it wrote nothing, silently)."""
    if not text:
        raise argparse.ArgumentTypeError("expected a file name, got ''")
    return text


def problem_file(
    parser: argparse.ArgumentParser,
    metavar: str = 'MAP_OR_MODEL',
    description: str = 'grid map (.yaml/.yml) or model archive (.npz)',
) -> None:
    """Add the positional ``problem`` to a subcommand's ``parser``: the file it reads."""
    parser.add_argument('problem', metavar=metavar, help=description)


def build_parser() -> argparse.ArgumentParser:
    """Return the parser of the ``psomdp`` command line and its subcommands."""
    parser = OneLineArgumentParser(
        prog=PROGRAM,
        description='Plan under periodic observations: solve a '
        'PSO-MDP, its bounds and check-in values.',
    )
    commands = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    problem = OneLineArgumentParser(add_help=False)
    problem.add_argument(
        '--discount', type=float, help='discount factor γ in [0, 1) (overrides the file)'
    )
    problem.add_argument(
        '--method', choices=sorted(SOLVERS), default='bnb', help='solver for U* (default: bnb)'
    )
    problem.add_argument(
        '--workers',
        type=int,
        default=None,
        help='processes searching blocks of states (bnb; default: every core)',
    )
    problem.add_argument(
        '--cluster',
        type=scheduler_address,
        metavar='tcp://HOST:PORT',
        help='search the blocks of states on the workers of this Dask scheduler (bnb; needs '
        'the cluster extra)',
    )
    problem.add_argument(
        '--quiet',
        action='store_true',
        help='no progress lines on stderr (shown once a solve takes over 1 s)',
    )
    kappa = OneLineArgumentParser(add_help=False)
    period = kappa.add_mutually_exclusive_group()
    period.add_argument('--kappa', type=int, help='check-in period κ (overrides the file)')
    period.add_argument(
        '--schedule',
        type=schedule_gaps,
        metavar='G0,G1,...',
        help='pass schedule: ticks between consecutive check-ins, repeating (overrides the file)',
    )

    solve_command = commands.add_parser(
        'solve', parents=[problem, kappa], help="solve; print the start state's plan"
    )
    problem_file(solve_command)
    solve_command.add_argument(
        '--out',
        type=output_file,
        metavar='POLICY.npz',
        help='write the solved policy to this file',
    )
    solve_command.set_defaults(run=run_solve)

    bounds = commands.add_parser(
        'bounds', parents=[problem, kappa], help='U* and its upper and lower bounds per state'
    )
    problem_file(bounds)
    bounds.add_argument(
        '--checkin-times',
        type=integer_list,
        metavar='L1,L2,...',
        help='composable set B of extra check-in times for the '
        'general upper bound (default ⌊κ/2⌋,⌈κ/2⌉)',
    )
    bounds.set_defaults(run=run_bounds)

    voi = commands.add_parser(
        'voi', parents=[problem, kappa], help='value of a bonus or announced check-in per state'
    )
    problem_file(voi)
    voi.add_argument(
        '--tau', type=int, required=True, help='offset τ of the extra check-in, 1 ≤ τ < κ'
    )
    voi.set_defaults(run=run_voi)

    plot = commands.add_parser(
        'plot', parents=[problem, kappa], help='draw U*, first actions and the path on the map'
    )
    problem_file(plot, 'MAP', 'grid map (.yaml/.yml); a model archive has no map to draw on')
    plot.add_argument(
        '--out',
        type=output_file,
        metavar='PLAN.png',
        required=True,
        help='image to write (type from its suffix)',
    )
    plot.add_argument(
        '--phase',
        type=int,
        default=0,
        help='phase of the pass schedule to draw, its check-in first (default: 0, the start)',
    )
    plot.set_defaults(run=run_plot)

    simulate = commands.add_parser(
        'simulate',
        parents=[problem, kappa],
        help='run the solved plans in the closed loop with missed passes; mean return',
    )
    problem_file(simulate)
    simulate.add_argument(
        '--miss-probability',
        type=float,
        default=0.0,
        metavar='P',
        help='probability that a pass is missed, in [0, 1] (default 0)',
    )
    simulate.add_argument(
        '--episodes', type=int, default=1000, help='episodes to run (default 1000)'
    )
    simulate.add_argument(
        '--seed', type=int, default=0, help='seed of the dynamics and the misses (default 0)'
    )
    simulate.add_argument(
        '--on-missed-pass',
        choices=ON_MISSED_PASS,
        default=CONTINUE,
        help='plan the gap from the belief (continue, the default) or wait with the no-op',
    )
    simulate.add_argument(
        '--pass-delay',
        type=int,
        default=0,
        metavar='TICKS',
        help='ticks between a pass and its check-in message (default 0)',
    )
    simulate.add_argument(
        '--checkin-grace',
        type=int,
        default=0,
        metavar='TICKS',
        help='ticks the rover waits for a due check-in before it counts the pass missed '
        '(default 0)',
    )
    simulate.add_argument(
        '--max-ticks', type=int, default=1000, help='tick limit of an episode (default 1000)'
    )
    simulate.set_defaults(run=run_simulate)

    sweep = commands.add_parser(
        'sweep', parents=[problem], help="the start state's value for each κ"
    )
    problem_file(sweep)
    sweep.add_argument(
        '--kappa',
        type=kappa_values,
        required=True,
        metavar='K|A..B|K1,K2,...',
        help='periods to solve',
    )
    sweep.set_defaults(run=run_sweep)
    return parser


def kappa_values(text: str) -> Union[range, List[int]]:
    """
    Return the periods ``sweep --kappa`` names: ``"K"``, ``"A..B"`` or ``"K1,K2,..."``.

    ``A..B`` is inclusive and may be a range however long. A text that names no valid
    periods raises argparse.ArgumentTypeError.
    """
    if '..' not in text:
        periods = integer_list(text)
    else:
        try:
            first, last = (int(part) for part in text.split('..'))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'expected a range A..B of integers, got {text!r}'
            ) from None
        if first > last:
            raise argparse.ArgumentTypeError(f'the range {text!r} is empty')
        periods = range(first, last + 1)
    try:
        for kappa in periods if isinstance(periods, list) else periods[:1]:
            validated_kappa(kappa)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return periods


def schedule_gaps(text: str) -> Tuple[int, ...]:
    """Return the gaps of a pass schedule ``"G0,G1,..."``, each an integer >= 1."""
    try:
        return validated_schedule(integer_list(text), '--schedule')
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def scheduler_address(text: str) -> str:
    """Return ``--cluster``'s Dask scheduler address ``[SCHEME://]HOST:PORT``."""
    try:
        return validated_scheduler_address(text, '--cluster')
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def integer_list(text: str) -> List[int]:
    """Return ``"L1,L2,..."`` as a list of integers."""
    try:
        return [int(part) for part in text.split(',')]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'expected comma-separated integers, got {text!r}'
        ) from None


def run_solve(arguments: argparse.Namespace) -> None:
    """Run ``solve``: print the start state's value and plan, and write the policy to ``--out``."""
    if arguments.out:
        check_output_target(arguments.out)
    problem = load(arguments)
    if arguments.out:
        check_output_not_input(arguments.out, problem.inputs)
    solution, seconds = timed_solve(arguments, problem.model)
    model, start = problem.model, problem.start_state
    at_start = f'start {model.state_names[start]}'
    if problem.grid is not None:  # (row, column) of the grid; the cell's centre in metres
        x, y = problem.grid.position_of(start)
        at_start += f' at ({x:g}, {y:g}) m'
    at_start += ', phase 0' if model.num_phases > 1 else ''
    print(describe_problem(problem))
    print(f'{at_start}: U* = {solution.values[start]:.6f}')
    print(f'plan: {format_sequence(solution.plans[start], model.action_names)}')
    print(f'solver: {solution.solver}, {seconds:.3f} s, error bound {solution.error_bound:.2e}')
    if arguments.out:
        cells = None if problem.grid is None else problem.grid.cells
        save_policy(arguments.out, policy_from_solution(model, solution, cells=cells))
        print(f'policy written to {arguments.out}')


def run_plot(arguments: argparse.Namespace) -> None:
    """Run ``plot``: draw one phase's values, first actions and path on the map to ``--out``."""
    # matplotlib only for this command
    from psomdp_core.tools.plan_plot import plot_format, plot_plan

    check_output_target(arguments.out)
    plot_format(arguments.out)
    problem = load(arguments)
    if problem.grid is None:
        raise ValueError(
            f'plot needs a map file (.yaml/.yml), got the model archive {arguments.problem}'
        )
    check_output_not_input(arguments.out, problem.inputs)
    num_phases = problem.model.num_phases
    if not 0 <= arguments.phase < num_phases:
        raise ValueError(
            f'--phase must lie in [0, {num_phases}) for the {num_phases} phase(s) of '
            f'{problem.model.period_label()}, got {arguments.phase}'
        )
    solution, seconds = timed_solve(arguments, problem.model)
    plot_plan(
        problem.grid, solution.phase_values, solution.phase_plans, arguments.out, arguments.phase
    )
    print(describe_problem(problem))
    print(f'solver: {solution.solver}, {seconds:.3f} s; plot written to {arguments.out}')


def run_simulate(arguments: argparse.Namespace) -> None:
    """Run ``simulate``: the solved plans in the closed loop, and print the mean return."""
    probability = validated_probability('--miss-probability', arguments.miss_probability)
    episodes = validated_count('--episodes', arguments.episodes)
    pass_delay = validated_count('--pass-delay', arguments.pass_delay, minimum=0)
    max_ticks = validated_count('--max-ticks', arguments.max_ticks)
    seed = validated_count('--seed', arguments.seed, minimum=0)
    problem = load(arguments)
    check_noop(problem.model)
    grace = validated_grace(arguments.checkin_grace, problem.model.schedule, '--checkin-grace')
    solution, _ = timed_solve(arguments, problem.model)
    goals = () if problem.grid is None else problem.grid.goal_states
    run = run_closed_loop(
        problem.model,
        solution.phase_plans,
        solution.phase_values,
        problem.start_state,
        goals,
        episodes,
        seed,
        max_ticks,
        probability,
        pass_delay,
        arguments.on_missed_pass,
        grace,
    )
    optimum = solution.values[problem.start_state]
    loss = f'{(optimum - run.mean) / abs(optimum) * 100.0:.2f}%' if optimum != 0 else 'n/a'
    print(f'return={run.mean:.4f} ci95={run.half_width:.4f} loss={loss}')
    reached = int(run.reached.sum())
    print(
        f'U*(start)={optimum:.4f} episodes={episodes} goal_reached={reached} '
        f'truncated={episodes - reached} '
        f'passes_missed={run.missed_passes} passes_late={run.late_passes} '
        f'dilatory_ticks={run.dilatory_ticks} belief_plans={run.belief_plans}'
    )
    warn_if_truncated(problem.model, episodes - reached, episodes, max_ticks, run.half_width)


def warn_if_truncated(
    model: PSOMDP, truncated: int, episodes: int, max_ticks: int, half_width: float
) -> None:
    """
    Warn on stderr when episodes cut off at ``max_ticks`` can move the mean beyond its ci95.

    A truncated episode's return lacks the rest of its infinite sum, at most
    ``truncation_bound`` = γ^T·max|R|/(1−γ): the mean may lie that times the truncated share
    from the value of the plans, a bias the ci95 does not hold. Warned when it exceeds a
    tenth of the ci95 (a model without goals truncates every episode: 37 % of U* at γ = 0.999
    and the default 1000 ticks).
    """
    tail = truncation_bound(model, max_ticks)
    bias = tail * truncated / episodes
    if truncated and bias > 0.1 * half_width:
        print(
            f'{PROGRAM}: warning: {truncated} of {episodes} episodes reached --max-ticks '
            f'{max_ticks} without a goal; their returns lack their rest (each up to '
            f'{tail:.4g}), so the mean may lie up to {bias:.4g} '
            'from U*(start) beyond its ci95: raise --max-ticks',
            file=sys.stderr,
        )


def load(arguments: argparse.Namespace) -> Problem:
    """Return the problem the arguments name, with a warning on stderr for a map without a goal."""
    problem = load_problem(
        arguments.problem,
        kappa=arguments.kappa,
        discount=arguments.discount,
        schedule=arguments.schedule,
    )
    warn_if_no_goal(problem)
    return problem


def load_periodic(arguments: argparse.Namespace) -> Problem:
    """Return the problem the arguments name; raise ValueError unless it has one period κ."""
    problem = load(arguments)
    if problem.model.num_phases > 1:
        raise ValueError(
            f'{arguments.command} needs one check-in period (--kappa): the bounds and '
            f'check-in values are for a period, got {problem.model.period_label()}'
        )
    return problem


def run_bounds(arguments: argparse.Namespace) -> None:
    """Run ``bounds``: print U* and its upper and lower bounds for every state."""
    problem = load_periodic(arguments)
    model = problem.model
    kappa = model.kappa
    optimal, _ = timed_solve(arguments, model)
    columns = {'U*': optimal.values}
    periods = [period for period in range(1, kappa) if kappa % period == 0]
    for period in periods:
        columns[f'UB B={{{period}}}'] = extra_checkin_upper_bound(model, period).values
    times = sorted(set(arguments.checkin_times or [kappa // 2, (kappa + 1) // 2]))
    if kappa > 1 and not (len(times) == 1 and times[0] in periods):
        columns[f'UB B={{{",".join(map(str, times))}}}'] = general_upper_bound(model, times).values
    if model.noop is not None:
        for tau in range(1, kappa):
            columns[f'LB dilatory tau={tau}'] = dilatory_lower_bound(model, tau).values
    print(describe_problem(problem))
    print(
        'UB B={l}: extra check-ins every l ticks (B={1}: omniscient); UB B={l1,l2,...}: an '
        'extra check-in after any of l1, l2, ... ticks, the one worst for the rover '
        '(Eq. (17)); LB: tau planned ticks, then no-ops'
    )
    if model.noop is None:
        print('no dilatory lower bounds: the model has no no-op action')
    print_state_table(problem, columns)


def run_voi(arguments: argparse.Namespace) -> None:
    """Run ``voi``: print the value of a bonus and of an announced check-in for every state."""
    problem = load_periodic(arguments)
    optimal, _ = timed_solve(arguments, problem.model)
    tau = arguments.tau
    columns = {
        'U*': optimal.values,
        f'unannounced tau={tau}': unannounced_checkin_value(problem.model, tau, optimal),
        f'announced tau={tau}': announced_checkin_value(problem.model, tau, optimal),
    }
    print(describe_problem(problem))
    print(
        'value at a check-in when the state is also revealed '
        f'{tau} ticks later, unannounced or announced'
    )
    print_state_table(problem, columns)


SWEEP_HEADERS = ('kappa', 'U*(start)', 'seconds', 'plan')
SWEEP_WIDTHS = (5, 14, 9, 0)  # at least; a row is printed as soon as it is solved


def run_sweep(arguments: argparse.Namespace) -> None:
    """Run ``sweep``: solve each κ, printing the start state's value as soon as it is solved."""
    periods = arguments.kappa
    base = load_problem(arguments.problem, kappa=periods[0], discount=arguments.discount)
    largest = periods[-1] if isinstance(periods, range) else max(periods)
    check_codable(base.model.num_actions, largest)
    solver = command_solver(arguments)  # a bad --workers or --cluster before any output
    warn_if_no_goal(base)
    start = base.start_state
    print(describe_problem(base, with_kappa=False))
    print(f'start {base.model.state_names[start]}')
    widths = [max(SWEEP_WIDTHS[0], len(str(largest))), *SWEEP_WIDTHS[1:]]
    print_row(SWEEP_HEADERS, widths)
    for kappa in periods:
        model = base.model.with_kappa(kappa)
        solution, seconds = timed_solve(arguments, model, solver)
        plan = format_sequence(solution.plans[start], model.action_names)
        print_row([str(kappa), f'{solution.values[start]:.6f}', f'{seconds:.3f}', plan], widths)
        sys.stdout.flush()


def warn_if_no_goal(problem: Problem) -> None:
    """Warn on stderr if the map has no goal cell: its value then has no goal's reward."""
    if problem.grid is not None and len(problem.grid.goal_states) == 0:
        print(
            f"{PROGRAM}: warning: map {problem.grid.name!r} has no goal cell 'G': "
            'nothing rewards reaching anywhere',
            file=sys.stderr,
        )


def command_solver(arguments: argparse.Namespace) -> Union[BranchAndBoundSolver, NaiveSolver]:
    """
    Return the solver ``arguments.method`` names.

    Branch and bound runs with ``arguments.workers`` processes or on the Dask scheduler
    ``arguments.cluster`` (then Dask's own log says nothing short of CRITICAL); ValueError if
    either is bad, or given for another method.
    """
    if arguments.method == 'bnb':
        solver = BranchAndBoundSolver(workers=arguments.workers, cluster=arguments.cluster)
        if arguments.cluster is not None:
            quiet_dask_log()
        return solver
    for option in ('workers', 'cluster'):
        if getattr(arguments, option) is not None:
            raise ValueError(f'--{option} is for --method bnb, not {arguments.method}')
    return SOLVERS[arguments.method]()


def quiet_dask_log() -> None:
    """
    Have Dask's loggers say nothing short of CRITICAL.

    Dask's client logged a cluster's failure as tracebacks, where the command says it in one
    line (:class:`~psomdp_core.solvers.parallel_search.ClusterError`).
    """
    import distributed  # noqa: F401 (its logging configuration is made on import)

    for name in ['distributed', *logging.root.manager.loggerDict]:
        if name.split('.')[0] == 'distributed':
            logging.getLogger(name).setLevel(logging.CRITICAL)


def timed_solve(
    arguments: argparse.Namespace,
    model: PSOMDP,
    solver: Optional[Union[BranchAndBoundSolver, NaiveSolver]] = None,
) -> Tuple[Solution, float]:
    """
    Return the solution of ``model`` by ``solver``, and its seconds.

    ``solver`` is by default :func:`command_solver`'s. Progress goes to stderr once the solve
    has run for a second, unless ``arguments.quiet``.
    """
    started = time.perf_counter()
    progress = None if arguments.quiet else DelayedLog(sys.stderr)
    solver = command_solver(arguments) if solver is None else solver
    solution: Solution = solve(solver, model, progress=progress)
    return solution, time.perf_counter() - started


def describe_problem(problem: Problem, with_kappa: bool = True) -> str:
    """Return one line naming the problem, its sizes and (if ``with_kappa``) its period."""
    model = problem.model
    name = problem.grid.name if problem.grid is not None else problem.source.name
    period = f'{model.period_label()}, ' if with_kappa else ''
    return (
        f'{name}: {model.num_states} states, {model.num_actions} '
        f'actions, {period}discount {model.discount}'
    )


def state_label(problem: Problem, state: int) -> str:
    """Return the state's name, marked ``[start]`` / ``[goal]`` where it is one."""
    marks = []
    if state == problem.start_state:
        marks.append('[start]')
    if problem.grid is not None and state in problem.grid.goal_states:
        marks.append('[goal]')
    return ' '.join([problem.model.state_names[state], *marks])


def print_state_table(problem: Problem, columns: dict) -> None:
    """Print a table of one row per state: its label, then each column's value."""
    rows = [
        [state_label(problem, state), *(f'{values[state]:.4f}' for values in columns.values())]
        for state in range(problem.model.num_states)
    ]
    print_table(['state', *columns], rows)


def print_table(headers: List[str], rows: List[List[str]]) -> None:
    """Print a table with a header row, columns just wide enough (see :func:`print_row`)."""
    widths = [max(len(row[column]) for row in [headers, *rows]) for column in range(len(headers))]
    for row in [headers, *rows]:
        print_row(row, widths)


def print_row(row: Sequence[str], widths: Sequence[int]) -> None:
    """Print one table row: the first cell left-aligned, the others right-aligned, two apart."""
    cells = [row[0].ljust(widths[0])]
    cells += [cell.rjust(width) for cell, width in zip(row[1:], widths[1:])]
    print('  '.join(cells).rstrip())


if __name__ == '__main__':
    sys.exit(main())
