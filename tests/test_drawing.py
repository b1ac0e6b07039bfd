"""Figures drawn in a process of their own (tdeadrc.paper.drawing): the same files as
drawn in place, kept figures copied at once, a failed drawing raised promptly, and no
process left behind."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tdeadrc
from tdeadrc.output import figcache, figures
from tdeadrc.output.figcache import cached_figure
from tdeadrc.paper import drawing

SRC = str(Path(__file__).resolve().parent.parent / "src")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "kept"
    folder.mkdir()
    monkeypatch.setattr(figcache, "cache_dir", lambda: folder)
    return folder


def _loop():
    t = np.linspace(0.0, 4.0, 400)
    return np.sin(t), 0.5 * np.sin(t - 0.3)


def _children() -> list[int]:
    return [p.pid for p in multiprocessing.active_children()]


def test_a_figure_drawn_by_the_drawing_process_is_the_one_drawn_in_place(cache, tmp_path):
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=2.0"])
    results = {c.name: tdeadrc.simulate(scn, c.name) for c in scn.controllers[:2]}
    names = list(results)
    v, w = _loop()
    d = drawing.Drawer(tmp_path, processes=1)
    try:
        a = d.draw(figures.responses, results, names, tmp_path / "a.png", "t", (0.5, 1.0))
        b = d.draw(figures.hysteresis_loop, v, w, tmp_path / "b.png", "loop")
        assert (a, b) == (tmp_path / "a.png", tmp_path / "b.png")   # the promised paths
        d.wait()
    finally:
        d.stop()
    assert _children() == []
    here_a = figures.responses.uncached(results, names, tmp_path / "a2.png", "t", (0.5, 1.0))
    here_b = figures.hysteresis_loop.uncached(v, w, tmp_path / "b2.png", "loop")
    assert a.read_bytes() == here_a.read_bytes()
    assert b.read_bytes() == here_b.read_bytes()
    # the drawing process kept them: the same calls are now copies, made at once
    assert len(list(cache.iterdir())) == 2
    d = drawing.Drawer(tmp_path, processes=1)
    try:
        submitted = len(d._pending)
        c = d.draw(figures.hysteresis_loop, v, w, tmp_path / "c.png", "loop")
        assert len(d._pending) == submitted and c.read_bytes() == b.read_bytes()
        d.wait()
    finally:
        d.stop()


def _fails(v, path, title):
    raise OSError(28, "No space left on device")


_failing = cached_figure(_fails)
_failing.__module__, _failing.__qualname__ = __name__, "_failing"   # picklable by name


def test_a_failed_drawing_is_raised_at_the_next_figure_and_at_wait(cache, tmp_path):
    v, w = _loop()
    d = drawing.Drawer(tmp_path, processes=1)
    try:
        d.draw(_failing, v, tmp_path / "x.png", "x")
        t_end = time.monotonic() + 30
        while not all(f.done() for f in d._pending) and time.monotonic() < t_end:
            time.sleep(0.05)
        with pytest.raises(OSError, match="No space"):
            d.draw(figures.hysteresis_loop, v, w, tmp_path / "y.png", "y")
        with pytest.raises(OSError, match="No space"):
            d.wait()
    finally:
        d.stop()
    assert _children() == []
    assert not list(tmp_path.rglob("*.tmp"))


def test_without_a_process_or_for_other_functions_it_draws_in_place(tmp_path):
    v, w = _loop()
    calls = []

    def plain(path):                 # not a cached figure: not known to be movable
        calls.append(os.getpid())
        return Path(path)

    d = drawing.Drawer(tmp_path, processes=1)
    try:
        d.draw(plain, tmp_path / "p.png")
        d.wait()
    finally:
        d.stop()
    assert calls == [os.getpid()]
    d = drawing.Drawer(tmp_path, processes=0)
    out = d.draw(figures.hysteresis_loop.uncached, v, w, tmp_path / "q.png", "q")
    assert out.exists() and d.pool is None
    # outside a reproduction, draw() is the function itself
    assert drawing.draw(plain, tmp_path / "r.png") == tmp_path / "r.png"
    assert calls == [os.getpid()] * 2


_FAIL_IN_DRAWER = """
import sys, time
from pathlib import Path
import tdeadrc.output.figures as figures
from tdeadrc.output.figcache import cached_figure
from tdeadrc.paper.reproduce import reproduce

def _responses(results, names, path, title, zoom=None, channel="y", ylabel=""):
    raise OSError(28, "No space left on device")

responses = cached_figure(_responses)   # drawn in the drawing process, found there by name
responses.__module__, responses.__qualname__ = "__main__", "responses"
figures.responses = responses
t0 = time.monotonic()
try:
    reproduce(Path(sys.argv[1]), quiet=True, jobs=2)
except OSError as e:
    import multiprocessing
    print(round(time.monotonic() - t0, 2), len(multiprocessing.active_children()), e.errno)
"""


@pytest.mark.slow
def test_reproduce_stops_soon_after_a_failed_drawing(tmp_path):
    """A figure that fails in the drawing process stops the run at the next figure (not at
    its end), with every process ended and no temporary file left."""
    env = {**os.environ, "PYTHONPATH": SRC, "TDEADRC_FIGURE_CACHE": "0"}
    p = subprocess.run([sys.executable, "-c", _FAIL_IN_DRAWER, str(tmp_path / "r")],
                       capture_output=True, text=True, env=env, timeout=300, check=False)
    took, alive, errno = p.stdout.split()
    assert int(errno) == 28 and int(alive) == 0, p.stdout + p.stderr
    # the first response figures are asked for after Section 4.1, the failure is raised
    # at a next one (Section 4.2's unless the machine is very busy), long before the end
    # of the run (Section 4.6, the study sweeps, Section 4.7)
    assert (tmp_path / "r" / "table1.md").exists()
    assert not (tmp_path / "r" / "table5.md").exists()
    assert not list((tmp_path / "r").rglob("*.tmp"))
