"""Transport delays on the fixed simulation grid.

A delay of ``tau`` seconds is ``n = tau / dt`` samples.  Every delay line in the loop
(plant input/output delay, the ESO's design delay, the predictor's delay, the TDE's
``L``) is an integer-sample ring buffer whose length is a power of two, so reading
``n`` samples back is a mask, not a modulo.  Samples before ``t = 0`` read as zero.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .._jit import jit
from ..errors import InputError

#: relative tolerance (in samples) below which ``tau/dt`` counts as an integer
SAMPLE_TOLERANCE = 1e-6


class DelayError(InputError):
    """A delay is negative or not representable on the simulation grid."""


class RoundedDelayWarning(UserWarning):
    """A delay was rounded to the nearest whole number of steps (``delay_rounding = "round"``).

    ``field`` is the configuration field rounded, so a display can report each field once
    (a batch rounds the same field once per parameter set).
    """

    def __init__(self, message: str, field: str = "delay") -> None:
        super().__init__(message)
        self.field = field

    def __reduce__(self):
        return type(self), (str(self), self.field)


def delay_samples(tau: float, dt: float, field: str = "delay", rounding: str = "reject",
                  step: str = "dt") -> int:
    """Convert a delay in seconds to a whole number of samples.

    Parameters
    ----------
    tau : float
        Delay in seconds, ``>= 0``.
    dt : float
        Simulation step in seconds, ``> 0``.
    field : str
        Name of the configuration field, used in error messages.
    rounding : {"reject", "round"}
        What to do when ``tau`` is not a multiple of ``dt``: refuse (default) or round to
        the nearest sample.
    step : str
        Name of the step in messages (``"dt"``, or the controller's sample time).

    Returns
    -------
    int
        ``round(tau / dt)``.

    Raises
    ------
    DelayError
        If ``tau`` is negative or non-finite, or not a multiple of ``dt`` and
        ``rounding == "reject"``.
    """
    if not math.isfinite(tau) or tau < 0.0:
        raise DelayError(f"{field} = {tau!r}: a delay must be a finite number >= 0 s")
    ratio = tau / dt
    n = int(round(ratio))
    if abs(ratio - n) > SAMPLE_TOLERANCE * max(1.0, abs(ratio)):
        if rounding == "reject":
            raise DelayError(
                f"{field} = {tau!r} s is not a whole number of steps of {step} = {dt!r} s "
                f"({ratio:.6g} steps); use a multiple of {step} or set "
                f"simulation.delay_rounding = \"round\" to round it to {n * dt!r} s")
        if rounding != "round":
            raise DelayError(f"delay_rounding = {rounding!r}: must be 'reject' or 'round'")
        warnings.warn(RoundedDelayWarning(f"{field} = {tau!r} s rounded to {n} steps = "
                                          f"{n * dt!r} s ({step} = {dt!r} s)", field),
                      stacklevel=2)
    return n


@jit
def new_ring(max_lag: int) -> np.ndarray:
    """A zeroed ring buffer for reads up to ``max_lag + 2`` samples back.

    Its length is the smallest power of two of at least ``max_lag + 3`` samples: the two
    extra let ``ÿ`` be read ``L`` back by a second difference.
    """
    size = 4
    while size < max_lag + 3:
        size *= 2
    return np.zeros(size)


@jit
def ring_write(buf: np.ndarray, k: int, value: float) -> None:
    """Store the sample of step ``k``."""
    buf[k & (buf.shape[0] - 1)] = value


@jit
def ring_read(buf: np.ndarray, k: int, lag: int) -> float:
    """Sample of step ``k - lag``; zero before the start of the run."""
    j = k - lag
    if j < 0:
        return 0.0
    return buf[j & (buf.shape[0] - 1)]
