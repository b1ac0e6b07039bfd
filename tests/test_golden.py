"""Bit-identity guard: the outputs of every shipped scenario, and of ``reproduce``, against
committed SHA-256 digests.

Refactorings (moving modules, specialising the kernel) must leave every number unchanged.
When a change is *meant* to alter results, regenerate the digests with
``python tests/test_golden.py --update`` and say why in the commit message.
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


def run_digests() -> dict[str, str]:
    """``"scenario/controller/channel" -> digest`` of every recorded channel of every run."""
    out = {}
    for name in SCENARIOS:
        for cname, res in tdeadrc.simulate_all(tdeadrc.load_scenario(name)).items():
            for ch, v in res.signals.items():
                out[f"{name}/{cname}/{ch}"] = _digest(v)
    return out


def _golden() -> dict:
    return json.loads(GOLDEN.read_text())


def test_every_run_bit_identical():
    got = run_digests()
    want = _golden()["runs"]
    assert sorted(got) == sorted(want)
    changed = [k for k in want if got[k] != want[k]]
    assert not changed, f"{len(changed)} channels changed, e.g. {changed[:5]}"


@pytest.mark.slow
def test_reproduce_results_json_bit_identical(tmp_path):
    from tdeadrc.cli.main import main

    assert main(["reproduce", "--out", str(tmp_path), "--quiet"]) == 0
    digest = hashlib.sha256((tmp_path / "results.json").read_bytes()).hexdigest()
    assert digest == _golden()["results_json"]


if __name__ == "__main__" and "--update" in sys.argv:
    import tempfile

    from tdeadrc.cli.main import main

    with tempfile.TemporaryDirectory() as d:
        main(["reproduce", "--out", d, "--quiet"])
        rj = hashlib.sha256((Path(d) / "results.json").read_bytes()).hexdigest()
    GOLDEN.write_text(json.dumps({"results_json": rj, "runs": run_digests()}, indent=1,
                                 sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
