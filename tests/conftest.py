"""Shared fixtures: shipped scenarios are loaded once per test session."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest

# Every run of the suite takes its family's shared loop (tdeadrc.sim.build.forced_level):
# the tests build hundreds of one-controller scenarios, which would otherwise compile a
# loop of their own structure each (half the suite's time went to that).  Both levels
# give the same numbers bit for bit (tests/test_specialise.py checks it); the tests
# marked ``auto_loop_level`` check the automatic choice and run without it.  Set here,
# before anything compiles, so that the CLI's subprocesses inherit it.
os.environ["TDEADRC_LOOP_LEVEL"] = "family"

import tdeadrc  # noqa: E402


@pytest.fixture(autouse=True)
def _auto_loop_level(request, monkeypatch):
    if request.node.get_closest_marker("auto_loop_level") is not None:
        monkeypatch.delenv("TDEADRC_LOOP_LEVEL")


@functools.lru_cache(maxsize=None)
def _load(name: str):
    return tdeadrc.load_scenario(name)


@functools.lru_cache(maxsize=None)
def _results(name: str):
    return tdeadrc.simulate_all(_load(name), record=True)


@pytest.fixture(scope="session")
def paper_results():
    """``paper_results("paper-4.2")`` -> {controller name: Result} (cached)."""
    return _results


@pytest.fixture(scope="session")
def paper_scenario():
    return _load


#: the paper's controller settings (Section 4, SPEC §4-§9), for tests that put the paper's
#: controllers on other plants or conditions; schema defaults are neutral, so they are given
PAPER_BLOCKS = {
    "td": {"kind": "han", "r0": 100.0, "h0": 0.1},
    "nlsef": {"kind": "fhan", "c": 0.7645, "h1": 1.0831, "r": 56.035},
    "eso": {"kind": "nonlinear", "beta01": 100.0, "beta02": 300.0, "beta03": 1000.0,
            "a2": 0.5, "a3": 0.25, "delta": 0.01, "b0": 3.1303, "design_delay": 0.1},
    "law": {"kind": "paper", "g0": 0.3097, "b0dc": 1.0314},
}


def with_paper_gains(ctrl: dict) -> dict:
    """``ctrl`` (a controller table) completed with the paper's settings where it leaves
    them out; a block whose ``kind`` differs from the paper's is left as given."""
    import copy

    if ctrl.get("structure") in ("LADRC", "TDE-LADRC", "PID", "SP-PID", "FSP-PID"):
        return ctrl
    out = copy.deepcopy(ctrl)
    for block, vals in PAPER_BLOCKS.items():
        given = out.get(block) or {}
        if given.get("kind", vals["kind"]) != vals["kind"]:
            continue
        out[block] = {**vals, **given}
    if out["structure"].startswith("TDE"):
        out["tde"] = {"eta": 0.001, "L": 0.001, **(out.get("tde") or {})}
    if "PESO" in out["structure"]:
        out["espo"] = {"omega_e": 3.0, **(out.get("espo") or {})}
    return out


def csv_table_scenario(folder: Path) -> Path:
    """A first-order LADRC scenario whose reference is the table ``sub/profile.csv``,
    given relative to the scenario file: ``folder/scn.toml`` (returned) and the CSV
    (r = 0, 2, -1 at t = 0, 1, 2.5 s)."""
    (folder / "sub").mkdir()
    (folder / "sub" / "profile.csv").write_text("t,r\n0.0,0.0\n1.0,2.0\n2.5,-1.0\n")
    path = folder / "scn.toml"
    path.write_text(
        'name = "csv"\n[simulation]\ndt = 0.01\nt_final = 4.0\n'
        '[reference]\nkind = "table"\nfile = "sub/profile.csv"\n'
        '[plant]\nnum = [1.0]\nden = [1.0, 1.0]\n'
        '[[controllers]]\nname = "L"\nstructure = "LADRC"\n'
        'nlsef = { omega_c = 2.0 }\neso = { b0 = 1.0 }\n')
    return path


# ---- the fast suite's budget -------------------------------------------------------------
#: a test not marked ``slow`` should take at most this long (setup, call and teardown) on
#: the 2-core machine; the ones that take longer are named at the end of the run (a report,
#: not a failure: a timing depends on the machine's load, and speed targets are measured in
#: benchmarks/, not asserted in tests)
FAST_TEST_S = 5.0
_DURATIONS: dict[str, list] = {}


def pytest_runtest_logreport(report):
    entry = _DURATIONS.setdefault(report.nodeid, [0.0, "slow" in report.keywords])
    entry[0] += report.duration


def pytest_terminal_summary(terminalreporter):
    over = sorted(((d, nid) for nid, (d, slow) in _DURATIONS.items()
                   if not slow and d > FAST_TEST_S), reverse=True)
    tr = terminalreporter
    tr.section(f"tests not marked slow that took over {FAST_TEST_S:g} s", sep="-")
    if not over:
        tr.write_line("none")
    for d, nid in over:
        tr.write_line(f"{d:6.2f}s {nid}")
