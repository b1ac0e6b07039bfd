"""Fuzzing the configuration front door: generated scenario files and ``--set`` lists.

Whatever a scenario file or a ``--set`` list holds (wrong types, NaN/inf, huge and tiny
numbers, unicode, paths, tables where numbers belong, unknown keys, broken TOML), ``tdeadrc
run`` must either succeed (exit 0) or refuse with exit status 2 and a message of the
project's shape: one line, or a head line followed by one ``key = value: rule`` line per
problem.  Never a traceback, and within a time and memory bound: every example runs under
a small memory budget (``TDEADRC_MEMORY_LIMIT``, which the simulator checks before it
allocates) and hypothesis' deadline.

Two profiles:

* quick (default, CI): a fixed, derandomised set of examples, well under a minute;
* long: ``TDEADRC_FUZZ_EXAMPLES=5000 pytest tests/test_fuzz.py`` draws that many random
  examples per test (not derandomised: each run explores new inputs).
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import re
import resource
import tempfile
import tomllib
from datetime import timedelta
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from tdeadrc.cli.main import main  # noqa: E402
from tdeadrc.scenario import toml as tdeadrc_toml  # noqa: E402
from tdeadrc.scenario.load import _shipped_text, shipped_names  # noqa: E402

LONG = int(os.environ.get("TDEADRC_FUZZ_EXAMPLES", "0") or 0)


def fuzz(quick: int) -> settings:
    """``quick`` examples in the CI profile (derandomised: the same ones on every run), or
    ``TDEADRC_FUZZ_EXAMPLES`` random ones."""
    return settings(
        max_examples=LONG or quick,
        derandomize=not LONG,
        database=None,
        deadline=timedelta(seconds=60),
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                               HealthCheck.filter_too_much],
        print_blob=True,
    )

#: memory budget of every fuzzed run (the simulator refuses more before allocating)
BUDGET = "64M"
#: growth of the process's peak memory the fuzzing may cause at most [kB]
RSS_GROWTH_KB = 1_500_000
SHORT = 0.2       # run length [s] the shipped scenarios are cut to (at least; see _shorten)

# ---- what a refusal must look like -------------------------------------------------------

# ``  key = value: rule``, or ``  key: rule`` for a rule about a whole table (its text names
# the keys) and for unknown or missing keys
_PROBLEM = re.compile(r'^  \S.* = .*: .+$|^  ("[^"]*"|[^\s:]+)\S*: .+$')


def check_outcome(rc: int, err: str) -> None:
    """Exit 0, or exit 2 with one line (or a head line and one line per problem)."""
    assert "Traceback" not in err, err
    if rc == 0:
        return
    assert rc == 2, (rc, err)
    lines = err.rstrip("\n").split("\n")
    # a warning shown before the refusal is allowed (one line each, ``...Warning: ...``)
    lines = [ln for ln in lines if not re.match(r"^(warning: )?\S*Warning: ", ln)]
    assert lines and lines[0].startswith("tdeadrc run: error: "), err
    head = lines[0]
    if len(lines) > 1:
        assert head.endswith(":"), err
        for ln in lines[1:]:
            assert _PROBLEM.match(ln), f"not a 'key = value: rule' line: {ln!r}\n{err}"


def run_cli(args: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, err.getvalue()


@pytest.fixture(autouse=True)
def _budget(monkeypatch):
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", BUDGET)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    yield
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown < RSS_GROWTH_KB, f"peak memory grew by {grown / 1e3:.0f} MB while fuzzing"


# ---- TOML writing: the package's own writer (its round trip is tested in test_toml) ------

toml_value = tdeadrc_toml.value
toml_string = tdeadrc_toml.string
toml_document = tdeadrc_toml.dumps


# ---- strategies ---------------------------------------------------------------------------

EXTREMES = [0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300, 1e300, 1e200, 1e-200, 1e-9, 1e9, 1e6,
            1e-3, 0.1, 1.0, -1.0, 2.0, 0.05, math.nan, math.inf, -math.inf]
#: the scenarios' own vocabulary, so that a changed word is often a valid choice
ENUMS = ["ADRC-DI", "TDE-ADRC", "PESO-ADRC", "TDE-PESO-ADRC", "LADRC", "TDE-LADRC", "linear",
         "nonlinear", "fhan", "han", "none", "paper", "textbook", "model", "model_free",
         "classical", "measured", "eso", "u_A", "u_P", "applied", "zoh", "euler", "exact",
         "series", "additive", "state", "round", "reject", "step", "sine", "noise", "square",
         "reference", "final_value", "hysteresis-loop"]
WORDS = ["", " ", "../../etc/passwd", "/tmp/x", "C:\\x", "a/b\\c", "é", "数", "🙂", "\x00",
         "nan", "inf", "true", "1e3"] + ENUMS

scalars = st.one_of(
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.integers(min_value=-3, max_value=3),
    st.booleans(),
    st.sampled_from(WORDS),
    st.text(max_size=12),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.sampled_from(["t", "A", "kind", "x", ""]) |
                                            st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def _delays(node) -> list[float]:
    """Every number under a key that names a delay (``*delay``, ``L``)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else []
    for k, v in items:
        if isinstance(k, str) and (k.endswith("delay") or k == "L") and isinstance(
                v, (int, float)):
            out.append(float(v))
        out += _delays(v)
    return out


