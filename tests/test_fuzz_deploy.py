"""Fuzzing the deployment surfaces and the inputs that take sizes.

* the real-time controller under random sequences of finite, non-finite and huge
  measurements and references: every output finite and inside the actuator limits, the
  status word set exactly on the bad samples, never an exception out of numba;
* the C exporter under random scenario names, controller names and prefixes: every file
  it writes compiles with ``-std=c99 -Wall -Wextra -Werror -pedantic`` (or the prefix is
  refused with an :class:`~tdeadrc.InputError`);
* reference tables of random bytes and encodings: a table or one clean ``ConfigError``
  naming the file, never another exception, never the file's content echoed;
* the CLI options that take sizes (``--grid`` point counts, ``--popsize``,
  ``--variant-grid``): either refused before any work with exit status 2 and one line, or
  (for sizes a machine can hold) accepted by the size check.

Derandomised with small example counts (the suite's time budget); set
``TDEADRC_FUZZ_EXAMPLES`` for a long random run, as in ``test_fuzz.py``.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from datetime import timedelta

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import tdeadrc  # noqa: E402
from tdeadrc.cli.main import main  # noqa: E402
from tdeadrc.deploy.export_c import export_c  # noqa: E402

LONG = int(os.environ.get("TDEADRC_FUZZ_EXAMPLES", "0") or 0)
CC = shutil.which(os.environ.get("CC", "cc"))


def fuzz(quick: int) -> settings:
    return settings(max_examples=LONG or quick, derandomize=not LONG, database=None,
                    deadline=timedelta(seconds=60),
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture],
                    print_blob=True)


# ---- the real-time controller ---------------------------------------------------------------

_SCN = {"name": "fuzz-rt", "simulation": {"dt": 0.01, "t_final": 2.0},
        "plant": {"num": [2.0], "den": [1.0, 3.0, 1.0], "output_delay": 0.05},
        "controllers": [
            {"name": "TDE-LADRC", "structure": "TDE-LADRC", "nlsef": {"omega_c": 2.0},
             "eso": {"omega_o": 10.0, "b0": 2.0, "design_delay": 0.05},
             "tde": {"L": 0.02, "eta": 0.01},
             "saturation": {"enabled": True, "u_min": -3.0, "u_max": 5.0,
                            "rate_max": 50.0}},
            {"name": "PID", "structure": "PID", "pid": {"kp": 2.0, "ki": 0.5, "kd": 0.1,
                                                         "tf": 0.05},
             "saturation": {"enabled": True, "u_min": -2.0, "u_max": 2.0}}]}

_SAMPLE = st.one_of(
    st.floats(-10.0, 10.0), st.floats(-10.0, 10.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, 1.0000001e9,
                     5e-324, 0.0]),
    st.floats(allow_nan=True, allow_infinity=True))


@pytest.fixture(scope="module")
def rt_controllers():
    scn = tdeadrc.load_scenario(_SCN)
    ctrls = {name: tdeadrc.realtime(scn, name) for name in ("TDE-LADRC", "PID")}
    for c in ctrls.values():        # compile both paths before the timed examples
        c.step(0.0, 0.0)
        c.run([0.0], [0.0])
    return ctrls


@fuzz(40)
@given(name=st.sampled_from(["TDE-LADRC", "PID"]),
       seq=st.lists(st.tuples(_SAMPLE, _SAMPLE), min_size=1, max_size=60),
       use_run=st.booleans())
def test_realtime_controller_survives_any_input_sequence(rt_controllers, name, seq,
                                                         use_run):
    ctrl = rt_controllers[name]
    ctrl.reset()
    lim = ctrl.controller.saturation
    r = np.array([a for a, _ in seq])
    y = np.array([b for _, b in seq])
    if use_run:
        u = ctrl.run(r, y)
        status = ctrl.statuses
    else:
        u, status = [], []
        for a, b in seq:
            u.append(ctrl.step(a, b))
            status.append(ctrl.status)
        u, status = np.array(u), np.array(status)
    assert np.all(np.isfinite(u))
    assert np.all((u >= lim.u_min) & (u <= lim.u_max))
    bad = ~(np.abs(r) <= 1e9) | ~(np.abs(y) <= 1e9)
    assert np.array_equal(status != 0, bad)
    assert not np.any(status & 8)          # inputs within the limit never overflow
    assert ctrl.fault_count == int(np.count_nonzero(status))


# ---- the C exporter's names ----------------------------------------------------------------

_NAME = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), min_size=1,
                max_size=30) | st.sampled_from(["a /* b", "*/ x", "??/", "a\\", "\"*/\"",
                                                "/*/", "x//y", "\u2028", "?" * 5])


@pytest.mark.skipif(CC is None, reason="no C compiler: neither $CC nor cc on the PATH")
@fuzz(12)
@given(scn_name=_NAME, ctrl_name=_NAME,
       prefix=st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,12}", fullmatch=True) | _NAME)
def test_every_exported_file_compiles_whatever_the_names(scn_name, ctrl_name, prefix,
                                                         tmp_path_factory):
    data = dict(_SCN, name="x")
    data["controllers"] = [dict(_SCN["controllers"][0], name="c")]
    scn = tdeadrc.load_scenario(data)
    # names straight onto the validated objects: what a scenario file may hold is the
    # loader's business, what reaches the C files is the exporter's
    scn = scn.model_copy(update={"name": scn_name})
    ctrl = scn.controllers[0].model_copy(update={"name": ctrl_name})
    out = tmp_path_factory.mktemp("names")
    try:
        export_c(scn, ctrl, out, prefix=prefix)
    except tdeadrc.InputError as e:
        assert "prefix" in str(e)
        return
    for src in (f"{prefix}.c", f"{prefix}_replay.c"):
        proc = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
                               "-fsyntax-only", src], cwd=out, capture_output=True,
                              text=True, check=False)
        assert proc.returncode == 0, proc.stderr


# ---- reference tables ----------------------------------------------------------------------

_BYTES = st.one_of(
    st.binary(max_size=200),
    st.text(max_size=200).map(lambda s: s.encode("utf-8")),
    st.text(max_size=100).map(lambda s: s.encode("utf-16")),
    st.lists(st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)), max_size=8)
    .map(lambda rows: "\n".join(f"{a!r},{b!r}" for a, b in rows).encode()),
    st.sampled_from([b"\xef\xbb\xbf0,0\n1,1\n", b"t,r\n0,0\n1,1\n", b"0,1\n\x00", b"\r\n",
                     b"t;r\n0;1\n", b"0,1,2\n"]))


@fuzz(60)
@given(data=_BYTES)
def test_reference_tables_of_random_bytes(data, tmp_path_factory):
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    path.write_bytes(data)
    scn = {"name": "csv", "simulation": {"dt": 0.01, "t_final": 2.0},
           "reference": {"kind": "table", "file": str(path)},
           "plant": {"num": [1.0], "den": [1.0, 1.0]},
           "controllers": [{"name": "L", "structure": "LADRC", "nlsef": {"omega_c": 2.0},
                            "eso": {"b0": 1.0}}]}
    try:
        rows = tdeadrc.load_scenario(scn).reference.rows
    except tdeadrc.ConfigError as e:
        msg = str(e)
        assert "t.csv" in msg or "reference" in msg
        # the content is never echoed: no cell of 4+ characters appears in the message
        for cell in data.replace(b";", b",").replace(b"\n", b",").split(b","):
            cell = cell.strip()
            if len(cell) >= 4 and cell.isalpha():
                assert cell.decode("latin-1") not in msg.split(":", 1)[-1]
        return
    assert rows and all(math.isfinite(a) and math.isfinite(b) for a, b in rows)


# ---- CLI options that take sizes --------------------------------------------------------------

_SIZE = st.one_of(st.integers(10**8, 10**18), st.integers(-5, 0),
                  st.sampled_from(["1e9", "abc", "", "1.5", "nan", "inf", "0x10"]))


@fuzz(25)
@given(option=st.sampled_from(["grid", "popsize", "variant-grid", "pareto-popsize"]),
       size=_SIZE)
def test_cli_size_options_are_refused_before_any_work(option, size, tmp_path_factory,
                                                      capsys):
    out = tmp_path_factory.mktemp("out")
    base = ["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param",
            "tde.eta=0.001:0.01", "--out", str(out)]
    argv = {"grid": ["sweep", "paper-4.1", "--grid", f"tde.eta=0.001:0.01:{size}",
                     "--out", str(out)],
            "popsize": base + ["--popsize", str(size)],
            "pareto-popsize": base + ["--popsize", str(size), "--pareto",
                                      "itae,-delay_margin"],
            "variant-grid": base + ["--variant-grid",
                                    f"plant.output_delay=0.01:0.02:{size}"]}[option]
    os.environ["TDEADRC_MEMORY_LIMIT"] = "4G"    # whatever this machine has
    try:
        code = main(argv)
    finally:
        del os.environ["TDEADRC_MEMORY_LIMIT"]
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err and "internal" not in err
    if isinstance(size, int) and size > 0:
        assert "would need about" in err and "of memory" in err, err
