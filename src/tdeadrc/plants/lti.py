"""Linear time-invariant SISO plants with transport delay, discretised exactly (ZOH).

A :class:`LTIPlant` is one realisation ``(A, B, C)`` with input and output delays.  It can
be built from a transfer function, from state-space matrices, or from a
``control.TransferFunction`` / ``control.StateSpace``.  The closed loop sees the plant as a
list of *segments* (:class:`PlantSegment`): each has its own discrete matrices and delays and
starts at a given step, so a parameter perturbation (realisation switch) or a change of
transport delay happens mid-run with the state vector carried over unchanged.

.. math::
    x[k+1] = A_d x[k] + B_d u_p[k - n_{in}] + E_d w[k],\\qquad
    y[k] = C x[k - n_{out}]

with :math:`A_d = e^{A\\,dt}`, :math:`B_d = \\int_0^{dt} e^{As}ds\\,B`, and ``E_d`` the same
integral for an input entering one chosen state equation directly (hysteresis placement
``"state"``).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from .._jit import jit
from ..blocks.linalg import affine_step_at, dot, dot_at, zoh


@dataclass(frozen=True)
class LTIPlant:
    """One continuous-time realisation of a strictly proper SISO plant.

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,)
    C : ndarray, shape (n,)
    input_delay, output_delay : float
        Transport delays in seconds (``y(t) = C x(t - output_delay)``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    input_delay: float = 0.0
    output_delay: float = 0.0

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    @classmethod
    def from_ss(cls, A, B, C, D=0.0, input_delay: float = 0.0,
                output_delay: float = 0.0, field_name: str = "plant") -> "LTIPlant":
        """Build from state-space matrices; ``D`` must be zero (strictly proper)."""
        arrays = []
        for name, v in (("A", A), ("B", B), ("C", C)):
            try:
                arrays.append(np.asarray(v, dtype=float))
            except (TypeError, ValueError):
                raise ValueError(f"{field_name}.{name}: must be "
                                 f"{'a square matrix' if name == 'A' else 'a vector'} of "
                                 "numbers") from None
        A = np.atleast_2d(arrays[0])
        B = arrays[1].reshape(-1)
        C = arrays[2].reshape(-1)
        n = A.shape[0]
        if A.ndim != 2 or n == 0:
            raise ValueError(f"{field_name}.A: must be a non-empty square matrix, got shape "
                             f"{A.shape}")
        if A.shape != (n, n):
            raise ValueError(f"{field_name}.A: must be square, got shape {A.shape}")
        if B.shape != (n,):
            raise ValueError(f"{field_name}.B: must have {n} entries (single input), got {B.size}")
        if C.shape != (n,):
            raise ValueError(f"{field_name}.C: must have {n} entries (single output), got {C.size}")
        Dv = np.asarray(D, dtype=float).reshape(-1)
        if Dv.size != 1:
            raise ValueError(f"{field_name}.D: must be a scalar (SISO), got {Dv.size} entries")
        if Dv[0] != 0.0:
            raise ValueError(f"{field_name}.D = {float(Dv[0])!r}: only strictly proper plants "
                             "(D = 0) are supported")
        for name, arr in (("A", A), ("B", B), ("C", C)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{field_name}.{name}: entries must be finite numbers")
        return cls(A, B, C, float(input_delay), float(output_delay))

    @classmethod
    def from_tf(cls, num, den, input_delay: float = 0.0, output_delay: float = 0.0,
                field_name: str = "plant") -> "LTIPlant":
        """Build from transfer-function coefficients (highest power first), controllable form."""
        num = np.atleast_1d(np.asarray(num, dtype=float))
        den = np.atleast_1d(np.asarray(den, dtype=float))
        if den.size < 2 or den[0] == 0.0:
            raise ValueError(f"{field_name}.den = {den.tolist()}: needs a non-zero leading "
                             "coefficient and order >= 1")
        num = np.trim_zeros(num, "f")
        if num.size == 0:
            raise ValueError(f"{field_name}.num: must not be all zero")
        if num.size >= den.size:
            raise ValueError(f"{field_name}: num {num.tolist()} / den {den.tolist()} is not "
                             "strictly proper (deg num must be < deg den)")
        from scipy import (
            signal,  # costs ~0.5 s at import; only transfer functions need it
        )

        A, B, C, D = signal.tf2ss(num, den)
        return cls.from_ss(A, B[:, 0], C[0], D[0, 0], input_delay, output_delay, field_name)

    @classmethod
    def from_control(cls, sys, input_delay: float = 0.0, output_delay: float = 0.0) -> "LTIPlant":
        """Build from a continuous-time ``control.TransferFunction`` or ``control.StateSpace``."""
        import control

        if getattr(sys, "dt", 0) not in (0, None):
            raise ValueError(f"plant: expected a continuous-time system, got dt = {sys.dt!r}")
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ValueError(f"plant: must be SISO, got {sys.ninputs} inputs and "
                             f"{sys.noutputs} outputs")
        ss = control.ss(sys)
        return cls.from_ss(np.asarray(ss.A), np.asarray(ss.B)[:, 0], np.asarray(ss.C)[0],
                           np.asarray(ss.D)[0, 0], input_delay, output_delay)

    def transfer_function(self):
        """The delay-free rational part as a ``control.TransferFunction``."""
        import control

        return control.tf(control.ss(self.A, self.B[:, None], self.C[None, :], 0.0))


@dataclass
class PlantSegment:
    """A plant realisation in force from step ``start`` on (discrete, ready for the loop)."""

    start: int
    Ad: np.ndarray
    Bd: np.ndarray
    Ed: np.ndarray
    C: np.ndarray
    n_in: int
    n_out: int
    params: dict | None = None   # nonlinear plants: the parameter values in force


@dataclass
class PlantSchedule:
    """Stacked segment tables in the layout the compiled loop reads."""

    start: np.ndarray   # int64 (S,)
    Ad: np.ndarray      # (S, n, n)
    Bd: np.ndarray      # (S, n)
    Ed: np.ndarray      # (S, n)
    C: np.ndarray       # (S, n)
    n_in: np.ndarray    # int64 (S,)
    n_out: np.ndarray   # int64 (S,)
    segments: list = field(default_factory=list)

    @classmethod
    def stack(cls, segments: list[PlantSegment]) -> "PlantSchedule":
        return cls(
            start=np.array([s.start for s in segments], dtype=np.int64),
            Ad=np.ascontiguousarray(np.stack([s.Ad for s in segments])),
            Bd=np.ascontiguousarray(np.stack([s.Bd for s in segments])),
            Ed=np.ascontiguousarray(np.stack([s.Ed for s in segments])),
            C=np.ascontiguousarray(np.stack([s.C for s in segments])),
            n_in=np.array([s.n_in for s in segments], dtype=np.int64),
            n_out=np.array([s.n_out for s in segments], dtype=np.int64),
            segments=segments,
        )


class RecentCache:
    """The values of the last ``size`` keys put (the oldest dropped first), safe to share
    between threads (the threads of a Dask worker compile runs side by side).

    For results that are a function of their key alone, so that reusing one changes no
    number: the callers hand out copies, since a run may change its arrays in place.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: dict = {}
        self._lock = threading.Lock()

    def get(self, key):
        with self._lock:
            return self._items.get(key)

    def put(self, key, value) -> None:
        with self._lock:
            if key not in self._items and len(self._items) >= self.size:
                self._items.pop(next(iter(self._items)))
            self._items[key] = value


# ZOH matrices of recent (A, B, dt, state) inputs.  A batch or sweep compiles the same
# realisations for every parameter set (a sweep of the delay, of a disturbance or of a gain
# does not change them), and the matrix exponentials were most of a compile.
_ZOH_CACHE = RecentCache(64)


def _segment_zoh(A: np.ndarray, B: np.ndarray, dt: float, state_index: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A = np.ascontiguousarray(A, dtype=float)
    B = np.ascontiguousarray(B, dtype=float)
    key = (A.shape, A.tobytes(), B.shape, B.tobytes(), float(dt), int(state_index))
    hit = _ZOH_CACHE.get(key)
    if hit is None:
        Ad, Bd = zoh(A, B, dt)
        e = np.zeros(A.shape[0])
        if 0 <= state_index < A.shape[0]:
            e[state_index] = 1.0
        _, Ed = zoh(A, e, dt)
        hit = (Ad, Bd, Ed)
        _ZOH_CACHE.put(key, hit)
    return hit[0].copy(), hit[1].copy(), hit[2].copy()


def discretize_segment(plant: LTIPlant, start: int, dt: float, n_in: int, n_out: int,
                       state_index: int) -> PlantSegment:
    """ZOH matrices of ``plant`` plus the input column for a disturbance on one state."""
    Ad, Bd, Ed = _segment_zoh(plant.A, plant.B, dt, state_index)
    return PlantSegment(start, Ad, Bd, Ed, np.ascontiguousarray(plant.C, dtype=float), n_in, n_out)


@jit
def plant_step(Ad: np.ndarray, Bd: np.ndarray, Ed: np.ndarray, seg: int, x: np.ndarray,
               u: float, w_state: float, out: np.ndarray) -> None:
    """``out = Ad[seg] x + Bd[seg] u + Ed[seg] w_state``: one ZOH step of segment ``seg``."""
    affine_step_at(Ad, Bd, Ed, seg, x, u, w_state, out)


def lti_output(C: np.ndarray, P: np.ndarray, seg: int, x: np.ndarray, t: float,
               u: float) -> float:
    """Undelayed output ``C[seg] x`` (template spliced into the closed loop)."""
    return dot_at(C, seg, x)


def lti_advance(Ad: np.ndarray, Bd: np.ndarray, Ed: np.ndarray, P: np.ndarray, seg: int,
                x: np.ndarray, u: float, w_state: float, out: np.ndarray, t: float, dt: float,
                work: np.ndarray) -> bool:
    """One exact ZOH step into ``out`` (template spliced into the closed loop).

    Has the signature of the nonlinear plants' integrator step; ``P``, ``t``, ``dt`` and
    ``work`` are not needed here.  Returns True: a finite linear step stays finite as long
    as its input is (the loop checks the input).
    """
    plant_step(Ad, Bd, Ed, seg, x, u, w_state, out)
    return True


@jit
def _open_loop(Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, u: np.ndarray, n_in: int,
               n_out: int, y: np.ndarray) -> None:
    n = Ad.shape[0]
    x = np.zeros(n)
    xn = np.zeros(n)
    A3 = Ad.reshape((1, n, n))
    B2 = Bd.reshape((1, n))
    zero = np.zeros((1, n))
    N = u.shape[0]
    for k in range(N):
        y[k] = dot(C, x)
        uk = u[k - n_in] if k - n_in >= 0 else 0.0
        plant_step(A3, B2, zero, 0, x, uk, 0.0, xn)
        x[:] = xn
    # output delay: shift the undelayed output n_out samples later
    for k in range(N - 1, -1, -1):
        y[k] = y[k - n_out] if k - n_out >= 0 else 0.0


def simulate_open_loop(plant: LTIPlant, u: np.ndarray, dt: float) -> np.ndarray:
    """Open-loop response of ``plant`` to input samples ``u`` (held for one step each).

    Uses the same compiled ZOH step as the closed loop.  Returns ``y[k] = y(k dt)``.
    """
    from ..blocks.delay import delay_samples

    n_in = delay_samples(plant.input_delay, dt, "plant.input_delay")
    n_out = delay_samples(plant.output_delay, dt, "plant.output_delay")
    Ad, Bd = zoh(plant.A, plant.B, dt)
    u = np.ascontiguousarray(u, dtype=float)
    y = np.empty_like(u)
    _open_loop(Ad, Bd, np.ascontiguousarray(plant.C), u, n_in, n_out, y)
    return y
