"""Report parts of ``reproduce`` shared between the calling process and its workers
(tdeadrc.paper.workers.Parts): a part the caller was to run is run once, by whichever
process claims it first, and gives the same result either way."""

from __future__ import annotations

import contextlib
import os
import sys
import textwrap
import time

import pytest

from tdeadrc.paper import workers

_MODULE = '''
import os, time
from pathlib import Path

def _wait_for(path, timeout=120.0):
    t_end = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < t_end, f"{path} never appeared"
        time.sleep(0.02)

def offered(out, progress):
    """The caller's part: says who runs it."""
    (Path(out) / "offered-started").write_text(str(os.getpid()))
    return {"pid": os.getpid(), "value": sum(i * i for i in range(1000))}

def quick(out, progress):
    return {"pid": os.getpid()}

def held(out, progress):
    """A worker's part that waits until the caller lets it go."""
    _wait_for(Path(out) / "release")
    return {"pid": os.getpid()}
'''


@pytest.fixture
def part_module(tmp_path, monkeypatch):
    (tmp_path / "fake_parts.py").write_text(textwrap.dedent(_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))   # forked workers inherit sys.path
    sys.modules.pop("fake_parts", None)
    return tmp_path


@contextlib.contextmanager
def _shared(out, names):
    """The parts ``names`` shared with one worker; the pool is shut down afterwards (and
    a part waiting for its release let go)."""
    pool, parts = workers.start_parts(names, (), out, True, jobs=2)
    try:
        yield parts
    finally:
        (out / "release").write_text("")
        pool.shutdown()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux")
def test_a_worker_done_early_takes_the_callers_part(part_module):
    out = part_module
    with _shared(out, ("fake_parts:offered", "fake_parts:quick")) as parts:
        # the caller gets to its part only once the worker has started it
        t_end = time.monotonic() + 120
        while not (out / "offered-started").exists():
            assert time.monotonic() < t_end
            time.sleep(0.02)
        got = parts.result(0, "fake_parts:offered", out, True, 0.0)
        assert got["pid"] != os.getpid()                # run by the worker, once
        assert got["value"] == sum(i * i for i in range(1000))
        assert parts.result(1, "fake_parts:quick", out, True, 0.0)["pid"] != os.getpid()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workers are forked on Linux")
def test_the_caller_runs_its_part_when_it_gets_there_first(part_module):
    out = part_module
    with _shared(out, ("fake_parts:offered", "fake_parts:held")) as parts:
        got = parts.result(0, "fake_parts:offered", out, True, 0.0)
        assert got["pid"] == os.getpid()
        (out / "release").write_text("")
        assert parts.result(1, "fake_parts:held", out, True, 0.0)["pid"] != os.getpid()
        # the worker found the part claimed and left it
        assert parts.offered[0].result(timeout=120) is None


def test_one_process_runs_every_part_itself(part_module):
    pool, parts = workers.start_parts(("fake_parts:offered",), (), part_module, True, jobs=1)
    assert pool is None and not parts
    assert parts.result(0, "fake_parts:offered", part_module, True, 0.0)["pid"] == os.getpid()
