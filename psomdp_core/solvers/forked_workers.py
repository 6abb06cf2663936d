"""
Independent pieces of one solve's work, run on forked worker processes of this machine.

A forked worker starts with the parent's memory, shared copy-on-write: the work function and
every table it reads are inherited, and only the items and the results are pickled. numpy's
BLAS is held to one thread inside each worker, so the workers share the cores. A process
with other threads running (the ROS nodes' background solves) is not forked — fork is unsafe
there — and runs the items itself, one after another, as one worker does and as a worker
does with work of its own.

Branch and bound runs on them the blocks of start states of its prefix searches
(:mod:`psomdp_core.solvers.parallel_search`), the rollouts of its first plans and the
open-loop passes of its check-in bounds (:mod:`psomdp_core.solvers.seeding`,
:mod:`psomdp_core.solvers.tail_bounds`).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from pathlib import Path
import signal
import threading
from typing import Callable, List, Optional, Sequence, Tuple, TypeVar

Item = TypeVar('Item')
Result = TypeVar('Result')

MIN_FORKED_STATES = 10_000
"""Models with fewer states run their per-state work without forking (:func:`worth_forking`):
a fork costs 10–40 ms, an open-loop pass of a 100×100 grid about 30 ms."""

STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
"""The signals that stop a solve: the parent's to handle, a worker's only as its pool ends it."""
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>: the signal a process gets when its parent ends

_WORK: Optional[Callable] = None
"""The work function of the map being run, for forked workers to inherit."""


CGROUP_ROOT = Path('/sys/fs/cgroup')
"""Where the cgroup file systems are mounted: cgroup v2 itself, v1's cpu controller in ``cpu``."""
PROC_CGROUP = Path('/proc/self/cgroup')
"""This process's cgroups: ``0::PATH`` (v2), ``N:cpu,cpuacct:PATH`` (v1)."""


