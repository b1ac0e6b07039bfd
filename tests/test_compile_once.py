"""One compilation per machine: processes that need the same cached function at once
compile it once between them (tdeadrc._jit.compile_lock, compile_once).  That the warm-ups
leave nothing to compile is checked in test_warmup.py and test_warmup_workers.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

from tdeadrc import _jit

# these tests check the level each run chooses itself (see tests/conftest.py)
pytestmark = pytest.mark.auto_loop_level

_MODULE = '''
import numba

@numba.njit(cache=True)
def f(x):
    acc = 0.0
    for i in range(x.shape[0]):
        acc += x[i] * x[i] - 0.5 * x[i]
    return acc
'''

# waits for the go file, then compiles f through compile_once and reports whether it was
# compiled here or loaded from the cache
_WORKER = '''
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from tdeadrc import _jit
import nbmod

print("ready", flush=True)
go = os.path.join(sys.argv[1], "go")
while not os.path.exists(go):
    time.sleep(0.005)
_jit.compile_once(nbmod.f, (np.zeros(3),))
print(json.dumps({"hits": sum(nbmod.f._cache_hits.values()),
                  "misses": sum(nbmod.f._cache_misses.values())}))
'''


def test_two_processes_starting_together_compile_once(tmp_path):
    (tmp_path / "nbmod.py").write_text(textwrap.dedent(_MODULE))
    worker = tmp_path / "worker.py"
    worker.write_text(_WORKER)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    procs = [subprocess.Popen([sys.executable, str(worker), str(tmp_path)], env=env,
                              stdout=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:                      # both imported and waiting
        assert p.stdout.readline().strip() == "ready"
    (tmp_path / "go").write_text("")
    outs = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert sorted((o["misses"], o["hits"]) for o in outs) == [(0, 1), (1, 0)]


def test_compile_lock_waits_for_another_process_holding_it():
    holder = subprocess.Popen(
        [sys.executable, "-c", "import time; from tdeadrc import _jit\n"
         "with _jit.compile_lock('probe-lock'):\n"
         "    print('held', flush=True); time.sleep(1.5)\n"
         "print('released', flush=True)"],
        stdout=subprocess.PIPE, text=True,
        # the lock file of this process: the same compiled-code cache folder
        env=dict(os.environ, NUMBA_CACHE_DIR=str(_jit.generated_dir().parent)))
    try:
        assert holder.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        with _jit.compile_lock("probe-lock"):
            waited = time.monotonic() - t0
            # the holder gave it up before this process got it
            assert holder.stdout.readline().strip() == "released"
        assert waited > 0.5
    finally:
        holder.kill()
        holder.wait()


def test_compile_once_leaves_uncached_and_compiled_functions_alone():
    fn = _jit.jit_nocache_loop(lambda x: x + 1.0)
    assert _jit.compile_once(fn, (1.0,)) is False and not fn.overloads
    import tdeadrc
    from tdeadrc.sim.metrics import metric_vector

    tdeadrc.simulate(tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.2"]), "ADRC-DI")
    assert metric_vector.overloads
    # already compiled: it returns before looking at the arguments
    assert _jit.compile_once(metric_vector, (object(),)) is True
