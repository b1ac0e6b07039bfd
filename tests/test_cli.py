"""The command line end to end: list, run (text, JSON with null for undefined values, files),
user scenario files, the console script, reproduce."""

import hashlib
import json
import os
import subprocess
import sys

import pytest

from tdeadrc.cli.main import main

VALID_CONTROLLERS = {"ADRC-DI", "TDE-ADRC", "PESO-ADRC", "TDE-PESO-ADRC"}
METRICS = {"itae", "rise_time", "settling_time", "overshoot", "overshoot_0_3", "overshoot_20_22"}


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("paper-4.1", "paper-4.6", "paper-fig1"):
        assert name in out


def test_run_json(capsys):
    assert main(["run", "paper-4.1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["scenario"] == "paper-4.1"
    assert [r["controller"] for r in data["runs"]] == ["ADRC-DI", "TDE-ADRC", "PESO-ADRC",
                                                       "TDE-PESO-ADRC"]
    for r in data["runs"]:
        assert r["status"] == "converged" and r["converged"] is True
        assert r["diverged_at"] is None
        assert set(r["metrics"]) >= {"itae", "rise_time", "settling_time", "overshoot"}


def test_run_json_unstable_is_null_not_nan(capsys):
    assert main(["run", "paper-4.1", "--json", "--set", "plant.B=[0.0, -2.0]"]) == 0
    text = capsys.readouterr().out
    assert "NaN" not in text
    data = json.loads(text)
    # a plant with the wrong sign of its gain runs away: stopped at the divergence bound
    assert all(r["status"] == "diverged" and r["converged"] is False
               and r["diverged_at"] > 0 and r["metrics"]["itae"] is None for r in data["runs"])


def test_run_out_writes_files(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "paper-4.2", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"ADRC-DI.csv", "TDE-PESO-ADRC.csv", "summary.json", "response.png",
            "control.png"} <= names
    header = (out / "TDE-ADRC.csv").read_text().splitlines()[0]
    assert header.startswith("t,y,u,u_A,u_p,z1,z2,z3,y_hat,delta_hat,zeta_hat,w")


def test_bad_input_clear_error_and_nothing_written(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["run", "paper-4.1", "--set", "hysteresis.gamma=-1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "hysteresis.gamma = -1" in err and "Traceback" not in err
    assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[simulation]\ndt = \n")
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert "TOML syntax error" in capsys.readouterr().err
    bad.write_text("name = 'x'\n[[controllers]]\nstructure = 'ADRC-DI'\n[plant]\nA = 3\n")
    assert main(["run", str(bad)]) == 2
    assert "plant.A" in capsys.readouterr().err
    assert not out.exists()
    rc = main(["run", "paper-4.1", "--set", "plant.output_delay=0.1005", "--out", str(out)])
    assert rc == 2 and "not a whole number of steps" in capsys.readouterr().err
    assert not out.exists()


def test_user_scenario_file(tmp_path, capsys):
    f = tmp_path / "mine.toml"
    f.write_text("""
name = "mine"
description = "third-order plant with a 50 ms delay"
[simulation]
t_final = 10.0
[plant]
num = [6.0]
den = [1.0, 6.0, 11.0, 6.0]
output_delay = 0.05
[[controllers]]
structure = "LADRC"
nlsef = { omega_c = 1.5 }
eso = { omega_o = 15.0, b0 = 6.0 }
""")
    assert main(["run", str(f), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["runs"][0]["status"] == "converged"


def test_console_script_entry_point():
    proc = subprocess.run([sys.executable, "-m", "tdeadrc.cli.main", "list"], capture_output=True,
                          text=True, check=True)
    assert "paper-4.3" in proc.stdout


@pytest.mark.slow
def test_reproduce_end_to_end(tmp_path):
    out = tmp_path / "repro"
    proc = subprocess.run([sys.executable, "-m", "tdeadrc.cli.main", "reproduce", "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    # progress on stderr: a line per experiment and controller (`make reproduce` shows it)
    assert "Figure 1: hysteresis loop" in proc.stderr
    for exp in ("4.1", "4.2", "4.3", "4.4", "4.6"):
        assert f"paper-{exp}: TDE-ADRC" in proc.stderr, exp
    records = json.loads((out / "results.json").read_text())
    for r in records:
        if r["experiment"] in ("4.1", "4.2", "4.3", "4.4", "4.6"):
            assert r["controller"] in VALID_CONTROLLERS and r["metric"] in METRICS
            assert r["status"] in ("converged", "oscillating", "diverged")
            assert r["converged"] is (r["status"] == "converged") and "stable" not in r
            assert r["value"] is None or isinstance(r["value"], float)
    assert {r["experiment"] for r in records} >= {"4.1", "4.2", "4.3", "4.4", "4.6"}
    assert all("tau_s" in r for r in records if r["experiment"] == "4.6")
    t4 = [r for r in records if r["experiment"] == "4.4" and r["controller"] == "PESO-ADRC"
          and r["metric"] != "settling_time"]  # Table 4 has no settling time
    assert t4 and all(r["paper"] is None and r["paper_note"] == "unstable" for r in t4)
    for n in range(1, 7):
        assert (out / f"table{n}.md").exists() and (out / f"table{n}.csv").exists()
    for fig in ("fig01_hysteresis_loop", "fig07a", "fig07b", "fig08a", "fig08b", "fig09",
                "fig10", "fig11", "fig12", "fig13a", "fig13b", "fig13c", "fig13d", "fig14",
                "fig15"):
        assert (out / f"{fig}.png").stat().st_size > 10_000, fig
    report = (out / "report.md").read_text()
    assert "Table 4" in report and "does **not** reproduce" in report
    # the runs that do not converge are named, and marked beside their numbers
    osc = {(r["controller"], r["tau_s"]) for r in records
           if r["experiment"] == "4.6" and r["status"] != "converged"}
    assert osc == {("TDE-ADRC", 0.19)} | {("TDE-PESO-ADRC", t) for t in (0.11, 0.13, 0.15, 0.17)}
    assert all(r["status"] == "converged" for r in records
               if r["experiment"] in ("4.1", "4.2", "4.3", "4.4"))
    assert "(oscillating)" in (out / "table5.md").read_text()
    assert "4.6 TDE-ADRC at τs = 0.19 s (oscillating)" in report
    assert "printed 55.93 ≠ 23.81" in (out / "table1.md").read_text()
    assert not list(out.glob(".*.tmp"))
    # the report parts run in worker processes by default: the file is the one recorded
    # for this platform, which tests/test_golden.py also checks an in-process, serial
    # (--jobs 1) run against
    from test_golden import _golden

    digest = hashlib.sha256((out / "results.json").read_bytes()).hexdigest()
    assert digest == _golden()["results_json"]


def test_version(capsys):
    import tomllib
    from pathlib import Path

    import tdeadrc

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"tdeadrc {tdeadrc.__version__}"
    # the version the package reports is the one it is published under
    meta = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert tdeadrc.__version__ == meta["project"]["version"]


def test_run_controller_selects(capsys):
    assert main(["run", "paper-4.1", "--json"]) == 0
    full = {r["controller"]: r for r in json.loads(capsys.readouterr().out)["runs"]}
    assert main(["run", "paper-4.1", "--json", "--controller", "TDE-PESO-ADRC",
                 "--controller", "ADRC-DI"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    # only those two, in the scenario's order, and each one exactly as in the full run
    assert [r["controller"] for r in runs] == ["ADRC-DI", "TDE-PESO-ADRC"]
    for r in runs:
        assert r == full[r["controller"]]


def test_run_controller_unknown(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["run", "paper-4.1", "--controller", "TDE-ADRX", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "'TDE-ADRX'" in err
    for name in VALID_CONTROLLERS:
        assert name in err
    assert not out.exists()


@pytest.mark.parametrize("scenario", ["paper-4.2", "paper-fig1"])
def test_run_out_lists_what_it_wrote(tmp_path, capsys, scenario):
    out = tmp_path / "o"
    assert main(["run", scenario, "--out", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    json.loads(cap.out)  # the listing does not get into the JSON document
    listed = [ln[len("wrote "):] for ln in cap.err.splitlines() if ln.startswith("wrote ")]
    # one line per file, and exactly the files that are in the folder afterwards
    assert len(listed) == len(set(listed))
    assert {str(p) for p in out.iterdir()} == set(listed)


def test_command_line_keeps_blas_to_one_thread():
    """The runs are the parallelism; BLAS threads would only spin on their cores."""
    code = ("from tdeadrc.cli.main import main; import threadpoolctl; main(['list']); "
            "print(sorted({i['num_threads'] for i in threadpoolctl.threadpool_info() "
            "if i['user_api'] == 'blas'}))")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": ""}
    env.pop("OPENBLAS_NUM_THREADS")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip().splitlines()[-1]
    assert out == "[1]"


def test_a_reader_that_closes_the_output_early_ends_the_command_quietly():
    # `tdeadrc list | head -0`: the pipe's read end is closed before anything is written,
    # so the first write fails; the command stops with 128 + SIGPIPE and prints nothing
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, "-m", "tdeadrc.cli", "list"], stdout=w,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""
