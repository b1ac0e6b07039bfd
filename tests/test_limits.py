"""Work the simulator refuses before it allocates: delays longer than the run, and runs or
batches whose memory estimate is above the budget (``TDEADRC_MEMORY_LIMIT``).  The estimates
are checked against what ``tracemalloc`` measures."""

from __future__ import annotations

import re
import tracemalloc

import numpy as np
import pytest

import tdeadrc
from tdeadrc.cli.main import main
from tdeadrc.scenario.config import ConfigError
from tdeadrc.sim import loop
from tdeadrc.sim.build import compile_run
from tdeadrc.sim.limits import CompileError, MemoryLimitError, memory_limit, run_bytes

# ---- delays longer than the run --------------------------------------------------------------


@pytest.mark.parametrize("source, over, ctrl, field", [
    ("paper-4.1", "controllers.TDE-ADRC.tde.L=1e6", "TDE-ADRC", "tde.L: a delay of 1000000.0 s"),
    ("paper-4.1", "controllers.TDE-ADRC.tde.L=20.001", "TDE-ADRC", "tde.L: a delay of 20.001 s"),
    ("paper-4.1", "plant.output_delay=25.0", "ADRC-DI", "plant.output_delay: a delay of 25.0 s"),
    ("paper-4.1", "plant.input_delay=1e5", "ADRC-DI", "plant.input_delay: a delay of 100000.0"),
    ("paper-4.1", "controllers.ADRC-DI.eso.design_delay=21.0", "ADRC-DI",
     "eso.design_delay: a delay of 21.0 s"),
    ("paper-4.3", "plant.delay_schedule.0.output_delay_scale=1e6", "ADRC-DI",
     "plant.delay_schedule[0].output_delay_scale: a delay of 100000.0"),
    ("paper-4.3", "plant.delay_schedule.0={t = 20.0, output_delay = 50.0}", "ADRC-DI",
     "plant.delay_schedule[0].output_delay: a delay of 50.0 s"),
])
def test_delay_longer_than_the_run_is_refused_before_allocating(source, over, ctrl, field):
    scn = tdeadrc.load_scenario(source, [over])
    tracemalloc.start()
    try:
        with pytest.raises(CompileError) as e:
            compile_run(scn, scn.controller(ctrl))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert str(e.value).startswith(field) and "longer than the run" in str(e.value)
    assert peak < 2e6          # not even the time grid (20 s at 1 ms is 160 kB per array)


def test_delay_of_the_whole_run_is_accepted_and_hides_the_response():
    # with y(t) = x(t - tau), tau = t_final: every sample of the run is before the plant
    # has responded
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.2", "plant.output_delay=0.2"])
    res = tdeadrc.simulate(scn, "ADRC-DI")
    assert res.converged and np.all(res.y == 0.0)


