"""Delay lines: delays as whole numbers of steps (float noise tolerated, others refused or
rounded), ring buffers reading lagged samples with zeros before the start."""

import numpy as np
import pytest

from tdeadrc.blocks.delay import (
    DelayError,
    RoundedDelayWarning,
    delay_samples,
    new_ring,
    ring_read,
    ring_write,
)


def test_delay_samples_exact_and_float_noise():
    assert delay_samples(0.1, 0.001) == 100
    assert delay_samples(0.12, 0.001) == 120
    assert delay_samples(0.0, 0.001) == 0


def test_delay_not_multiple_rejected_or_rounded():
    with pytest.raises(DelayError, match=r"plant.output_delay = 0.1005"):
        delay_samples(0.1005, 0.001, "plant.output_delay")
    with pytest.warns(RoundedDelayWarning, match=r"x = 0.1005 s rounded to 10[01] steps"):
        assert delay_samples(0.1005, 0.001, "x", rounding="round") in (100, 101)
    with pytest.raises(DelayError, match="must be a finite number >= 0"):
        delay_samples(-0.1, 0.001, "x")
    with pytest.raises(DelayError):
        delay_samples(float("nan"), 0.001, "x")


def test_ring_buffer_reads_lagged_samples_and_zero_before_start():
    buf = new_ring(7)
    assert buf.shape[0] >= 10 and (buf.shape[0] & (buf.shape[0] - 1)) == 0
    for k in range(50):
        ring_write(buf, k, float(k))
        assert ring_read(buf, k, 0) == k
        assert ring_read(buf, k, 7) == (k - 7 if k >= 7 else 0.0)
