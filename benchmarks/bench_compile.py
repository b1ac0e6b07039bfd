"""Where users wait for the compiler: first result after a plant edit, reproduce from an
empty cache, and the steady state those must not slow down.

Usage::

    python benchmarks/bench_compile.py [--parts edit,params,reproduce,warmup,steady]
        [--rounds N] [--repeat N]

* *edit*: a nonlinear plant (the shipped pendulum) whose expression text is new (a
  negligible term with a random constant), simulated in a fresh process: the wall time
  of its first ``simulate`` (code generation, compilation or cache load, the run) and of
  the whole process (imports, TOML validation with sympy parsing included).  Each round
  takes a fresh compiled-code cache, runs one plant in it (``cold``: nothing compiled
  yet), then another new expression (``edit``: what editing a plant file costs once the
  package has run before), then that same plant again (``again``: a warm cache).  For
  TDE-ADRC beside the scenario's two other ADRC controllers (their shared family loop)
  and alone (its structure's loop).
  Beside the CPU time, the wall time is split into the time the process's main thread
  waited for a CPU while runnable (other work on the machine) and the time it was
  blocked (files, locks, sleeping; Linux's schedstat), which tells contention from a
  serial wait.
* *params*: after the ``edit`` plant, the same expressions with other parameter values,
  gains and delays in a new process, and the number of closed loops that process
  compiled (numba's cache misses; loaded loops are hits) and of functions of any kind
  compiled during the ``simulate`` (numba's compile events, and the plant's C-callable
  step and output when they were not loaded from the cache): both must be 0.  With these
  numbers TDE-ADRC alone diverges, so its stopped run's diagnosis is in the figure.
* *reproduce*: ``tdeadrc reproduce`` wall and CPU time with an empty cache, then warm.
* *warmup*: a new install: the setup command's warm-up (``python -m
  tdeadrc.paper.warmup``) into an empty cache, then the first ``reproduce``.
* *steady*: ns per step of the compiled loop alone (best of ``--repeat``; wall time and
  the CPU time of the calling thread, which time spent descheduled by other work does not
  inflate), for Section
  4.4's TDE-PESO-ADRC (LTI, the C yardstick's case) and the pendulum's TDE-ADRC (RK4),
  beside the other controllers and alone.

Every figure is printed per round and as a median over ``--rounds``; the machine may be
shared, so run the code being compared in alternation and compare medians.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import resource
import statistics
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from numba.core import event


class Count(event.Listener):
    # every function numba compiles in this process (a cache load is not a compilation)
    names = []

    def on_start(self, ev):
        pass

    def on_end(self, ev):
        self.names.append(ev.data["dispatcher"].py_func.__qualname__)


import tdeadrc
from tdeadrc.scenario.config import validate_scenario
d = tdeadrc.load_scenario("plant-pendulum").model_dump()
tag, alone, params = json.loads(sys.argv[1])
d["plant"]["f"][1] += " + %re-300*t" % tag   # new text (negligible term): a new plant
if alone:
    d["controllers"] = [c for c in d["controllers"] if c["name"] == "TDE-ADRC"]
if params:      # other numbers only: parameters, a gain, the delays
    for k in d["plant"]["params"]:
        d["plant"]["params"][k] *= 1.01
    d["plant"]["input_delay"] = d["plant"].get("input_delay", 0.0) + 0.001
    for c in d["controllers"]:
        if c["nlsef"]["kind"] == "fhan":
            c["nlsef"]["r"] *= 1.02
        if c.get("tde"):
            c["tde"]["eta"] *= 1.1
scn = validate_scenario(d)


def sched():
    # this thread's time on a CPU and time spent runnable but waiting for one [s]
    # (Linux schedstat; None elsewhere)
    try:
        with open("/proc/thread-self/schedstat") as f:
            on, wait = f.read().split()[:2]
        return int(on) * 1e-9, int(wait) * 1e-9
    except (OSError, ValueError):
        return None


s1 = sched()
t1 = time.perf_counter()
c1 = time.process_time()
with event.install_listener("numba:compile", Count()):
    res = tdeadrc.simulate(scn, "TDE-ADRC", record=False)
t2 = time.perf_counter()
c2 = time.process_time()
s2 = sched()
runq = None if s1 is None else s2[1] - s1[1]
# the rest of the wall time: neither on a CPU nor waiting for one (files, locks, sleep)
blocked = None if s1 is None else (t2 - t1) - (s2[0] - s1[0]) - runq
from tdeadrc.sim import loop
import numba
misses = hits = 0
for name, mod in list(sys.modules.items()):
    if name.startswith("_tdeadrc_gen_run_loop"):
        fn = getattr(mod, "run_loop", None)
        if fn is not None:
            misses += sum(fn.stats.cache_misses.values())
            hits += sum(fn.stats.cache_hits.values())
    elif name.startswith("_tdeadrc_gen_plant"):
        # a plant's C-callable step and output (numba cfuncs) send no compile event: one
        # not loaded from the cache was compiled in this process
        for attr in ("c_output", "c_advance"):
            fn = getattr(mod, attr, None)
            if fn is not None and fn.cache_hits == 0:
                Count.names.append(attr)
print(json.dumps({"simulate": t2 - t1, "cpu": c2 - c1, "process": t2 - t0, "loop_misses": misses,
                  "loop_hits": hits, "runq": runq, "blocked": blocked,
                  "functions": len(Count.names), "status": res.status}))
"""


