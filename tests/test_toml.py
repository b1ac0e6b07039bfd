"""The TOML writer (read back by the standard library's parser) and ``tdeadrc show``."""

from __future__ import annotations

import math
import tomllib

import pytest

import tdeadrc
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


def test_show_fills_in_and_marks_derived_values(capsys):
    assert main(["show", "dc-motor", "--set", "controllers.LADRC.nlsef.omega_c=10"]) == 0
    out = capsys.readouterr().out
    data = tomllib.loads(out)
    lad = data["controllers"][0]
    assert lad["nlsef"] == {"kind": "linear", "kp": 100.0, "kd": 20.0, "omega_c": 10.0}
    assert lad["eso"]["omega_o"] == 50.0 and lad["eso"]["design_delay"] == 0.02
    assert "tde" not in lad and "espo" not in lad        # blocks LADRC does not use
    assert data["controllers"][2]["tde"] == {"kind": "paper", "eta": 0.0, "L": 0.001,
                                             "ydd": "measured"}
    assert "kp = 100.0  # derived: nlsef.omega_c²" in out
    assert "design_delay = 0.02  # derived: plant.input_delay + plant.output_delay" in out
    assert data["plant"]["output_delay"] == 0.0 and "D" not in data["plant"]
    # the shown scenario is what runs
    again = tdeadrc.load_scenario(data)
    ref = tdeadrc.load_scenario("dc-motor", ["controllers.LADRC.nlsef.omega_c=10"])
    assert again.model_dump() == ref.model_dump()


def test_show_refuses_bad_input(capsys):
    assert main(["show", "paper-4.1", "--set", "controllers.ADRC-DI.tde.eta=0.5"]) == 2
    assert "controllers[0].tde" in capsys.readouterr().err
