"""Disturbance signals against their closed forms (Eq. 26 square wave, windows, seeded noise),
and the loop's response to input, output and measurement disturbances."""

import numpy as np
import pytest

import tdeadrc
from tdeadrc.blocks.disturbance import signal_samples

T = np.arange(0, 40.0005, 0.001)


def test_eq26_square_wave_term():
    s = signal_samples("square", T, amplitude=0.2, period=16.0)
    assert s[0] == 0.0                      # sign(sin(0)) = 0
    assert np.all(s[(T > 0) & (T < 8)] == 0.2)
    assert np.all(s[(T > 8) & (T < 16)] == -0.2)


def test_signals_windows_and_seeded_noise():
    st = signal_samples("step", T, amplitude=2.0, t_start=5.0, t_end=10.0)
    assert st[T < 5].max() == 0 and np.all(st[(T >= 5) & (T < 10)] == 2.0) and st[-1] == 0
    sn = signal_samples("sine", T, amplitude=1.0, frequency=0.5, t_start=1.0)
    assert sn[(T >= 1.0)][0] == 0.0 and np.max(sn) == pytest.approx(1.0, abs=1e-6)
    a = signal_samples("noise", T, std=0.1, seed=7)
    assert np.array_equal(a, signal_samples("noise", T, std=0.1, seed=7))
    assert not np.array_equal(a, signal_samples("noise", T, std=0.1, seed=8))
    assert np.std(a) == pytest.approx(0.1, rel=0.05)
    with pytest.raises(ValueError, match="kind = 'ramp'"):
        signal_samples("ramp", T)


def _with(dist):
    # the paper's plant and ADRC-DI (as paper-4.1 spells them)
    paper = tdeadrc.load_scenario("paper-4.1").given()
    return tdeadrc.load_scenario({
        "name": "d", "simulation": {"t_final": 30.0}, "plant": paper["plant"],
        "disturbance": dist, "controllers": [paper["controllers"][0]]})


def test_adrc_rejects_a_step_input_disturbance():
    res = tdeadrc.simulate(_with({"input": [{"kind": "step", "amplitude": 0.5, "t_start": 10}]}))
    y, t = res.y, res.t
    dip = np.max(np.abs(y[(t > 10) & (t < 20)] - 1))
    assert dip > 0.02                                  # it is felt ...
    assert np.max(np.abs(y[t > 25] - 1)) < 1e-3        # ... and rejected
    np.testing.assert_allclose(res.signals["u_p"][t >= 10] - res.signals["u"][t >= 10], 0.5,
                               atol=1e-12)
    np.testing.assert_array_equal(res.signals["u_p"][t < 10], res.signals["u"][t < 10])


def test_output_disturbance_enters_the_measurement():
    res = tdeadrc.simulate(_with({"output": [{"kind": "step", "amplitude": 0.3, "t_start": 10}]}))
    t, y = res.t, res.y
    # the loop drives the *measured* output back to the reference
    assert np.max(np.abs(y[t > 25] - 1)) < 1e-3
    assert y[(t >= 10)][0] - y[(t < 10)][-1] == pytest.approx(0.3, abs=1e-3)


def test_measurement_noise_is_reproducible():
    noisy = {"output": [{"kind": "noise", "std": 0.001, "seed": 3}]}
    a, b = tdeadrc.simulate(_with(noisy)), tdeadrc.simulate(_with(noisy))
    assert np.array_equal(a.y, b.y) and a.converged