def _child(tag: float, alone: bool, cache: str, params: bool = False) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps([tag, alone, params])],
                         capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_edit(rounds: int, with_params: bool) -> None:
    for alone, what in ((False, "beside the two other ADRC controllers"),
                        (True, "alone in its scenario")):
        rows: dict[str, list[dict]] = {}
        for r in range(rounds):
            with tempfile.TemporaryDirectory() as tmp:
                cache = os.path.join(tmp, "cache")
                edited = random.random()
                runs = [("cold", random.random(), False), ("edit", edited, False),
                        ("again", edited, False)]
                if with_params:
                    runs.append(("params", edited, True))
                for label, tag, params in runs:
                    res = _child(tag, alone, cache, params)
                    rows.setdefault(label, []).append(res)
                    print(f"  round {r + 1} {label:6s}: first simulate {res['simulate']:6.2f} s "
                          f"({res['cpu']:5.2f} s CPU{_waits(res)}), "
                          f"process {res['process']:6.2f} s, loops compiled "
                          f"{res['loop_misses']}, loaded {res['loop_hits']}, functions "
                          f"compiled {res['functions']}, {res['status']}", flush=True)
        print(f"TDE-ADRC on a new pendulum expression, {what} (medians of {rounds}):")
        for label, rs in rows.items():
            print(f"  {label:6s}: first simulate {_med(rs, 'simulate'):6.2f} s "
                  f"({_med(rs, 'cpu'):5.2f} s CPU{_waits(rs)}), process "
                  f"{_med(rs, 'process'):6.2f} s, loops compiled "
                  f"{max(x['loop_misses'] for x in rs)}, functions compiled "
                  f"{max(x['functions'] for x in rs)} (most in a round)", flush=True)


def _med(rows: list[dict], key: str) -> float:
    return statistics.median(x[key] for x in rows)


def _waits(res: dict | list[dict]) -> str:
    """Where the wall time beyond the CPU time went: waiting for a CPU (other work on the
    machine) or blocked (files, locks); medians for a list of rounds."""
    rows = res if isinstance(res, list) else [res]
    if any(x.get("runq") is None for x in rows):
        return ""
    return (f"; waiting for a CPU {_med(rows, 'runq'):5.2f} s, "
            f"blocked {_med(rows, 'blocked'):5.2f} s")


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _reproduce(out: str, cache: str) -> tuple[float, float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0, c0 = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, "-m", "tdeadrc.cli", "reproduce", "--quiet", "--out", out],
                   env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _cpu() - c0


def bench_reproduce(rounds: int) -> None:
    cold, warm = [], []
    for r in range(rounds):
        with tempfile.TemporaryDirectory() as tmp:
            cache = os.path.join(tmp, "cache")
            cold.append(_reproduce(os.path.join(tmp, "a"), cache))
            warm.append(_reproduce(os.path.join(tmp, "b"), cache))
        print(f"  round {r + 1}: empty cache {cold[-1][0]:5.1f} s wall ({cold[-1][1]:5.1f} s "
              f"CPU), warm {warm[-1][0]:5.1f} s wall ({warm[-1][1]:5.1f} s CPU), ratio "
              f"{cold[-1][0] / warm[-1][0]:.2f}", flush=True)
    cw, cc = (statistics.median(x[i] for x in cold) for i in (0, 1))
    ww, wc = (statistics.median(x[i] for x in warm) for i in (0, 1))
    print(f"tdeadrc reproduce (medians of {rounds}): empty cache {cw:.1f} s wall "
          f"({cc:.1f} s CPU), warm {ww:.1f} s wall ({wc:.1f} s CPU), ratio {cw / ww:.2f}",
          flush=True)


