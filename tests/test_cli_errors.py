"""The command line under bad input and signals: one line naming key, value and rule, exit
status 2, never a traceback; SIGTERM and Ctrl-C end every process and leave no temporary
files; warnings on one line, once per field."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tdeadrc.cli.main import main

SRC = str(Path(__file__).resolve().parent.parent / "src")
ENTRY = ("import sys, signal, faulthandler; faulthandler.register(signal.SIGUSR1, all_threads=True); "
         "from tdeadrc.cli import main; sys.exit(main())")


def _err_lines(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def _bad_inputs(tmp_path: Path) -> list[tuple[list[str], str]]:
    """(argv, text the one error line must contain)."""
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    afile = tmp_path / "afile"
    afile.write_text("")
    tune = ["tune", "paper-4.1", "--controller", "ADRC-DI", "--param", "c=0.1:5"]
    sweep = ["sweep", "paper-4.1", "--controller", "ADRC-DI", "--grid", "c=0.5,0.6"]
    return [
        (["run", "does-not-exist.toml"], "'does-not-exist.toml': no such file"),
        (["run", "paper-4.1", "--set", "nonsense"], "--set 'nonsense'"),
        (["run", "paper-4.1", "--set", "plant.A=[[1,2],[3]]"], "plant.A = [[1.0, 2.0], [3.0]]"),
        (["run", "paper-4.1", "--set", "plant.B=[1,2,3]"], "plant.B"),
        (["run", str(latin1)], "not UTF-8"),
        (["margins", "paper-fig1"], "paper-fig1"),
        (sweep + ["--dask", "not-an-address"], "--dask = 'not-an-address'"),
        (sweep + ["--dask", "tcp://host:99999"], "--dask = 'tcp://host:99999'"),
        (sweep + ["--chunk-size", "0"], "--chunk-size: '0'"),
        (sweep + ["--metric", "../../x"], "--metric = '../../x'"),
        (sweep + ["--x", "nope"], "--x = 'nope'"),
        (tune + ["--popsize", "0"], "--popsize: '0'"),
        (tune + ["--maxiter", "-1"], "--maxiter: '-1'"),
        (tune + ["--seed", "-1"], "seed = -1"),
        (tune + ["--out", str(afile)], f"--out = '{afile}': is an existing file"),
        (["reproduce", "--jobs", "0"], "--jobs: '0'"),
        (["reproduce", "--out", str(afile / "sub")], "is a file"),
        (["run", "paper-4.1", "--out", str(tmp_path / ("n" * 300))], "bytes long"),
        (["run", "paper-4.1", "--set", 'controllers.0.name="../../escape"', "--out",
          str(tmp_path / "o")], "controllers[0].name = '../../escape'"),
        (["run"], "required: scenario"),
        (["frobnicate"], "invalid choice"),
    ]


def test_bad_input_one_line_exit_2(tmp_path, capsys):
    for argv, text in _bad_inputs(tmp_path):
        rc = main(argv)
        lines = _err_lines(capsys)
        assert rc == 2, (argv, lines)
        assert len(lines) == 1, (argv, lines)
        assert text in lines[0] and "Traceback" not in lines[0], (argv, lines)
    # nothing was written anywhere, in particular outside --out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "latin1.toml"]
    assert not list(tmp_path.parent.glob("escape*"))


def test_bad_input_in_a_fresh_process(tmp_path):
    # the whole stderr of the console entry point, start-up included
    env = {**os.environ, "PYTHONPATH": SRC}
    for argv in (["run", "does-not-exist.toml"], ["margins", "paper-fig1"],
                 ["tune", "paper-4.1", "--param", "c=0.1:5", "--popsize", "0"]):
        p = subprocess.run([sys.executable, "-c", ENTRY, *argv], capture_output=True,
                           text=True, env=env, cwd=tmp_path, check=False)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert p.returncode == 2 and len(lines) == 1, (argv, p.stderr)


def test_last_resort_guard(monkeypatch, capsys):
    m = sys.modules["tdeadrc.cli.main"]  # the module (tdeadrc.cli.main is the function)

    def failing(exc):
        def cmd(args):
            raise exc
        return cmd

    monkeypatch.delenv("TDEADRC_DEBUG", raising=False)
    monkeypatch.setattr(m, "_cmd_list", failing(ValueError("bad value\nsecond line")))
    assert main(["list"]) == 2
    assert _err_lines(capsys) == ["tdeadrc list: error: ValueError: bad value second line"]
    monkeypatch.setattr(m, "_cmd_list", failing(RuntimeError("a bug")))
    assert main(["list"]) == 1
    (line,) = _err_lines(capsys)
    assert "internal error: RuntimeError: a bug" in line and "TDEADRC_DEBUG=1" in line
    monkeypatch.setenv("TDEADRC_DEBUG", "1")
    with pytest.raises(RuntimeError, match="a bug"):
        main(["list"])
    monkeypatch.setattr(m, "_cmd_list", failing(KeyboardInterrupt()))
    assert main(["list"]) == 130
    assert _err_lines(capsys) == ["tdeadrc list: interrupted"]


def test_rounded_delay_warning_once_per_field(tmp_path, capsys):
    rc = main(["sweep", "paper-4.1", "--controller", "TDE-ADRC", "--quiet",
               "--set", "simulation.delay_rounding=round", "--set", "simulation.t_final=0.2",
               "--set", "controllers.TDE-ADRC.tde.L=0.0015",
               "--grid", "L=0.0015,0.0025,0.0035", "--grid", "eta=0.001,0.002",
               "--out", str(tmp_path / "o")])
    assert rc == 0
    lines = _err_lines(capsys)
    assert len(lines) == 1, lines
    assert lines[0].startswith("warning: RoundedDelayWarning: tde.L = 0.0015 s rounded to 2 "
                               "steps")


def test_counts_refused_in_the_python_api(tmp_path):
    import tdeadrc
    from tdeadrc.paper.reproduce import reproduce
    from tdeadrc.scenario.config import ConfigError
    from tdeadrc.sim.batch import simulate_batch
    from tdeadrc.studies.tune import tune

    scn = tdeadrc.load_scenario("paper-4.1")
    for kw in ({"threads": 0}, {"threads": -2}, {"chunk_size": 0}, {"threads": 1.5}):
        (key, val), = kw.items()
        with pytest.raises(ConfigError, match=f"{key} = {val!r}: must be a whole number"):
            simulate_batch(scn, {"c": [0.7]}, controller="ADRC-DI", **kw)
    for kw in ({"popsize": 0}, {"maxiter": -1}, {"seed": -1}):
        with pytest.raises(ConfigError, match=f"{next(iter(kw))} = "):
            tune(scn, {"c": (0.1, 5.0)}, controller="ADRC-DI", **kw)
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(ConfigError, match="out = .*: is an existing file"):
        tune(scn, {"c": (0.1, 5.0)}, controller="ADRC-DI", out=afile, maxiter=1,
             progress=lambda p: pytest.fail("the search started"))
    with pytest.raises(ConfigError, match="jobs = 0"):
        reproduce(tmp_path / "r", jobs=0)
    assert not (tmp_path / "r").exists()


# ---- signals and worker processes (reproduce) ----------------------------------------

def _descendants(pid: int) -> list:
    psutil = pytest.importorskip("psutil")
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _alive(procs) -> list[int]:
    import psutil

    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def _snapshot(folder: Path) -> dict:
    return {str(f): f.stat().st_mtime_ns for f in folder.rglob("*") if f.is_file()}


def _start_reproduce(out: Path, log: Path, **kw) -> subprocess.Popen:
    # stderr goes to a file: a pipe would stay open as long as an orphan worker lives
    env = {**os.environ, "PYTHONPATH": SRC}
    with open(log, "w") as f:
        return subprocess.Popen([sys.executable, "-c", ENTRY, "reproduce", "--jobs", "2",
                                 "--out", str(out)], stderr=f, text=True, env=env, **kw)


def _wait_for_worker(p: subprocess.Popen, log: Path, timeout: float = 90.0) -> list:
    """The descendants once the worker has started its part (seen in the log)."""
    t_end = time.monotonic() + timeout
    while "4.7:" not in log.read_text():  # the worker's part (Section 4.7) is running
        assert p.poll() is None, "reproduce ended before its worker started"
        assert time.monotonic() < t_end, "the worker never started"
        time.sleep(0.2)
    return _descendants(p.pid)


def _kill_all(p: subprocess.Popen, kids) -> None:
    for k in _alive(kids):
        os.kill(k, signal.SIGKILL)
    if p.poll() is None:
        p.kill()
        p.wait()


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGTERM", "Ctrl-C"])
def test_reproduce_interrupted_ends_everything(tmp_path, how):
    out, log = tmp_path / "r", tmp_path / "stderr.txt"
    p = _start_reproduce(out, log, start_new_session=True)
    kids = []
    try:
        kids = _wait_for_worker(p, log)
        assert kids, "expected worker processes"
        t0 = time.monotonic()
        if how == "SIGTERM":
            p.send_signal(signal.SIGTERM)
        else:  # a terminal's Ctrl-C goes to the whole process group
            os.killpg(p.pid, signal.SIGINT)
        try:
            rc = p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGUSR1)
            time.sleep(2)
            print(log.read_text()[-20000:])
            raise
        took = time.monotonic() - t0
        t_end = time.monotonic() + 1.0   # every worker gone within a second of the parent
        while _alive(kids) and time.monotonic() < t_end:
            time.sleep(0.05)
        alive = _alive(kids)
    finally:
        _kill_all(p, kids)
    assert rc == (143 if how == "SIGTERM" else 130)
    assert took < 10, took
    err = log.read_text()
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("tdeadrc reproduce: interrupted")
    assert alive == []
    assert not list(out.rglob("*.tmp"))
    before = _snapshot(out)
    time.sleep(2.0)
    assert _snapshot(out) == before  # nothing keeps writing


def test_reproduce_workers_die_with_a_killed_parent(tmp_path):
    out, log = tmp_path / "r", tmp_path / "stderr.txt"
    p = _start_reproduce(out, log)
    kids = []
    try:
        kids = _wait_for_worker(p, log)
        p.kill()  # no cleanup at all in the parent
        p.wait(timeout=10)
        t_end = time.monotonic() + 10
        while _alive(kids) and time.monotonic() < t_end:
            time.sleep(0.2)
        alive = _alive(kids)
    finally:
        _kill_all(p, kids)
    assert alive == []
    assert not list(out.rglob("*.tmp"))


_FAIL_FIRST_WRITE = """
import sys, time
from pathlib import Path
import tdeadrc.output.figures as figures
from tdeadrc.paper.reproduce import reproduce

