"""The command line's parser loads no numerical library: ``tdeadrc --help``, ``--version``,
every sub-command's ``--help`` and a usage error answer without importing numpy, numba,
pydantic and the rest (which take seconds to load); ``import tdeadrc`` stays as light and
still reaches every public name.

The import graph is checked, not the time: a timed test would fail on a loaded machine and
pass a slow import on a fast one.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import tdeadrc

#: top-level packages that take long to import; none may load before a command runs
HEAVY = ("numpy", "scipy", "numba", "llvmlite", "matplotlib", "control", "pydantic",
         "pydantic_core", "sympy", "pandas", "dask", "distributed", "pymoo", "threadpoolctl")

_PROBE = """
import contextlib, io, json, sys

from tdeadrc.cli.main import build_parser, main

HEAVY = set(json.loads(sys.argv[1]))


def heavy():
    return sorted({name.partition(".")[0] for name in sys.modules} & HEAVY)


seen = {"import": heavy()}
parser = build_parser()
sub = next(a for a in parser._actions if a.choices and a.dest == "command")
runs = {"--help": ["--help"], "--version": ["--version"], "no command": [],
        "unknown option": ["--no-such-option"]}
runs.update({f"{name} --help": [name, "--help"] for name in sub.choices})
codes = {}
for label, argv in runs.items():
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        codes[label] = main(argv)
    seen[label] = heavy()
print(json.dumps({"heavy": seen, "codes": codes, "commands": sorted(sub.choices)}))
"""


@pytest.fixture(scope="module")
def probe():
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(HEAVY)],
                         capture_output=True, text=True, check=True, timeout=120)
    return json.loads(out.stdout)


def test_parser_and_help_import_nothing_heavy(probe):
    loaded = {label: mods for label, mods in probe["heavy"].items() if mods}
    assert not loaded, f"heavy modules imported before a command runs: {loaded}"


def test_probe_ran_every_command_help(probe):
    # the probe must really have gone through argparse's --help of every command
    commands = set(probe["commands"])
    assert {"list", "show", "run", "reproduce", "margins", "tune", "sweep", "export",
            "fit-fopdt", "compare"} <= commands
    codes = probe["codes"]
    assert all(codes[f"{c} --help"] == 0 for c in commands)
    assert codes["--help"] == 0 and codes["--version"] == 0
    assert codes["no command"] == 2 and codes["unknown option"] == 2


def test_version_flag_prints_the_package_version(capsys):
    from tdeadrc.cli import main

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"tdeadrc {tdeadrc.__version__}"


def test_public_names_load_on_first_use():
    for name in tdeadrc.__all__:
        assert name in dir(tdeadrc)
        assert getattr(tdeadrc, name) is not None
    assert callable(tdeadrc.simulate) and callable(tdeadrc.load_scenario)
    from tdeadrc.sim.timeresp import simulate

    assert tdeadrc.simulate is simulate
    with pytest.raises(AttributeError, match="no_such_name"):
        tdeadrc.no_such_name  # noqa: B018


def test_every_input_error_is_caught_by_the_cli_as_bad_input():
    # the CLI catches tdeadrc.InputError (a leaf module) instead of importing the classes
    # defined beside numerical code; each of them must derive from it, or bad input would
    # turn into an "internal error"
    import tdeadrc.cli.main  # noqa: F401
    from tdeadrc.blocks.delay import DelayError
    from tdeadrc.scenario.config import ConfigError
    from tdeadrc.sim.build import CompileError

    m = sys.modules["tdeadrc.cli.main"]   # the package's ``main`` attribute is the function
    for cls in (ConfigError, CompileError, DelayError):
        assert issubclass(cls, m.INPUT_ERRORS), cls
    for cls in (m.UsageError, KeyError):
        assert cls in m.INPUT_ERRORS