def _shorten(doc: dict) -> dict:
    """A shipped scenario cut to a short run (SHORT seconds, or twice its longest delay
    and ten steps), every time in it moved inside."""
    doc = copy.deepcopy(doc)
    if doc.get("kind") == "hysteresis-loop":
        doc.setdefault("input", {})["t_final"] = SHORT
        return doc
    sim = doc.setdefault("simulation", {})
    short = max([SHORT, 10 * sim.get("dt", 0.001)] + [2 * d for d in _delays(doc)])
    sim["t_final"] = short
    for key in ("switches", "delay_schedule"):
        for item in doc.get("plant", {}).get(key, []):
            item["t"] = short / 2
    for key in ("overshoot_windows", "windows"):
        for name in doc.get("metrics", {}).get(key, {}):
            doc["metrics"][key][name] = [0.0, short]
    ref = doc.get("reference", {})
    if "target" in ref and "v_max" in ref:
        # a motion profile sped up to end by 3/8 of the run: D/v + v/a + a/j <= 3 short/8
        d = abs(ref["target"])
        ref.update(t_start=0.0, v_max=8 * d / short, a_max=64 * d / short ** 2)
        if "j_max" in ref:
            ref["j_max"] = 512 * d / short ** 3
    sweep = doc.get("sweep")
    if sweep:
        sweep["values"] = sweep["values"][:2]
        sweep["per_controller"] = {k: v[:2] for k, v in sweep.get("per_controller", {}).items()}
    return doc


BASES = {name: _shorten(tomllib.loads(_shipped_text(name))) for name in shipped_names()}


