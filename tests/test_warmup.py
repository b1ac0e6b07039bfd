"""The setup command's warm-up (:mod:`tdeadrc.paper.warmup`), run in a fresh compiled-code
cache, leaves a later process that runs the same scenario nothing to compile: each of its
loops is loaded from the cache (numba's own hit and miss counters say so).

A module of its own (apart from test_compile_once.py and test_warmup_workers.py): its test
fills a fresh cache in a process of its own for a quarter of a minute, and as small modules
the long tests can run on the two test processes at once.
"""

from __future__ import annotations

import pytest
from freshcache import warm_then_probe

# these tests check the level each run chooses itself (see tests/conftest.py)
pytestmark = pytest.mark.auto_loop_level


@pytest.mark.slow
def test_warm_up_leaves_the_first_run_nothing_to_compile(tmp_path):
    # the setup command's warm-up (tdeadrc.paper.warmup) in one process; a later process
    # running the same scenario loads every loop from the cache and compiles none
    counts = warm_then_probe(
        tmp_path / "cache", "from tdeadrc.paper.warmup import warm_up\nwarm_up(['fopdt'])",
        '''
            import json, tdeadrc
            scn = tdeadrc.load_scenario("fopdt")
            kernels = set()
            from tdeadrc.sim.build import compile_run
            for c in scn.controllers:
                tdeadrc.simulate(scn, c.name, record=False)
                kernels.add(compile_run(scn, c).kernel)
            print(json.dumps([[sum(k.stats.cache_misses.values()),
                               sum(k.stats.cache_hits.values())] for k in kernels]))
        ''')
    assert counts and all(miss == 0 and hit >= 1 for miss, hit in counts)
