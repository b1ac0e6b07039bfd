"""The user guide's "From TOML to a tuned, checked, exported controller" runs as written:
its TOML block and its shell commands, taken from the page's text itself, with the
search shortened (``--maxiter``/``--popsize``) to keep the test cheap.  The figures the
walk-through quotes for the untuned file are checked against the simulator."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

import tdeadrc
from tdeadrc.cli.main import main

PAGE = Path(__file__).resolve().parent.parent / "docs" / "guide" / "scenario.md"
HEADING = "## From TOML to a tuned, checked, exported controller"


def _section() -> str:
    text = PAGE.read_text("utf-8")
    start = text.index(HEADING)
    end = text.find("\n## ", start + len(HEADING))
    end = len(text) if end < 0 else end
    return text[start:end]


def _blocks(section: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", section, flags=re.S)


def _commands(block: str) -> list[list[str]]:
    """The ``tdeadrc`` command lines of a shell block: continuations joined, comments off."""
    joined = re.sub(r"\\\n\s*", " ", block)
    out = []
    for line in joined.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        argv = shlex.split(line, comments=True)
        assert argv[0] == "tdeadrc", line
        out.append(argv[1:])
    return out


def _shorten(argv: list[str]) -> list[str]:
    # a two-generation search of three candidates per parameter: the same commands,
    # a smaller search
    argv = list(argv)
    for opt, val in (("--maxiter", "2"), ("--popsize", "3")):
        if opt in argv:
            argv[argv.index(opt) + 1] = val
    return argv


@pytest.mark.slow
def test_walkthrough_runs_as_written(tmp_path, monkeypatch, capsys):
    sec = _section()
    toml_blocks, sh_blocks = _blocks(sec, "toml"), _blocks(sec, "sh")
    assert len(toml_blocks) == 1 and len(sh_blocks) == 1
    assert "my-plant.toml" in sec and "observers" in toml_blocks[0]
    monkeypatch.chdir(tmp_path)
    Path("my-plant.toml").write_text(toml_blocks[0])
    cmds = _commands(sh_blocks[0])
    assert [c[0] for c in cmds] == ["show", "run", "tune", "run", "margins", "export"]
    for argv in cmds:
        assert main(_shorten(argv)) == 0, argv
        capsys.readouterr()
    assert Path("tuned/tuned.toml").is_file() and Path("run/LADRC.csv").is_file()
    assert any(Path("fw").iterdir())
    # tuned.toml is my-plant.toml with the tuned keys changed: the comment lines of the
    # page's block are all still there
    tuned = Path("tuned/tuned.toml").read_text()
    for line in toml_blocks[0].splitlines():
        if line.startswith("#"):
            assert line in tuned
    # the figures quoted for the untuned file: ITAE 0.0499, 11.5 % overshoot
    res = tdeadrc.simulate(tdeadrc.load_scenario("my-plant.toml"), record=False)
    quoted = re.search(r"ITAE ([0-9.]+), ([0-9.]+) % overshoot", sec)
    assert res.converged
    assert res.metrics["itae"] == pytest.approx(float(quoted.group(1)), abs=5e-5)
    assert res.metrics["overshoot"] == pytest.approx(float(quoted.group(2)), abs=0.05)