def test_cli_refuses_a_delay_longer_than_the_run(capsys):
    rc = main(["run", "paper-4.1", "--set", "controllers.TDE-ADRC.tde.L=1e6"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "tde.L: a delay of 1000000.0 s is longer than the run (simulation.t_final = " \
           "20.0 s)" in err[0]


def test_batch_fast_path_marks_a_delay_longer_than_the_run():
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=0.5"])
    res = tdeadrc.simulate_batch(scn, {"tde.L": [0.001, 30.0], "tde.eta": [0.001, 0.001]},
                                 controller="TDE-ADRC", on_invalid="mark")
    assert res.valid.tolist() == [True, False]
    assert "tde.L: a delay of 30.0 s is longer than the run" in res.errors[1]


# ---- the memory budget -------------------------------------------------------------------------

def _meminfo_available() -> int:
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no MemAvailable")


@pytest.mark.parametrize("text, value", [("512M", 512e6), ("2GiB", 2 * 2**30),
                                         ("1.5G", 1.5e9), ("123456", 123456.0),
                                         ("off", None)])
def test_memory_budget_from_the_environment(monkeypatch, text, value):
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", text)
    assert memory_limit()[0] == value


def test_memory_budget_default_and_bad_values(monkeypatch):
    monkeypatch.delenv("TDEADRC_MEMORY_LIMIT", raising=False)
    limit, source = memory_limit()
    assert limit == pytest.approx(0.8 * _meminfo_available(), rel=0.2)
    assert "TDEADRC_MEMORY_LIMIT" in source
    for bad in ("abc", "-1G", "nanM", "12Q"):
        monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", bad)
        with pytest.raises(ConfigError, match="TDEADRC_MEMORY_LIMIT"):
            memory_limit()


@pytest.mark.parametrize("record", [True, False])
def test_run_estimate_bounds_what_a_run_allocates(record):
    scn = tdeadrc.load_scenario("paper-4.4")
    for c in scn.controllers:
        tdeadrc.simulate(scn, c.name, record=record)        # compiled before measuring
        tracemalloc.start()
        try:
            res = tdeadrc.simulate(scn, c.name, record=record)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        est = run_bytes(scn, c, record)
        assert peak <= est <= 1.6 * peak, (c.name, peak, est)
        del res


def test_run_above_the_budget_is_refused_naming_size_and_fields(monkeypatch, tmp_path,
                                                                capsys):
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", "8G")
    out = tmp_path / "out"
    # the case: 5e7 steps (the cap) of four controllers, every channel recorded
    rc = main(["run", "paper-4.1", "--set", "simulation.t_final=50000", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert (f"4 runs of 50000001 steps recording {loop.NREC} channels would need about"
            in err[0])
    assert "GB of memory, more than the 8 GB allowed (TDEADRC_MEMORY_LIMIT=8G)" in err[0]
    for advice in ("simulation.t_final", "simulation.dt", "--out"):
        assert advice in err[0]
    assert not out.exists()


def test_python_api_refuses_above_the_budget(monkeypatch):
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", "1M")
    scn = tdeadrc.load_scenario("paper-4.1")
    with pytest.raises(MemoryLimitError, match="record=False"):
        tdeadrc.simulate(scn, "ADRC-DI")
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", "2M")
    assert tdeadrc.simulate(scn, "ADRC-DI", record=False).converged    # 1.4 MB without


@pytest.mark.parametrize("keep, channels", [("y", 1), ("all", loop.NREC)])
def test_batch_keeps_what_its_documentation_says(keep, channels):
    """``8 B × sets × samples`` for "y", NREC times that for "all" (measured), plus the
    per-set working memory of preparing and measuring a set (indices, status, packed
    settings: a few kB per set, whatever the run length)."""
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=5"])
    B, N = 32, 5001
    vals = {"c": np.linspace(0.5, 1.0, B)}
    tdeadrc.simulate_batch(scn, {"c": [0.7]}, controller="TDE-ADRC", keep=keep)
    tracemalloc.start()
    try:
        res = tdeadrc.simulate_batch(scn, vals, controller="TDE-ADRC", keep=keep)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    documented = 8 * B * N * channels
    assert documented <= peak <= documented + 16_000 * B
    assert res.y.shape == (B, N)
    if keep == "all":
        np.testing.assert_array_equal(res.y, res.signals[:, :, loop.R_Y])


def test_batch_above_the_budget_is_refused(monkeypatch):
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", "10M")
    scn = tdeadrc.load_scenario("paper-4.1", ["simulation.t_final=5"])
    with pytest.raises(MemoryLimitError, match=r"a batch of 64 sets of 5001 steps "
                                               r"\(keep='all'\).*keep only y"):
        tdeadrc.simulate_batch(scn, {"c": np.linspace(0.5, 1.0, 64)}, controller="TDE-ADRC",
                               keep="all")
    res = tdeadrc.simulate_batch(scn, {"c": np.linspace(0.5, 1.0, 64)}, controller="TDE-ADRC",
                                 keep="y")               # 2.6 MB
    assert res.y.shape == (64, 5001)


# ---- grids and populations: one estimate, checked before they are built -------------------

_BIG = 10**9
_SIZE_CASES = [
    (["sweep", "paper-4.1", "--grid", f"nlsef.omega_c=5:20:{_BIG}"],
     rf"grid nlsef.omega_c='5:20:{_BIG}' \(1,000,000,000 points\) would need about 512 GB"),
    (["sweep", "paper-4.1", "--grid", "nlsef.omega_c=5:20:1000", "--grid",
      "eso.omega_o=10:50:1000", "--grid", "nlsef.c=0.5:1.5:1000"],
     r"sweep grid of .*nlsef.omega_c: 1000 x eso.omega_o: 1000 x nlsef.c: 1000.*512 GB"),
    (["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param", "tde.eta=0.001:0.01",
      "--popsize", str(_BIG)], r"popsize = 1000000000 \(de: "),
    (["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param", "tde.eta=0.001:0.01",
      "--popsize", str(_BIG), "--method", "ga"], r"popsize = 1000000000 \(ga: "),
    (["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param", "tde.eta=0.001:0.01",
      "--popsize", str(_BIG), "--pareto", "itae,-delay_margin"], r"pop_size = 1000000000"),
    (["tune", "paper-4.1", "--controller", "TDE-ADRC", "--param", "tde.eta=0.001:0.01",
      "--variant-grid", "plant.output_delay=0.01:0.02:40000", "--variant-grid",
      "plant.input_delay=0.01:0.02:40000"],
     r"--variant-grid plant.output_delay: 40000 x plant.input_delay: 40000"),
]


@pytest.mark.parametrize("argv,message", _SIZE_CASES)
def test_study_sizes_are_refused_before_allocating(argv, message, tmp_path, capsys,
                                                  monkeypatch):
    # 8G budget: every case asks for far more (without the check each one died of a
    # MemoryError after allocating gigabytes); the refusal is one line naming the option
    # and the size, and no output folder was written
    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", "8G")
    code = main(argv + ["--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert re.search(message, err), err
    assert "more than the 8 GB allowed" in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_study_size_check_in_the_python_api(monkeypatch):
    from tdeadrc.studies.evaluate import parse_variants
    from tdeadrc.studies.sweep import grid_values

    monkeypatch.setenv("TDEADRC_MEMORY_LIMIT", "1M")
    scn = tdeadrc.load_scenario("paper-4.1")
    with pytest.raises(MemoryLimitError, match=r"grid x='0:1:10000'"):
        grid_values("0:1:10000", "x")
    with pytest.raises(MemoryLimitError, match=r"sweep grid of TDE-ADRC \(tde.eta: 100 x "
                                               r"tde.L: 100\)"):
        tdeadrc.sweep(scn, {"tde.eta": "0.001:0.01:100", "tde.L": "0.001:0.002:100"},
                      controllers=["TDE-ADRC"])
    with pytest.raises(tdeadrc.InputError, match="--variant-grid"):
        parse_variants([], ["plant.output_delay=0.01:0.02:100",
                            "plant.input_delay=0.01:0.02:100"])
    # at the boundary: 512 B a point, 1 MB allowed
    assert len(grid_values("0:1:1900", "x")[0]) == 1900