t_fail = []

def fail(*a, **k):
    t_fail.append(time.monotonic())
    raise OSError(28, "No space left on device")

figures.hysteresis_loop = fail
try:
    reproduce(Path(sys.argv[1]), quiet=True, jobs=2)
except OSError:
    import multiprocessing
    # from the failure on: the first loop's compilation (an empty cache) comes before it
    print(round(time.monotonic() - t_fail[0], 2), len(multiprocessing.active_children()))
"""


def test_reproduce_failure_does_not_wait_for_workers(tmp_path):
    # the worker's part takes about a minute; a failure at the first write must not
    env = {**os.environ, "PYTHONPATH": SRC}
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", _FAIL_FIRST_WRITE, str(tmp_path / "r")],
                       capture_output=True, text=True, env=env, timeout=60, check=False)
    total = time.monotonic() - t0
    took, alive = p.stdout.split()
    assert float(took) < 10 and int(alive) == 0, p.stdout + p.stderr
    assert total < 30, total
    assert not list((tmp_path / "r").rglob("*.tmp"))


_STUCK = """
import sys
import numba
import tdeadrc.cli.main  # noqa: F401
m = sys.modules["tdeadrc.cli.main"]


@numba.njit(nogil=True)
def spin(n):  # minutes in compiled code, where Python's signal handler cannot run
    s = 0.0
    for i in range(n):
        s += (i % 7) * 1e-9
    return s


