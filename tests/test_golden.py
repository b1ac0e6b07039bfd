"""Bit-identity guard: the outputs of every shipped scenario, and of ``reproduce``, against
committed SHA-256 digests.

Refactorings (moving modules, specialising the kernel) must leave every number unchanged.

The digests are kept per numerical platform.  The plant matrices come from
``scipy.linalg.expm``, and the last bits of a few entries can depend on the machine, most
likely on the BLAS kernels OpenBLAS picks for its CPU (between two x86-64 machines the first
entry of the paper plant's ZOH input column differed by one unit in the last place, the rest
of that ZOH was identical); the closed loop carries such a bit into every later sample.  So a
platform is named by the bits of that one ZOH (:func:`platform`), and each platform has its
own complete set of digests.  A platform with no recorded set fails the test with a message
saying how to record one (it is never skipped).

``python tests/test_golden.py --update`` records, or replaces, the current platform's set;
run it on a checkout whose results are known to be right.  When a change is *meant* to alter
results, ``--update --reset`` keeps only the current platform's new set (the others cannot
be regenerated on this machine); say why in the commit message.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import tdeadrc

GOLDEN = Path(__file__).resolve().parent / "golden" / "digests.json"
SCENARIOS = ("paper-4.1", "paper-4.2", "paper-4.3", "paper-4.4", "paper-4.6",
             "study-delay-robustness", "study-tde-sensitivity")


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()


def platform() -> str:
    """Fingerprint of this machine's arithmetic: digest of the paper plant's ZOH matrices
    (``2/(s^2 + 3s + 2)`` at ``dt = 1 ms``, as every paper run discretises it)."""
    from tdeadrc.blocks.linalg import zoh

    Ad, Bd = zoh(np.array([[-3.0, 1.0], [-2.0, 0.0]]), np.array([0.0, 2.0]), 0.001)
    return hashlib.sha256(Ad.tobytes() + Bd.tobytes()).hexdigest()[:16]


def run_digests() -> dict[str, str]:
    """``"scenario/controller/channel" -> digest`` of every recorded channel of every run."""
    out = {}
    for name in SCENARIOS:
        for cname, res in tdeadrc.simulate_all(tdeadrc.load_scenario(name)).items():
            for ch, v in res.signals.items():
                out[f"{name}/{cname}/{ch}"] = _digest(v)
    return out


def _golden() -> dict:
    """This platform's recorded digests (``results_json``, ``runs``)."""
    platforms = json.loads(GOLDEN.read_text())["platforms"]
    key = platform()
    if key not in platforms:
        pytest.fail(f"no golden digests for numerical platform {key} (recorded: "
                    f"{', '.join(sorted(platforms))}); on a checkout whose results are known "
                    "to be right, run `python tests/test_golden.py --update` and commit "
                    "tests/golden/digests.json", pytrace=False)
    return platforms[key]


def test_platform_sets_are_complete():
    # every recorded platform covers the same runs and channels
    platforms = json.loads(GOLDEN.read_text())["platforms"]
    keys = [sorted(p["runs"]) for p in platforms.values()]
    assert platforms and all(k == keys[0] for k in keys)
    assert all(len(p["results_json"]) == 64 for p in platforms.values())


def test_every_run_bit_identical():
    got = run_digests()
    want = _golden()["runs"]
    assert sorted(got) == sorted(want)
    changed = [k for k in want if got[k] != want[k]]
    assert not changed, f"{len(changed)} channels changed, e.g. {changed[:5]}"


@pytest.mark.slow
def test_reproduce_results_json_bit_identical(tmp_path):
    # in this process and serially (``--jobs 1``); tests/test_cli.py checks the default
    # run, with its report parts in worker processes, against the same digest, so the two
    # ways give the same file
    from tdeadrc.cli.main import main

    assert main(["reproduce", "--out", str(tmp_path), "--quiet", "--jobs", "1"]) == 0
    digest = hashlib.sha256((tmp_path / "results.json").read_bytes()).hexdigest()
    assert digest == _golden()["results_json"]


if __name__ == "__main__" and "--update" in sys.argv:
    import tempfile

    from tdeadrc.cli.main import main

    with tempfile.TemporaryDirectory() as d:
        main(["reproduce", "--out", d, "--quiet"])
        rj = hashlib.sha256((Path(d) / "results.json").read_bytes()).hexdigest()
    keep = GOLDEN.exists() and "--reset" not in sys.argv
    data = json.loads(GOLDEN.read_text()) if keep else {"platforms": {}}
    data["platforms"][platform()] = {"results_json": rj, "runs": run_digests()}
    GOLDEN.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote platform {platform()} to {GOLDEN}")
