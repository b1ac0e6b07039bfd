"""The TOML writer (read back by the standard library's parser) and ``tdeadrc show``."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

import tdeadrc
from conftest import csv_table_scenario
from tdeadrc.cli.main import main
from tdeadrc.scenario.load import shipped_names
from tdeadrc.scenario.toml import dumps, scenario_toml


def _lists(x):
    """Tuples as lists, as TOML reads them back."""
    if isinstance(x, dict):
        return {k: _lists(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_lists(v) for v in x]
    return x


def test_values_read_back_exactly():
    data = {
        "s": 'quote " backslash \\ tab \t newline \n bell \x07 del \x7f é ∞ 🙂',
        "floats": [0.1, 1e-300, 5e-324, 1.7976931348623157e308, -0.0, 1e16, 123456789.123,
                   2.0 / 3.0],
        "ints": [0, -7, 2**62], "flags": [True, False], "empty": [], "nested": [[1.0, 2.0], []],
        "key with space": 1, "dotted.key": 2, "ünï": 3, "": 4,
        "pair": (0.0, 3.0), "inline": [{"a": 1}, 2],
        "omitted": None,
        "table": {"x": 1.5, "sub": {"y": "z", "deeper": {"q": [1]}}, "empty": {}},
        "arr": [{"name": "a", "t": {"u": 1}, "rows": [{"k": 1}, {"k": 2}]}, {"name": "b"}],
    }
    back = tomllib.loads(dumps(data))
    want = _lists({k: v for k, v in data.items() if v is not None})
    assert back == want
    assert math.copysign(1.0, back["floats"][4]) == -1.0     # -0.0 keeps its sign


def test_special_floats_and_comments():
    text = dumps({"a": float("inf"), "b": -float("inf"), "c": float("nan"), "t": {"d": 1.0}},
                 comments={("a",): "derived: x", ("t", "d"): "note"})
    back = tomllib.loads(text)
    assert back["a"] == math.inf and back["b"] == -math.inf and math.isnan(back["c"])
    assert "a = inf  # derived: x" in text and "d = 1.0  # note" in text


def test_unwritable_values_are_refused():
    with pytest.raises(TypeError):
        dumps({"x": object()})
    with pytest.raises(ValueError, match="None"):
        dumps({"x": [1, None]})


@pytest.mark.parametrize("name", shipped_names())
def test_show_round_trips_every_shipped_scenario(name, capsys):
    assert main(["show", name]) == 0
    out = capsys.readouterr().out
    scn = tdeadrc.load_scenario(name)
    again = tdeadrc.load_scenario(tomllib.loads(out))
    assert again.model_dump() == scn.model_dump()
    assert out == scenario_toml(scn)


def test_show_leaves_out_an_empty_expected_status(capsys):
    assert main(["show", "plant-pendulum"]) == 0
    assert "expected_status" not in capsys.readouterr().out
    # a scenario that has one still shows it
    assert main(["show", "fopdt-benchmark"]) == 0
    shown = tomllib.loads(capsys.readouterr().out)["expected_status"]
    assert shown and shown == tdeadrc.load_scenario("fopdt-benchmark").expected_status


def test_show_fills_in_and_marks_derived_values(capsys):
    assert main(["show", "dc-motor", "--set", "controllers.LADRC.nlsef.omega_c=10"]) == 0
    out = capsys.readouterr().out
    data = tomllib.loads(out)
    lad = data["controllers"][0]
    # derived values are comments: shown, not set (they derive again when read)
    assert lad["nlsef"] == {"kind": "linear", "omega_c": 10.0}
    assert "omega_o" not in lad["eso"] and "design_delay" not in lad["eso"]
    assert "tde" not in lad and "espo" not in lad        # blocks LADRC does not use
    assert "pid" not in lad and "smith" not in lad
    assert data["controllers"][2]["tde"] == {"kind": "paper", "ydd": "measured"}
    assert "# kp = 100.0  # derived: nlsef.omega_c²" in out
    assert "# omega_o = 50.0  # derived: 5·nlsef.omega_c" in out
    assert "# design_delay = 0.02  # derived: plant.input_delay + plant.output_delay" in out
    assert data["plant"]["output_delay"] == 0.0 and "D" not in data["plant"]


def _y(scn, name):
    return tdeadrc.simulate(scn, name, record=False).y


def test_show_output_is_re_tunable_and_runs_identically(tmp_path, capsys):
    # show FILE > new.toml: --set on a source of derived values works on new.toml (today:
    # "kp, kd contradict omega_c") and runs bit for bit as the original with the same --set
    assert main(["show", "dc-motor"]) == 0
    f = tmp_path / "new.toml"
    f.write_text(capsys.readouterr().out)
    for ov in ([], ["controllers.LADRC.nlsef.omega_c=9.0"], ["controllers.TDE-ADRC.eso.b0=400"],
               ["plant.input_delay=0.015"]):
        a, b = tdeadrc.load_scenario("dc-motor", ov), tdeadrc.load_scenario(f, ov)
        assert a.model_dump() == b.model_dump()
        for c in ("LADRC", "TDE-ADRC"):
            assert np.array_equal(_y(a, c), _y(b, c))
    assert main(["run", str(f), "--set", "controllers.LADRC.nlsef.omega_c=9.0"]) == 0
    assert main(["tune", str(f), "--controller", "LADRC", "--param", "omega_c=8:14",
                 "--maxiter", "1", "--popsize", "3", "--horizon", "0.3", "--quiet",
                 "--out", str(tmp_path / "t")]) == 0


def test_tuned_text_changes_only_the_tuned_keys(tmp_path):
    from tdeadrc.scenario.toml import tuned_text, write_tuned

    user = tmp_path / "mine.toml"
    user.write_text(
        '# my motor\nname = "mine"   # keep me\n\n[plant]\nnum = [10.0]\n'
        'den = [0.05, 1.0, 0.0]  # s(0.05 s + 1)\ninput_delay = 0.02\n\n'
        '[simulation]\nt_final = 1.0\n\n[[controllers]]\nname = "L"\nstructure = "LADRC"\n'
        'nlsef = { omega_c = 12.5 }   # bandwidth\neso = { b0 = 250.0 }\n')
    text = tuned_text(user, {"controllers.L.nlsef.omega_c": np.float64(11.25),
                             "controllers.L.eso.omega_o": 40.0}, "tuned by tdeadrc tune: x")
    before, after = user.read_text().splitlines(), text.splitlines()
    assert after[0] == "# tuned by tdeadrc tune: x"
    changed = [(a, b) for a, b in zip(before, after[1:]) if a != b]
    assert changed == [("nlsef = { omega_c = 12.5 }   # bandwidth",
                        "nlsef = { omega_c = 11.25 }   # bandwidth"),
                       ("eso = { b0 = 250.0 }", "eso = { b0 = 250.0, omega_o = 40.0}")]
    assert len(after) == len(before) + 1
    out = write_tuned(user, {"controllers.L.nlsef.omega_c": 11.25}, tmp_path / "t.toml",
                      "tuned by tdeadrc tune: y")
    again = tuned_text(out, {"controllers.L.eso.b0": 300.0}, "tuned by tdeadrc tune: z")
    assert again.count("# tuned by tdeadrc") == 1 and "omega_c = 11.25" in again
    scn = tdeadrc.load_scenario(tomllib.loads(again))
    c = scn.controller("L")
    # derived values derive again from the new ones: kp = omega_c^2
    assert c.nlsef.kp == 11.25 ** 2 and c.eso.b0 == 300.0
    with pytest.raises(tdeadrc.ConfigError, match="did you mean 'L'"):
        tuned_text(user, {"controllers.LL.nlsef.omega_c": 1.0})


def test_unused_tables_and_misspelt_names_are_refused_on_one_line(tmp_path, capsys):
    base = ('name = "x"\n[plant]\nnum = [1.0]\nden = [1.0, 1.0]\n[[controllers]]\n'
            'name = "C"\n')
    cases = [('structure = "LADRC"\npid = { kp = 2.0 }\n',
              "table 'pid' is not used by structure LADRC"),
             ('structure = "PID"\neso = { omega_o = 3.0 }\n',
              "table 'eso' is not used by structure PID"),
             ('structure = "PID"\nnlsef = { omega_c = 3.0 }\n',
              "table 'nlsef' is not used by structure PID"),
             ('structure = "ADRC-DI"\nsmith = { delay = 1.0 }\n',
              "table 'smith' is not used by structure ADRC-DI")]
    for i, (body, msg) in enumerate(cases):
        f = tmp_path / f"bad{i}.toml"
        f.write_text(base + body)
        assert main(["run", str(f)]) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
    for argv, msg in ((["run", "fopdt-benchmrk"], "did you mean 'fopdt-benchmark'?"),
                      (["run", "fopdt-benchmark", "--controller", "SIMC-P"],
                       "did you mean 'SIMC-PI'?"),
                      (["run", "fopdt-benchmark", "--set", "controllers.LADRC1.eso.b0=1"],
                       "did you mean 'LADRC-1'?"),
                      (["run", "fopdt-benchmark", "--set",
                        "controllers.LADRC-1.nlsef.omegac=1"], "did you mean 'omega_c'?"),
                      (["tune", "fopdt-benchmark", "--controller", "LADRC-1", "--param",
                        "omga_c=0.1:1", "--out", str(tmp_path / "o")],
                       "did you mean 'omega_c'?")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err


def test_tuned_file_elsewhere_still_finds_a_relative_reference_csv(tmp_path):
    from tdeadrc.scenario.toml import write_tuned

    scn = tdeadrc.load_scenario(csv_table_scenario(tmp_path))
    # next to the source: the relative path stays as the user wrote it
    same = write_tuned(scn, {"controllers.L.eso.b0": 1.5}, tmp_path / "t.toml")
    assert 'file = "sub/profile.csv"' in same.read_text()
    # in another folder: the path it names, so the file still loads and runs the same
    other = write_tuned(scn, {"controllers.L.eso.b0": 1.5}, tmp_path / "out" / "t.toml")
    a, b = tdeadrc.load_scenario(same), tdeadrc.load_scenario(other)
    assert np.array_equal(_y(a, "L"), _y(b, "L"))
