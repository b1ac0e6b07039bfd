"""What reproduce's worker compiles first (``tdeadrc.paper.workers._warm_up``), run in a
fresh compiled-code cache, is what a run of the paper compiles: a later process that runs
the experiments loads every loop and function from the cache and compiles none (numba's
own hit and miss counters say so).

A module of its own (apart from test_compile_once.py and test_warmup.py): its test fills a
fresh cache in a process of its own, and as small modules the long tests can run on the
two test processes at once.
"""

from __future__ import annotations

import pytest
from freshcache import warm_then_probe

# these tests check the level each run chooses itself (see tests/conftest.py)
pytestmark = pytest.mark.auto_loop_level


@pytest.mark.slow
def test_reproduce_worker_warm_up_leaves_the_runs_nothing_to_compile(tmp_path):
    # what reproduce's worker compiles first (indices, status, the analyses' status check)
    # and then (the experiments' loops) is what a run of the paper compiles: a process
    # that runs one afterwards loads all of it from the cache (none compiled twice)
    counts = warm_then_probe(
        tmp_path / "cache", "from tdeadrc.paper.workers import _warm_up\n"
        "_warm_up(('4.1', '4.4'))", '''
            import json, tdeadrc
            from tdeadrc.analysis.delaysweep import convergence
            from tdeadrc.sim import metrics, status
            from tdeadrc.sim.build import compile_run
            fns = {"metric_vector": metrics.metric_vector, "classify_run": status.classify_run,
                   "classify": status.classify}
            for name in ("paper-4.1", "paper-4.4"):
                scn = tdeadrc.load_scenario(name)
                for c in scn.controllers:
                    res = tdeadrc.simulate(scn, c.name, record=False)
                    fns[name + " " + c.name] = compile_run(scn, c).kernel
            convergence(res)
            out = {}
            for k, f in fns.items():
                d = getattr(f, "dispatcher", f)    # a nonlinear plant's PlantLoop
                out[k] = [sum(d.stats.cache_misses.values()), sum(d.stats.cache_hits.values())]
            print(json.dumps(out))
        ''')
    assert len(counts) == 3 + 8
    assert all(miss == 0 and hit >= 1 for miss, hit in counts.values()), counts
