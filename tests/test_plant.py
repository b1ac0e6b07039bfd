"""LTI plants: exact ZOH responses against scipy.signal.lsim and cont2discrete, input and
output delays, python-control, state-space and transfer-function constructors agreeing."""

import control
import numpy as np
import pytest
from scipy import signal

from tdeadrc.plants.lti import LTIPlant, simulate_open_loop, zoh

DT = 0.001
A = [[-3.0, 1.0], [-2.0, 0.0]]
B = [0.0, 2.0]
C = [1.0, 0.0]


def _scipy_response(num, den, u, t, delay_in=0, delay_out=0):
    # continuous system driven by a zero-order-held input: lsim with interp=False is exact
    _, y, _ = signal.lsim((num, den), u, t, interp=False)
    shift = delay_in + delay_out
    return np.concatenate([np.zeros(shift), y[: len(y) - shift]])


@pytest.mark.parametrize("kind", ["step", "sine"])
@pytest.mark.parametrize("delay", [0.0, 0.1])
def test_zoh_plant_matches_scipy(kind, delay):
    t = np.arange(0, 8, DT)
    u = np.ones_like(t) if kind == "step" else np.sin(3.0 * t)
    p = LTIPlant.from_ss(A, B, C, output_delay=delay)
    y = simulate_open_loop(p, u, DT)
    ref = _scipy_response([2.0], [1.0, 3.0, 2.0], u, t, delay_out=int(round(delay / DT)))
    np.testing.assert_allclose(y, ref, atol=1e-10)
    if kind == "step":
        assert y[-1] == pytest.approx(1.0, abs=1e-3)  # dc gain 1


def test_input_delay_equals_output_delay_for_lti():
    t = np.arange(0, 5, DT)
    u = np.sin(2 * t) + 0.3
    y_in = simulate_open_loop(LTIPlant.from_ss(A, B, C, input_delay=0.05), u, DT)
    y_out = simulate_open_loop(LTIPlant.from_ss(A, B, C, output_delay=0.05), u, DT)
    np.testing.assert_allclose(y_in, y_out, atol=1e-12)


def test_constructors_agree():
    t = np.arange(0, 4, DT)
    u = np.cos(t)
    ys = [simulate_open_loop(p, u, DT) for p in (
        LTIPlant.from_ss(A, B, C),
        LTIPlant.from_tf([2.0], [1.0, 3.0, 2.0]),
        LTIPlant.from_control(control.tf([2.0], [1.0, 3.0, 2.0])),
        LTIPlant.from_control(control.ss(A, np.array(B)[:, None], np.array(C)[None, :], 0)),
    )]
    for y in ys[1:]:
        np.testing.assert_allclose(y, ys[0], atol=1e-12)


def test_third_order_plant_matches_scipy():
    num, den = [1.0, 4.0], [1.0, 6.0, 11.0, 6.0]
    t = np.arange(0, 6, DT)
    u = np.sign(np.sin(1.3 * t))
    y = simulate_open_loop(LTIPlant.from_tf(num, den, output_delay=0.02), u, DT)
    np.testing.assert_allclose(y, _scipy_response(num, den, u, t, delay_out=20), atol=1e-10)


def test_zoh_matches_cont2discrete():
    Ad, Bd = zoh(np.array(A), np.array(B), DT)
    sysd = signal.cont2discrete((np.array(A), np.array(B)[:, None], np.array(C)[None, :],
                                 [[0.0]]), DT, method="zoh")
    np.testing.assert_allclose(Ad, sysd[0], rtol=1e-13)
    np.testing.assert_allclose(Bd, sysd[1][:, 0], rtol=1e-12)


def test_bad_plants_rejected():
    with pytest.raises(ValueError, match="strictly proper"):
        LTIPlant.from_ss(A, B, C, D=1.0)
    with pytest.raises(ValueError, match="strictly proper"):
        LTIPlant.from_tf([1.0, 1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="B: must have 2 entries"):
        LTIPlant.from_ss(A, [1.0, 2.0, 3.0], C)
    with pytest.raises(ValueError, match="SISO"):
        LTIPlant.from_control(control.ss(np.eye(2) * -1, np.eye(2), np.eye(2), np.zeros((2, 2))))


def test_recent_cache_keeps_the_last_keys_and_is_safe_under_threads():
    import threading

    from tdeadrc.plants.lti import RecentCache

    c = RecentCache(3)
    for k in range(5):
        c.put(k, k * 10)
    assert [c.get(k) for k in range(5)] == [None, None, 20, 30, 40]
    c.put(2, 21)                     # an existing key is replaced, nothing dropped
    assert [c.get(k) for k in (2, 3, 4)] == [21, 30, 40]
    errors = []

    def hammer(base):
        try:
            for k in range(2000):
                c.put((base, k), k)
                c.get((base, k - 1))
        except Exception as e:       # a dict changed during iteration, say
            errors.append(e)

    threads = [threading.Thread(target=hammer, args=(b,)) for b in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == [] and len(c._items) == 3
