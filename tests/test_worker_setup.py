"""Issue 35 (benchmarks/bench_scaling.py): what a worker process is set up with, and how the process executor's
pool hands out units (harness/worker_pool.py UnitQueue): by simulator, so two workers split the tasks."""

import subprocess
import sys
from types import SimpleNamespace

from harness.worker_pool import UnitQueue, sim_key


def test_one_thread_sets_torch_when_torch_is_imported_later_whatever_the_environment_says():
    code = ("import os, sys; from harness.executors import one_thread; one_thread(); "
            "assert 'torch' not in sys.modules; import torch; print(torch.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "2", "PYTHONPATH": ":".join(sys.path)})
    assert out.stdout.strip() == "1"


def _entry(task, i):
    return (SimpleNamespace(task=task, regime="id", i=i), None, None)


def test_a_worker_keeps_to_the_simulator_it_built_and_another_takes_a_free_task():
    q = UnitQueue()
    for i in range(3):
        q.append(_entry("A", i))
    for i in range(3):
        q.append(_entry("B", i))
    first = q.pop()  # nothing run yet: the oldest
    assert (first[0].task, first[0].i) == ("A", 0)
    a = sim_key(first[0])
    other = q.pop(ran=[], others={a: 1})  # a second worker: the task nobody is on
    assert other[0].task == "B"
    again = q.pop(ran=[a], others={sim_key(other[0]): 1})
    assert (again[0].task, again[0].i) == ("A", 1)  # the first worker stays on A
    assert q.pop(ran=[], others={a: 1, sim_key(other[0]): 1}, steal=lambda *k: False) is None  # not worth stealing
    q.appendleft(_entry("C", 9))  # put back after a worker died: before everything
    assert q.pop(ran=[a])[0].task == "C" and len(q) == 3
