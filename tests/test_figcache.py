"""The figure cache (tdeadrc.output.figcache): a figure is reused only for the very same
inputs, and the reused file is the one a new drawing writes."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tdeadrc
from tdeadrc.output import figcache, figures
from tdeadrc.output.figcache import Unhashable, cached_figure, digest


@dataclasses.dataclass
class _Point:
    x: float
    tags: dict


class _Plain:
    def __init__(self, a, b):
        self.a = a
        self.b = b


def test_digest_follows_content_not_identity():
    a = {"y": np.arange(5.0), "p": _Point(1.5, {"k": [1, 2]}), "o": _Plain("s", (1, 2.0))}
    b = {"y": np.arange(5.0), "p": _Point(1.5, {"k": [1, 2]}), "o": _Plain("s", (1, 2.0))}
    assert digest(a) == digest(b)
    changed = [
        {**b, "y": np.arange(5.0) + np.r_[0, 0, 0, 0, 1e-15]},    # one element, one ulp-ish
        {**b, "y": np.arange(5.0).astype(np.float32)},            # same values, other dtype
        {**b, "y": np.arange(5.0).reshape(5, 1)},                 # same bytes, other shape
        {**b, "p": _Point(1.5000000000000002, {"k": [1, 2]})},
        {**b, "p": _Point(1.5, {"k": [2, 1]})},
        {**b, "o": _Plain("s", (1, 2))},                           # 2 is not 2.0
        {"p": b["p"], "y": b["y"], "o": b["o"]},                   # order of drawing
    ]
    for c in changed:
        assert digest(c) != digest(a)


def test_shared_and_repeated_parts_are_told_apart():
    arr = np.ones(3)
    assert digest([arr, arr]) != digest([arr, np.zeros(3)])
    cyc = _Plain(1, None)
    cyc.b = cyc
    assert digest(cyc) == digest(cyc)


def test_what_cannot_be_described_is_refused():
    with pytest.raises(Unhashable):
        digest({"f": lambda t: t})
    with pytest.raises(Unhashable):
        digest([_Plain])                    # a class: its behaviour is not its fields
    with pytest.raises(Unhashable):
        digest({"it": iter([1, 2])})        # no state to describe


def test_digest_of_a_scenario_is_the_same_in_another_process():
    """Models carry temporaries when walked; the digest must not depend on memory
    addresses (which differ from process to process)."""
    code = ("import tdeadrc, json; from tdeadrc.output.figcache import digest; "
            "s = tdeadrc.load_scenario('paper-4.4'); "
            "print(json.dumps([digest(s), digest(s.controllers), digest(s.controllers[3])]))")
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True).stdout for _ in range(2)}
    assert len(outs) == 1
    s = tdeadrc.load_scenario("paper-4.4")
    assert json.loads(outs.pop()) == [digest(s), digest(s.controllers),
                                      digest(s.controllers[3])]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "kept"
    folder.mkdir()
    monkeypatch.setattr(figcache, "cache_dir", lambda: folder)
    return folder


def test_a_second_identical_call_copies_the_first_drawing(cache, tmp_path):
    calls = []

    @cached_figure
    def fig(v, w, path, title):
        calls.append(title)
        return figures.hysteresis_loop.uncached(v, w, path, title)

    t = np.linspace(0.0, 4.0, 400)
    v, w = np.sin(t), 0.5 * np.sin(t - 0.3)
    first = fig(v, w, tmp_path / "a.png", "loop")
    again = fig(v, w, tmp_path / "b.png", "loop")
    assert calls == ["loop"]
    assert first.read_bytes() == again.read_bytes()
    assert len(list(cache.iterdir())) == 1
    fig(v, w * 1.001, tmp_path / "c.png", "loop")
    fig(v, w, tmp_path / "d.png", "another title")
    assert calls == ["loop", "loop", "another title"]
    assert len(list(cache.iterdir())) == 3


def test_the_kept_file_is_what_a_new_drawing_writes(cache, tmp_path):
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=2.0"])
    results = {c.name: tdeadrc.simulate(scn, c.name) for c in scn.controllers[:2]}
    names = list(results)
    kept = figures.responses(results, names, tmp_path / "kept.png", "title", (0.5, 1.0))
    reused = figures.responses(results, names, tmp_path / "reused.png", "title", (0.5, 1.0))
    drawn = figures.responses.uncached(results, names, tmp_path / "drawn.png", "title",
                                       (0.5, 1.0))
    assert kept.read_bytes() == reused.read_bytes() == drawn.read_bytes()
    assert len(list(cache.iterdir())) == 1


def _counting_figure(calls):
    @cached_figure
    def fig(data, path):
        calls.append(1)
        Path(path).write_bytes(b"png")
        return Path(path)
    return fig


def test_unhashable_arguments_draw_every_time(cache, tmp_path):
    calls = []
    fig = _counting_figure(calls)
    fig({"f": lambda: 0}, tmp_path / "a.png")
    fig({"f": lambda: 0}, tmp_path / "a.png")
    assert len(calls) == 2 and not list(cache.iterdir())
    fig({"a": 1}, tmp_path / "b.png")
    fig({"a": 1}, tmp_path / "b.png")
    assert len(calls) == 3 and len(list(cache.iterdir())) == 1


def test_switched_off_it_draws_every_time(tmp_path, monkeypatch):
    monkeypatch.setenv(figcache.ENV, "0")
    calls = []
    fig = _counting_figure(calls)
    fig({"a": 1}, tmp_path / "b.png")
    fig({"a": 1}, tmp_path / "b.png")
    assert len(calls) == 2


def test_cache_dir_is_off_with_the_switch(monkeypatch):
    monkeypatch.setenv(figcache.ENV, "0")
    assert figcache.cache_dir() is None
    monkeypatch.setenv(figcache.ENV, "1")
    assert figcache.cache_dir() is not None


def test_a_figure_function_needs_a_path_parameter():
    with pytest.raises(TypeError, match="path"):
        cached_figure(lambda data, out: out)


def test_old_files_are_pruned(tmp_path, monkeypatch):
    monkeypatch.setattr(figcache, "MAX_FILES", 3)
    for i in range(5):
        f = tmp_path / f"{i}.png"
        f.write_bytes(b"x")
        os.utime(f, (1000 + i, 1000 + i))
    figcache._prune(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["2.png", "3.png", "4.png"]


def test_a_change_of_matplotlib_settings_draws_again(cache, tmp_path):
    import matplotlib

    calls = []
    fig = _counting_figure(calls)
    fig({"a": 1}, tmp_path / "a.png")
    with matplotlib.rc_context({"lines.linewidth": 3.0}):
        fig({"a": 1}, tmp_path / "a.png")
    fig({"a": 1}, tmp_path / "a.png")
    assert len(calls) == 2


def test_a_kept_figure_is_copied_without_pyplot(tmp_path):
    # a second process asking for a figure it has in the cache copies the file without
    # importing pyplot (a quarter of a second of a reproduction that draws nothing)
    code = ("import sys, numpy as np; from pathlib import Path; "
            "from tdeadrc.output import figures; "
            "t = np.linspace(0.0, 4.0, 400); "
            f"figures.hysteresis_loop(np.sin(t), np.cos(t), Path(sys.argv[1]), 'kept'); "
            "print('matplotlib.pyplot' in sys.modules)")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("TDEADRC_FIGURE_CACHE", None)
    outs = [subprocess.run([sys.executable, "-c", code, str(tmp_path / f"{i}.png")],
                           capture_output=True, text=True, check=True, env=env).stdout.strip()
            for i in range(2)]
    assert outs == ["True", "False"]
    assert (tmp_path / "0.png").read_bytes() == (tmp_path / "1.png").read_bytes()
