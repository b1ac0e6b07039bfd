"""Speed of the exported C controller: ns per ``ctrl_step``, and in a C plant loop against the yardstick.

Case: TDE-PESO-ADRC in the conditions of Section 4.4 (scenario ``paper-4.4``), 40 s at
dt = 1 ms (40,001 steps).  The script

1. exports the controller with :func:`tdeadrc.deploy.export_c.export_c` (double precision, and
   single precision for the accuracy line) into a temporary directory;
2. builds ``c_yardstick/loop44_export.c`` (the yardstick's plant with the exported
   controller linked in as its own object file, ``-O2 -std=c99 -ffp-contract=off``) and
   the yardstick ``c_yardstick/loop44.c`` with the same flags;
3. checks that both C loops give the simulation's output ``y`` bit for bit, and that the
   bare controller replayed on the simulation's ``(r, y)`` gives its commands bit for bit
   (the script exits with status 1 otherwise); prints ``max |Δy|`` of the closed loop with
   the single-precision controller;
4. times, interleaved in rounds (the machine may be shared): the bare controller on the
   recorded trace (ns per ``ctrl_step``), the exported-controller loop, the yardstick and
   the numba kernel (ns per closed-loop step).

    python benchmarks/bench_export_c.py [--rounds 20]
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_c_yardstick as yard  # noqa: E402  (the yardstick's builders and timers)

import tdeadrc  # noqa: E402
from tdeadrc.sim import loop  # noqa: E402
from tdeadrc.deploy.export_c import export_c  # noqa: E402

EXPORT_LOOP = HERE / "c_yardstick" / "loop44_export.c"
FLAGS = ["-O2", "-std=c99", "-ffp-contract=off"]


def build_export_loop(export_dir: Path, out: Path) -> Path:
    """Compile ``loop44_export.c`` against the export in ``export_dir`` into ``out``."""
    cc = yard.compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC or put cc on the PATH)")
    cmd = [cc, *FLAGS, "-shared", "-fPIC", "-I", str(export_dir), "-I", str(EXPORT_LOOP.parent),
           str(EXPORT_LOOP), str(export_dir / "ctrl.c"), str(yard.C_INDICES), "-o", str(out),
           "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20,
                    help="interleaved timing rounds (5 calls each)")
    args = ap.parse_args(argv)

    scn = tdeadrc.load_scenario(yard.SCENARIO)
    run = yard.load_run()
    N = run.n_steps
    res = tdeadrc.simulate(scn, yard.CONTROLLER)          # also compiles / loads numba
    r = np.ascontiguousarray(res.signals["r"])
    y_sim = np.ascontiguousarray(res.signals["y"])
    u_sim = res.signals["u"]
    print(f"{yard.SCENARIO} {yard.CONTROLLER}: {N} steps of {run.dt} s; C flags "
          f"{' '.join(FLAGS)}")

    failures = []
    with tempfile.TemporaryDirectory(prefix="tdeadrc-export-bench-") as tmp:
        tmp = Path(tmp)
        export_c(scn, yard.CONTROLLER, tmp / "double")
        export_c(scn, yard.CONTROLLER, tmp / "float", single=True)
        ex = yard.CLoop(build_export_loop(tmp / "double", tmp / "libloop44x.so"))
        exf = yard.CLoop(build_export_loop(tmp / "float", tmp / "libloop44xf.so"))
        yd = yard.CLoop(yard.build_library(FLAGS, tmp, "libloop44"))
        ex.lib.ctrlx_steps.restype = None
        ex.lib.ctrlx_steps.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64,
                                       ctypes.c_void_p]

        # -- accuracy ----------------------------------------------------------------------
        done_nb, y_nb = yard.numba_run(run)
        u = np.zeros(N)
        ex.lib.ctrlx_steps(r.ctypes.data, y_sim.ctypes.data, N, u.ctypes.data)
        same_u = np.array_equal(u, u_sim)
        print("\naccuracy against the simulation")
        print(f"  bare ctrl_step on the recorded (r, y): max|du| = "
              f"{np.max(np.abs(u - u_sim)):.3e}  {'bit-identical' if same_u else 'differs'}")
        if not same_u:
            failures.append("ctrl_step replay differs from the simulation")
        for name, lib in (("exported controller + C plant", ex), ("yardstick loop44.c", yd)):
            done, y = lib.run(run)
            same = done == done_nb and np.array_equal(y, y_nb)
            print(f"  {name:30s} max|dy| = {yard.max_abs_diff(y, y_nb):.3e}  "
                  f"{'bit-identical' if same else 'differs'}")
            if not same:
                failures.append(f"{name}: not bit-identical")
        done_f, y_f = exf.run(run)
        print(f"  {'float controller + C plant':30s} max|dy| = "
              f"{yard.max_abs_diff(y_f[:done_f], y_nb[:done_f]):.3e}  (max|y| = "
              f"{np.max(np.abs(y_nb)):.3g}; {done_f} of {N} steps)")

        # -- speed -------------------------------------------------------------------------
        y_buf = np.zeros(N)
        rec = np.zeros((0, loop.NREC))
        kargs = run.kernel_args()
        rp, yp, up = r.ctypes.data, y_sim.ctypes.data, u.ctypes.data
        steps = ex.lib.ctrlx_steps
        calls = {
            "bare ctrl_step": lambda: steps(rp, yp, N, up),
            "exported ctrl + C plant": ex.raw_call(run, y_buf),
            "yardstick loop44.c": yd.raw_call(run, y_buf),
            "numba kernel": lambda: loop.run_loop(*kargs, y_buf, rec, np.zeros(loop.NEFF)),
        }
        best = {k: v[0] for k, v in yard.best_interleaved(calls, args.rounds, 5).items()}
        print(f"\nbest of {args.rounds} interleaved rounds of 5 calls, {N} steps per call")
        for k, t in best.items():
            print(f"  {k:26s} {t * 1e3:7.3f} ms/call  {t / N * 1e9:6.1f} ns/step")
        ratio = best["exported ctrl + C plant"] / best["yardstick loop44.c"]
        print(f"  exported-controller loop / yardstick: {ratio:.2f} (the yardstick has the "
              f"controller inlined in its loop; the export is called across object files)")
    if failures:
        print("\nFAILED: " + "; ".join(failures))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
