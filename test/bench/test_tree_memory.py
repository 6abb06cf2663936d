"""bench/tree_memory.py: the memory of a process tree, sampled from outside."""

from __future__ import annotations

import os
import subprocess
import sys

from bench import tree_memory
from bench.tree_memory import process_tree, run_sampled, tree_pss_mib
import pytest

# A parent holding 200 MiB that forks a worker touching none of it, then both wait.
FORKING_CHILD = """
import os, sys, time
held = b'x' * (200 * 1024 * 1024)
if os.fork() == 0:
    time.sleep(1.5)
    os._exit(0)
time.sleep(1.5)
os.wait()
print('done')
"""


def test_a_forked_tree_counts_its_shared_pages_once(monkeypatch):
    monkeypatch.setattr(tree_memory, 'SAMPLE_SECONDS', 0.1)
    done, peak = run_sampled([sys.executable, '-c', FORKING_CHILD], timeout=30)
    assert done.returncode == 0 and done.stdout.strip() == 'done'
    # Two processes share the 200 MiB; their resident sets would count it twice.
    assert 190 < peak < 320


def test_the_tree_of_a_process_holds_its_children():
    with subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)']) as child:
        try:
            assert child.pid in process_tree(os.getpid())
            assert tree_pss_mib(child.pid) > 0
        finally:
            child.kill()
    assert tree_pss_mib(child.pid) == 0.0


def test_a_child_past_its_timeout_is_killed():
    with pytest.raises(subprocess.TimeoutExpired):
        run_sampled([sys.executable, '-c', 'import time; time.sleep(30)'], timeout=0.5)


def test_a_child_ending_before_the_first_sample_has_no_peak(monkeypatch):
    # A first sample later than any start-up of Python, however loaded the machine.
    monkeypatch.setattr(tree_memory, 'SAMPLE_SECONDS', 25.0)
    done, peak = run_sampled([sys.executable, '-c', 'pass'], timeout=30)
    assert done.returncode == 0 and peak is None