def available_cores(cgroup_root: Path = CGROUP_ROOT, proc_cgroup: Path = PROC_CGROUP) -> int:
    """
    Return the cores this process may run on: its CPU affinity, capped by a cgroup CPU quota.

    A container started with ``--cpus=4`` on a 64-core host may use 4 cores' worth of time
    although all 64 are in its affinity; forking 64 workers there would only slow it down.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    quota = cpu_quota(cgroup_root, proc_cgroup)
    return cores if quota is None else max(1, min(cores, math.ceil(quota)))


@functools.lru_cache(maxsize=None)
def cpu_quota(cgroup_root: Path = CGROUP_ROOT, proc_cgroup: Path = PROC_CGROUP) -> Optional[float]:
    """
    Return the smallest CPU quota, in cores, of this process's cgroup and its ancestors.

    cgroup v2's ``cpu.max`` holds "QUOTA PERIOD" or "max PERIOD"; v1's ``cpu.cfs_quota_us``
    (-1 for none) and ``cpu.cfs_period_us``. None where no quota is set or readable. It is
    read once per process and pair of paths: reading the files took about 80 µs, a tenth of
    a solve of the 24-state rover_4x7 map at κ = 4.
    """
    quotas = [_quota(files) for files in _quota_files(cgroup_root, proc_cgroup)]
    return min((quota for quota in quotas if quota is not None), default=None)


def _quota_files(cgroup_root: Path, proc_cgroup: Path) -> List[Tuple[Path, ...]]:
    """Return the quota files of this process's cgroups, from its own up to the root's."""
    try:
        lines = proc_cgroup.read_text().splitlines()
    except OSError:
        lines = []
    files = []
    for line in lines:
        fields = line.split(':', 2)
        if len(fields) != 3:
            continue
        _, controllers, path = fields
        if controllers == '':
            directory, names = cgroup_root, ('cpu.max',)
        elif 'cpu' in controllers.split(','):
            directory, names = cgroup_root / 'cpu', ('cpu.cfs_quota_us', 'cpu.cfs_period_us')
        else:
            continue
        own = directory / path.lstrip('/')
        for level in [own, *own.parents]:
            files.append(tuple(level / name for name in names))
            if level == directory:
                break
    return files


def _quota(files: Tuple[Path, ...]) -> Optional[float]:
    """Return the quota in cores that ``files`` (cpu.max, or v1's quota and period) set."""
    try:
        fields = ' '.join(path.read_text() for path in files).split()
    except OSError:
        return None
    if len(fields) != 2 or fields[0] in ('max', '-1'):
        return None
    try:
        quota, period = float(fields[0]), float(fields[1])
    except ValueError:
        return None
    return quota / period if quota > 0 and period > 0 else None


def worth_forking(num_states: int, workers: int) -> int:
    """Return ``workers`` for a model of ``num_states`` states; 1 below ``MIN_FORKED_STATES``."""
    return workers if num_states >= MIN_FORKED_STATES else 1


def consecutive_blocks(count: int, parts: int) -> List[slice]:
    """Return at most ``parts`` slices of nearly equal length, none empty, covering 0 … count−1."""
    bounds = [count * part // parts for part in range(parts + 1)]
    return [slice(low, high) for low, high in zip(bounds[:-1], bounds[1:]) if high > low]


def can_fork() -> bool:
    """
    Return whether this process may fork workers: not inside a worker, and no other thread.

    Forking a process whose other threads may hold a lock (a ROS node's executor, a Jupyter
    kernel's heartbeat) can deadlock the child, so such a process runs its items itself.
    """
    import multiprocessing  # only where used: `psomdp --help` need not import it

    return threading.active_count() == 1 and not multiprocessing.current_process().daemon


def will_fork(workers: int, count: int) -> bool:
    """Return whether :func:`forked_map` of ``count`` items on ``workers`` forks workers."""
    return workers > 1 and count > 1 and can_fork()


def forked_map(
    work: Callable[[Item], Result], items: Sequence[Item], workers: int
) -> List[Result]:
    """
    Return ``[work(item) for item in items]``, computed by up to ``workers`` forked processes.

    The results are those of calling ``work`` in this process, in the order of ``items``.
    """
    if not will_fork(workers, len(items)):
        return [work(item) for item in items]
    import multiprocessing

    global _WORK
    _WORK = work
    try:
        context = multiprocessing.get_context('fork')
        # Workers are forked with SIGINT and SIGTERM blocked (and so is the pool's thread that
        # replaces them), until each has its own handlers: a Ctrl-C to the process group while
        # the pool started raised KeyboardInterrupt in a worker's start, and the pool waited for
        # it for good. A signal to this process meanwhile is held, not lost.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            starting = (blas_thread_limiter(), os.getpid())
            pool = context.Pool(min(workers, len(items)), _start_worker, starting)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        with pool:
            return pool.map(_run_item, items, chunksize=1)
    finally:
        _WORK = None


def blas_thread_limiter() -> Callable[[int], object]:
    """
    Return threadpoolctl's ``threadpool_limits``, or a function that limits nothing.

    threadpoolctl is a pip requirement, but no rosdep key installs it: on a ROS install
    without it a forked solve ended with ModuleNotFoundError. The workers' BLAS then keeps
    the thread count it has (``OPENBLAS_NUM_THREADS`` and the like still set it).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return _no_limits
    return threadpool_limits


def _no_limits(threads: int) -> contextlib.nullcontext:
    """Limit nothing (:func:`blas_thread_limiter` without threadpoolctl); a context of nothing."""
    return contextlib.nullcontext()


def _start_worker(threadpool_limits: Callable, parent: int) -> None:
    """
    Start a worker of process ``parent``: the signals of a worker, numpy's BLAS on one thread.

    The parent's handlers (a node or the command line turns SIGINT, SIGTERM and SIGHUP into
    exceptions) are not inherited: a worker ignores SIGINT, which the parent handles (one sent
    while it started is dropped), and ends quietly on the SIGTERM the parent's pool sends it
    when it is done or interrupted, or on a SIGHUP unless the parent ignores it (``nohup``:
    the workers died at a hangup and the parent waited for them for good). All were blocked
    until here (:func:`forked_map`). On Linux the kernel sends it SIGTERM when the parent
    ends, however it ends (killed outright, the workers ran on as orphans and wrote
    BrokenPipeError tracebacks).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if signal.getsignal(signal.SIGHUP) != signal.SIG_IGN:  # under nohup, ignored as the parent
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    _end_with(parent)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    threadpool_limits(1)


def _end_with(parent: int) -> None:
    """Have this process sent SIGTERM when ``parent`` ends (Linux's PR_SET_PDEATHSIG)."""
    import ctypes  # only where used

    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # not Linux: no such call
        return
    prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # it ended before the call: the signal would never come
        os.kill(os.getpid(), signal.SIGTERM)


def _run_item(item):
    """Run the inherited work function on one item (in a worker)."""
    return _WORK(item)