def cmd(args):
    spin(10)
    print("ready", file=sys.stderr, flush=True)
    return int(spin(10**13) > 0)


m._cmd_list = cmd
m.GRACE_S = float(sys.argv[1])
sys.exit(m.main(["list"]))
"""


@pytest.mark.parametrize("second", [False, True])
def test_signal_ends_a_process_stuck_in_compiled_code(tmp_path, second):
    env = {**os.environ, "PYTHONPATH": SRC}
    log = tmp_path / "stderr.txt"
    with open(log, "w") as f:
        p = subprocess.Popen([sys.executable, "-c", _STUCK, "3" if not second else "60"],
                             stderr=f, env=env)
    try:
        t_end = time.monotonic() + 60
        while "ready" not in log.read_text():
            assert p.poll() is None and time.monotonic() < t_end, log.read_text()
            time.sleep(0.1)
        time.sleep(0.5)  # into spin() for sure
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        if second:
            time.sleep(0.5)
            p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=30)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    lines = log.read_text().strip().splitlines()
    assert rc == 143 and lines[1:] == [
        "tdeadrc list: interrupted (SIGTERM); "
        + ("signalled again" if second else "clean-up took more than 3 s") + ", exiting now"]
    assert (took < 3 if second else 2.5 < took < 10), took


@pytest.mark.parametrize("setting, meant", [
    ("controllers.0.nlsef.omega_cc=3", "omega_c"),
    ("controllers.TDE-ADRC.tde.etta=0.01", "eta"),
    ("plant.output_dela=0.1", "output_delay"),
    ("disturbance.input=[{kind='step', amplitud=1.0}]", "amplitude"),
])
def test_unknown_key_did_you_mean(capsys, setting, meant):
    assert main(["show", "paper-4.1"]) == 0
    shown = capsys.readouterr().out
    rc = main(["show", "paper-4.1", "--set", setting])
    err = _err_lines(capsys)
    assert rc == 2 and len(err) == 1
    assert "unknown key" in err[0] and f"did you mean {meant!r}?" in err[0]
    # the key suggested is one `show` lists (paper-4.1 has no inputs; omega_c is an input
    # of the NLSEF's design that `show` gives as the h1 it makes)
    if meant not in ("amplitude", "omega_c"):
        assert f"{meant} = " in shown


def test_unknown_key_far_from_any_no_suggestion(capsys):
    assert main(["show", "paper-4.1", "--set", "simulation.qqqqqq=1"]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "unknown key" in err[0] and "did you mean" not in err[0]


@pytest.mark.parametrize("how", ["wrapped", "signal"])
def test_an_interrupt_turned_into_another_error_is_still_an_interrupt(monkeypatch, capsys,
                                                                        how):
    """Code an interrupt passes through may re-raise it as another exception (Python does,
    while it creates a class during an import: RuntimeError "Error calling __set_name__");
    the command still ends as interrupted (130, 143 for SIGTERM), not as an internal error."""
    import tdeadrc.scenario.load as load_mod
    from tdeadrc.cli.main import main

    def wrapped():
        raise RuntimeError("Error calling __set_name__") from KeyboardInterrupt()

    def by_signal():
        try:
            signal.raise_signal(signal.SIGTERM)   # the CLI's handler raises KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise RuntimeError("Error calling __set_name__") from e

    monkeypatch.setattr(load_mod, "describe_shipped", wrapped if how == "wrapped" else by_signal)
    rc = main(["list"])
    err = capsys.readouterr().err
    assert rc == (130 if how == "wrapped" else 143), err
    assert err.strip().splitlines()[-1].startswith("tdeadrc list: interrupted")
    assert "internal error" not in err