def bench_warmup(rounds: int) -> None:
    # what a new install does: the setup command's warm-up, then the first reproduce
    rows = []
    for r in range(rounds):
        with tempfile.TemporaryDirectory() as tmp:
            cache = os.path.join(tmp, "cache")
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            t0, c0 = time.perf_counter(), _cpu()
            subprocess.run([sys.executable, "-m", "tdeadrc.paper.warmup"], env=env, check=True,
                           stdout=subprocess.DEVNULL)
            warm = (time.perf_counter() - t0, _cpu() - c0)
            first = _reproduce(os.path.join(tmp, "a"), cache)
        rows.append((warm, first))
        print(f"  round {r + 1}: warm-up {warm[0]:5.1f} s wall ({warm[1]:5.1f} s CPU), then "
              f"the first reproduce {first[0]:5.1f} s wall ({first[1]:5.1f} s CPU)", flush=True)
    med = [statistics.median(x[i][j] for x in rows) for i in (0, 1) for j in (0, 1)]
    print(f"setup warm-up (medians of {rounds}): {med[0]:.1f} s wall ({med[1]:.1f} s CPU); "
          f"first reproduce after it {med[2]:.1f} s wall ({med[3]:.1f} s CPU)", flush=True)


def bench_steady(repeat: int) -> None:
    import numpy as np

    import tdeadrc
    from tdeadrc.scenario.config import validate_scenario
    from tdeadrc.sim import loop
    from tdeadrc.sim.build import compile_run

    def ns_per_step(scn, name: str) -> tuple[float, str]:
        run = compile_run(scn, scn.controller(name))
        args = run.kernel_args()
        y = np.zeros(run.n_steps)
        rec = np.zeros((0, loop.NREC))
        run.kernel(*args, y, rec, np.zeros(loop.NEFF))
        best = cpu = float("inf")
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.thread_time()
            run.kernel(*args, y, rec, np.zeros(loop.NEFF))
            cpu = min(cpu, time.thread_time() - c0)
            best = min(best, time.perf_counter() - t0)
        return best / run.n_steps * 1e9, cpu / run.n_steps * 1e9, run.level

    cases = []
    s44 = tdeadrc.load_scenario("paper-4.4")
    d = s44.model_dump()
    d["controllers"] = [c for c in d["controllers"] if c["name"] == "TDE-PESO-ADRC"]
    cases += [("paper-4.4 TDE-PESO-ADRC (LTI)", s44, "TDE-PESO-ADRC"),
              ("paper-4.4 TDE-PESO-ADRC (LTI)", validate_scenario(d), "TDE-PESO-ADRC")]
    pend = tdeadrc.load_scenario("plant-pendulum")
    d = pend.model_dump()
    d["simulation"]["t_final"] = 40.0
    full = validate_scenario(d)
    d["controllers"] = [c for c in d["controllers"] if c["name"] == "TDE-ADRC"]
    cases += [("pendulum TDE-ADRC 40 s (RK4)", full, "TDE-ADRC"),
              ("pendulum TDE-ADRC 40 s (RK4)", validate_scenario(d), "TDE-ADRC")]
    for what, scn, name in cases:
        ns, cpu, level = ns_per_step(scn, name)
        print(f"{what:30s} {level:9s} loop: {ns:6.1f} ns/step wall, {cpu:6.1f} ns/step CPU "
              f"of its thread (best of {repeat})", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="edit,params,reproduce,warmup,steady")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    if "edit" in parts or "params" in parts:
        bench_edit(args.rounds, "params" in parts)
    if "reproduce" in parts:
        bench_reproduce(args.rounds)
    if "warmup" in parts:
        bench_warmup(args.rounds)
    if "steady" in parts:
        bench_steady(args.repeat)


if __name__ == "__main__":
    main()
