"""rasterkern.parallel: every part runs once, with its own index, on any number of threads; an
exception a part raises reaches the caller; the shares of a range cover it exactly."""

import numba
import numpy as np
import pytest
from numba import njit

from rasterkern.parallel import KERNEL_OPTIONS, run_parts, share


@njit(**KERNEL_OPTIONS)
def _record_part(part, parts, calls, seen_parts, owner):
    calls[part] += 1
    seen_parts[part] = parts
    lo, hi = share(part, parts, owner.shape[0])
    for i in range(lo, hi):
        owner[i] = part


@njit(**KERNEL_OPTIONS)
def _fail_in_last_part(part, parts, out):
    if part == parts - 1:
        raise ValueError("the last part fails")
    out[part] = 1.0


def _threads():
    return sorted({1, min(2, numba.config.NUMBA_NUM_THREADS), numba.config.NUMBA_NUM_THREADS})


@pytest.mark.parametrize("threads", _threads())
def test_every_part_runs_once_and_the_shares_cover_the_range(threads):
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        calls = np.zeros(threads, np.int64)
        seen = np.zeros(threads, np.int64)
        owner = np.full(1001, -1, np.int64)
        run_parts(_record_part, calls, seen, owner)
    finally:
        numba.set_num_threads(previous)
    assert calls.tolist() == [1] * threads
    assert seen.tolist() == [threads] * threads
    # contiguous, in part order, nothing left out
    assert owner.min() == 0 and owner.max() == threads - 1
    assert np.all(np.diff(owner) >= 0)


@pytest.mark.parametrize("threads", _threads())
def test_an_exception_in_a_part_reaches_the_caller(threads):
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        with pytest.raises(ValueError, match="the last part fails"):
            run_parts(_fail_in_last_part, np.zeros(threads))
    finally:
        numba.set_num_threads(previous)


@pytest.mark.parametrize("n", [0, 1, 2, 7, 64, 1000])
@pytest.mark.parametrize("parts", [1, 2, 3, 8])
def test_shares_partition_the_range(n, parts):
    covered = []
    for p in range(parts):
        lo, hi = share(p, parts, n)
        assert 0 <= lo <= hi <= n
        covered.extend(range(lo, hi))
    assert covered == list(range(n))


_LAYER_SCRIPT = '''
import numba, numpy as np
from rasterkern.parallel import KERNEL_OPTIONS, run_parts, share

@numba.njit(**KERNEL_OPTIONS)
def record(part, parts, calls, owner):
    calls[part] += 1
    lo, hi = share(part, parts, owner.shape[0])
    for i in range(lo, hi):
        owner[i] = part

numba.set_num_threads(3)
calls = np.zeros(3, np.int64)
owner = np.full(100, -1, np.int64)
run_parts(record, calls, owner)
assert numba.threading_layer() == "workqueue", numba.threading_layer()
print(calls.tolist(), owner.min(), owner.max(), bool(np.all(np.diff(owner) >= 0)))
'''


def test_every_part_runs_once_on_the_workqueue_layer(tmp_path):
    """The launch goes through the threading layer's own entry point: on workqueue (which
    splits the work its own way, omp being the default here) every part still runs once,
    with its own index."""
    assert _on_workqueue(tmp_path, _LAYER_SCRIPT) == ["[1,", "1,", "1]", "0", "2", "True"]


def _on_workqueue(tmp_path, script_text: str) -> list:
    """The words ``script_text`` prints, run in a new process on Numba's workqueue layer
    with 3 threads (and a cache of its own); the process must exit normally."""
    import os
    import subprocess
    import sys
    script = tmp_path / "on_workqueue.py"
    script.write_text(script_text)
    env = dict(os.environ, NUMBA_THREADING_LAYER="workqueue", NUMBA_NUM_THREADS="3",
               NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, str(script)], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout.split()


_LAYER_THREADS_SCRIPT = '''
import threading
import numba, numpy as np
from rasterkern.parallel import KERNEL_OPTIONS, run_parts, share

@numba.njit(**KERNEL_OPTIONS)
def fill(part, parts, out, value):
    lo, hi = share(part, parts, out.shape[0])
    for i in range(lo, hi):
        out[i] = value

numba.set_num_threads(3)
wrong = []

def launches(k):
    numba.set_num_threads(3)
    out = np.zeros(1000, np.int64)
    for n in range(300):
        run_parts(fill, out, np.int64(k * 1000 + n))
        if not np.all(out == k * 1000 + n):
            wrong.append((k, n))

threads = [threading.Thread(target=launches, args=(k,)) for k in range(3)]
for t in threads:
    t.start()
for t in threads:
    t.join()
assert numba.threading_layer() == "workqueue", numba.threading_layer()
print("wrong", len(wrong))
'''


def test_python_threads_launch_at_once_on_the_workqueue_layer(tmp_path):
    """Numba's workqueue layer (its fallback where neither OpenMP nor TBB loads) aborts the
    process when two Python threads launch at once; the launches then take turns, so that
    several Python threads may render at once on any layer."""
    assert _on_workqueue(tmp_path, _LAYER_THREADS_SCRIPT) == ["wrong", "0"]