def paths(node, prefix=()) -> list[tuple]:
    """Every key path of a raw mapping (tables, lists and leaves)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else []
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(paths(v, prefix + (k,)))
    return out


numbers = st.one_of(st.sampled_from(EXTREMES), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(-3, 3), st.integers(-2**63, 2**63 - 1))


def _leaf(doc, path):
    node = doc
    for k in path:
        node = node[k]
    return node


@st.composite
def mutated_documents(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    doc = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(1, 3))):
        where = paths(doc)
        op = draw(st.sampled_from(["number", "number", "number", "replace", "word", "delete",
                                   "add"]))
        if op == "number":       # a number where a number is: the values, not the types
            where = [p for p in where if type(_leaf(doc, p)) in (int, float)] or where
        elif op == "word":
            where = [p for p in where if type(_leaf(doc, p)) is str] or where
        if not where:
            break
        path = draw(st.sampled_from(where))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if op == "replace":
            parent[path[-1]] = draw(values)
        elif op == "number":
            parent[path[-1]] = draw(numbers)
        elif op == "word":
            parent[path[-1]] = draw(st.sampled_from(ENUMS))
        elif op == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif op == "add":
            target = parent[path[-1]]
            if isinstance(target, dict):
                target[draw(st.sampled_from(["x", "kind", "t", "dt", "é"]) |
                            st.text(max_size=6))] = draw(values)
            elif isinstance(target, list):
                target.append(draw(values))
    return name, doc


def dotted(path: tuple) -> str:
    return ".".join(str(k) for k in path)


SET_PATHS = sorted({dotted(p) for doc in BASES.values() for p in paths(doc)}
                   | {"controllers.TDE-ADRC.tde.L", "controllers.PESO-ADRC.espo.model",
                      "plant.num", "plant.den", "plant.D", "reference.t_start",
                      "disturbance.input", "disturbance.output.0.amplitude",
                      "controllers.0.nlsef.h1", "controllers.0.eso.b0", "sweep.values"})


SET_LEAVES = sorted({dotted(p) for doc in BASES.values() for p in paths(doc)
                     if type(_leaf(doc, p)) in (int, float, bool)})


@st.composite
def assignments(draw):
    # mostly keys that exist and numbers, so that many lists get past validation (the first
    # choice of a sampled_from is the one hypothesis starts from)
    kind = draw(st.sampled_from(["leaf"] * 4 + ["known", "text"]))
    key = draw(st.sampled_from(SET_LEAVES) if kind == "leaf" else st.sampled_from(SET_PATHS)
               if kind == "known" else st.text(max_size=15))
    if draw(st.sampled_from([False] * 19 + [True])):
        return key                                  # no '=' at all
    kind = draw(st.sampled_from(["number"] * 3 + ["word", "value", "text"]))
    value = draw({"number": numbers.map(toml_value),
                  "word": st.sampled_from(ENUMS).map(toml_string),
                  "value": values.map(toml_value), "text": st.text(max_size=15)}[kind])
    return f"{key}={value}"


# ---- the tests -----------------------------------------------------------------------------

# slow: mutations that change a controller's structure compile loops of their own
@pytest.mark.slow
@fuzz(60)
@given(case=mutated_documents(), extra=st.sampled_from([[], [], [], ["--json"], ["--out"]]))
def test_generated_scenario_files(case, extra):
    name, doc = case
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.toml"
        path.write_text(toml_document(doc), "utf-8")
        args = ["run", str(path)] + (["--out", str(Path(d) / "out")] if extra == ["--out"]
                                     else extra)
        rc, err = run_cli(args)
    check_outcome(rc, err)


@fuzz(150)
@given(base=st.sampled_from(["paper-4.1", "paper-4.2", "paper-4.3", "study-tde-sensitivity",
                             "paper-fig1"]),
       sets=st.lists(assignments(), min_size=1, max_size=3))
def test_generated_set_lists(base, sets):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "base.toml"
        path.write_text(toml_document(BASES[base]), "utf-8")
        rc, err = run_cli(["run", str(path)] + [f"--set={s}" for s in sets])
    check_outcome(rc, err)


@fuzz(60)
@given(text=st.sampled_from([_shipped_text("paper-4.1"), _shipped_text("paper-4.3")]),
       cut=st.integers(0, 2000), junk=st.text(max_size=8))
def test_broken_toml_text(text, cut, junk):
    """A file cut short or with junk spliced in: a TOML syntax error or a valid scenario."""
    text = toml_document(_shorten(tomllib.loads(text)))
    cut = min(cut, len(text))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "broken.toml"
        path.write_text(text[:cut] + junk + text[cut:], "utf-8")
        rc, err = run_cli(["run", str(path)])
    check_outcome(rc, err)


@pytest.mark.parametrize("name", sorted(BASES))
def test_fuzzing_starts_from_runnable_scenarios(name, tmp_path):
    path = tmp_path / "base.toml"
    path.write_text(toml_document(BASES[name]), "utf-8")
    assert run_cli(["run", str(path)])[0] == 0


@pytest.mark.parametrize("kind", ["missing", "directory", "binary", "latin1", "nul", "long"])
def test_unreadable_scenario_paths(tmp_path, kind):
    if kind == "missing":
        arg = str(tmp_path / "nope" / "x.toml")
    elif kind == "directory":
        arg = str(tmp_path)
    elif kind == "binary":
        (tmp_path / "b.toml").write_bytes(bytes(range(256)))
        arg = str(tmp_path / "b.toml")
    elif kind == "latin1":
        (tmp_path / "l.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
        arg = str(tmp_path / "l.toml")
    elif kind == "nul":
        arg = "a\x00b.toml"
    else:
        arg = "x" * 5000 + ".toml"
    rc, err = run_cli(["run", arg])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    check_outcome(rc, err)


def test_outcome_check_rejects_what_it_should():
    """The checker itself: a traceback, another status, or a free-form second line fail."""
    check_outcome(0, "")
    check_outcome(2, "tdeadrc run: error: bad\n")
    check_outcome(2, "tdeadrc run: error: invalid scenario x:\n  a.b = 1: must be > 2\n"
                     "  c: unknown key (value 3)\n")
    for rc, err in [(1, "tdeadrc run: error: x\n"), (2, "Traceback (most recent call last)"),
                    (2, "tdeadrc run: error: x\nmore text\n"),
                    (2, "tdeadrc run: error: invalid scenario x:\n  just words\n")]:
        with pytest.raises(AssertionError):
            check_outcome(rc, err)
