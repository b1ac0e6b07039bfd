"""Validated configuration of a simulation scenario (pydantic v2).

A :class:`Scenario` is the whole experiment: simulation grid, reference, plant (with its
realisation switches and delay schedule), hysteresis, disturbances, metric definitions and
one or more :class:`Controller` entries.  Every interpretation choice of the paper is a
named option here; the paper's *values* (plant, gains, delays) are not defaults, they are
written out in the shipped ``paper-*`` files.

Defaults are neutral or derived from what a user knows about the plant (see the user guide,
"TDE-ADRC on your plant"): the plant has no default realisation and no delay; ``eso.b0``
is required; the controller and observer bandwidths ``nlsef.omega_c`` and ``eso.omega_o``
(default ``5 ωc``) set every gain of the linear and of the nonlinear blocks, whose linear
zones then equal the linear (bandwidth) design; the ESO's design delay defaults to the
plant's delay (all derived in :mod:`tdeadrc.scenario.derive`).  A value given explicitly
always wins over a derived one; a block or key the chosen structure does not use is an
error naming the key.  Unknown keys and impossible values are refused;
:func:`~tdeadrc.scenario.errors.format_errors` turns pydantic's report into one line per problem that names the
key, the value and the rule (helpers in :mod:`tdeadrc.scenario.rules`).

Plants are LTI (state space or transfer function) or nonlinear (``kind =
"nonlinear"``: text expressions or Python functions).

The module is long because it is the whole schema, one model per table of a scenario file
(every block of every structure: ADRC family, PID, Smith predictor; every reference
profile), kept in one place so that it reads as the reference of every field.  What is not
schema lives beside it: error reports in :mod:`tdeadrc.scenario.errors`, shared rules in
:mod:`tdeadrc.scenario.rules`, derived defaults in :mod:`tdeadrc.scenario.derive`.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from ..output.files import name_rule
from .errors import ConfigError, format_errors
from .rules import (
    NOT_NUMBERS,
    NUMERIC_FIELDS,
    inv_square,
    key_part,
    numeric_fields,
    plain_numbers,
    refuse_non_number,
    rule,
)

#: the four controllers of the paper, linear ADRC (with and without TDE), and the
#: baselines: PID, Smith predictor with PID primary, filtered Smith predictor
STRUCTURES = ("ADRC-DI", "PESO-ADRC", "TDE-ADRC", "TDE-PESO-ADRC", "LADRC", "TDE-LADRC",
              "PID", "SP-PID", "FSP-PID")
Structure = Literal["ADRC-DI", "PESO-ADRC", "TDE-ADRC", "TDE-PESO-ADRC", "LADRC", "TDE-LADRC",
                    "PID", "SP-PID", "FSP-PID"]
#: the structures whose controller is a PID (alone or inside a Smith predictor)
PID_STRUCTURES = ("PID", "SP-PID", "FSP-PID")
#: the structures whose NLSEF and ESO default to the nonlinear ones
ADRC_NONLINEAR = ("ADRC-DI", "PESO-ADRC", "TDE-ADRC", "TDE-PESO-ADRC")

#: most steps a run may have (``t_final / dt``)
MAX_STEPS = 5e7


class _Model(BaseModel):
    # validate_assignment: a model changed in place (``scn.simulation.dt = -1``) is checked
    # like a file; creating models (files, batches, copies) costs the same as before
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              validate_assignment=True)

    @model_validator(mode="before")
    @classmethod
    def _strict_numbers(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        spec = NUMERIC_FIELDS.get(cls)
        if spec is None:
            spec = numeric_fields(cls)
        fields, scalar_keys, container_keys = spec
        get = data.get
        # the common case (numbers, or nothing) is decided without the annotations: this
        # runs for every model of every scenario a batch validates
        bad = NOT_NUMBERS
        for key in scalar_keys:
            if type(get(key)) in bad:
                refuse_non_number(key, fields[key], get(key))
        for key in container_keys:
            v = get(key)
            if v is not None and not plain_numbers(v):
                refuse_non_number(key, fields[key], v)
        return data

    def __setattr__(self, name: str, value: Any) -> None:
        try:
            super().__setattr__(name, value)
        except ValidationError as e:
            raise ConfigError(format_errors(e, f"(setting {type(self).__name__}.{name})")
                              ) from None


def _not_for(kind_field: str, kinds: tuple[str, ...], what: str):
    """A field validator refusing a value when ``kind_field`` is one of ``kinds``."""

    def check(cls, v: Any, info: ValidationInfo) -> Any:
        kind = info.data.get(kind_field)
        if v is not None and kind in kinds:
            raise ValueError(f"{info.field_name} is not used by {what} {kind_field} = "
                             f"{kind!r}; remove it (or choose another {kind_field})")
        return v

    return check


class Simulation(_Model):
    """Fixed-step grid and run control."""

    dt: PositiveFloat = Field(0.001, description="step [s]")
    t_final: PositiveFloat = Field(20.0, description="run length [s]")
    divergence_factor: PositiveFloat = Field(
        100.0, description="|y| above this many times the output scale (the larger of "
                           "|reference amplitude| and the peak output disturbance) stops "
                           "the run as diverged")
    divergence_bound: PositiveFloat | None = Field(
        None, description="absolute bound on |y| instead of the relative one, e.g. 1e3")
    delay_rounding: Literal["reject", "round"] = Field(
        "reject", description="what to do with a delay that is not a multiple of dt")

    @model_validator(mode="after")
    def _grid(self) -> "Simulation":
        if self.t_final < self.dt:
            raise ValueError(f"t_final = {self.t_final} must be at least dt = {self.dt}")
        if self.t_final / self.dt > MAX_STEPS:
            raise ValueError(f"t_final/dt = {self.t_final / self.dt:.3g} steps is more than "
                             "the 5e7 allowed")
        return self


class Signal(_Model):
    """A time-only signal (see :func:`tdeadrc.blocks.disturbance.signal_samples`)."""

    kind: Literal["step", "square", "sine", "noise"] = Field(
        description=("step, square (±amplitude, period), sine (amplitude, frequency, phase) or "
                     "seeded Gaussian noise (std, seed)"))
    amplitude: float = Field(
        1.0, description="step height, square or sine amplitude [signal unit]")
    t_start: NonNegativeFloat = Field(
        0.0, description="start time [s]; 0 before")
    t_end: PositiveFloat | None = Field(
        None, description="end time [s]; 0 after; default: the end of the run")
    period: PositiveFloat = Field(
        1.0, description="square wave period [s]")
    frequency: PositiveFloat = Field(
        1.0, description="sine frequency [Hz]")
    phase: float = Field(
        0.0, description="sine phase [rad]")
    offset: float = Field(
        0.0, description="constant added while the signal is on [signal unit]")
    std: NonNegativeFloat = Field(
        1.0, description="noise standard deviation [signal unit]")
    seed: NonNegativeInt = Field(
        0, description="noise seed (the same seed gives the same samples)")

    @model_validator(mode="after")
    def _interval(self) -> "Signal":
        if self.t_end is not None and not self.t_end > self.t_start:
            raise rule("t_end", self.t_end, f"must be after t_start = {self.t_start}")
        return self


#: reference kinds (see :mod:`tdeadrc.blocks.reference`)
REFERENCE_KINDS = ("step", "steps", "ramp", "trapezoid", "s-curve", "sine", "table")
#: keys each reference kind reads (besides kind and derivatives)
_REFERENCE_KEYS = {
    "step": ("amplitude", "t_start"),
    "steps": ("levels",),
    "ramp": ("slope", "t_start", "t_end", "target"),
    "trapezoid": ("target", "v_max", "a_max", "t_start"),
    "s-curve": ("target", "v_max", "a_max", "j_max", "t_start"),
    "sine": ("amplitude", "frequency", "offset", "phase", "t_start"),
    "table": ("file", "table"),
}
#: keys that must be given for each kind
_REFERENCE_REQUIRED = {"steps": ("levels",), "ramp": ("slope",),
                       "trapezoid": ("target", "v_max", "a_max"),
                       "s-curve": ("target", "v_max", "a_max", "j_max"),
                       "sine": ("frequency",)}


class Reference(_Model):
    """Reference input ``r(t)`` (see :mod:`tdeadrc.blocks.reference` for the profiles).

    ``kind = "step"`` (the default) is ``amplitude`` from ``t_start`` on.  The other kinds:
    ``steps`` (``levels = [[t, value], ...]``), ``ramp`` (``slope`` [unit/s] from
    ``t_start``, held from ``t_end`` or once it reaches ``target``), ``trapezoid`` and
    ``s-curve`` (a move from 0 to ``target`` with ``v_max`` [unit/s], ``a_max``
    [unit/s²] and, for the S-curve, ``j_max`` [unit/s³]), ``sine`` (``amplitude``,
    ``frequency`` [Hz], ``offset``, ``phase`` [rad]) and ``table`` (``(t, r)`` rows
    inline as ``table = [[t, r], ...]`` or from a CSV ``file`` with two columns, relative
    to the scenario file; linear interpolation, held outside).  A key the kind does not
    read is an error naming it.

    ``derivatives = "td"`` (default) feeds the controller the tracking differentiator's
    ``v1, v2`` (or ``r, 0`` without one); ``"profile"`` feeds it the profile's own ``r``
    and ``dr/dt``, and adds ``d²r/dt²`` (``dr/dt`` for a first-order ADRC) to ``u0`` as
    acceleration feedforward (ADRC family; the PID family uses ``r`` only).
    """

    kind: Literal["step", "steps", "ramp", "trapezoid", "s-curve", "sine", "table"] = Field(
        "step", description="profile of r(t), see the table above")
    amplitude: float = Field(
        1.0, description="step height or sine amplitude [unit]")
    t_start: NonNegativeFloat = Field(
        0.0, description="start of the step, ramp, move or sine [s]")
    levels: list[tuple[NonNegativeFloat, float]] | None = Field(
        None,
        description=("steps: [[t, value], ...] with strictly increasing t [s]; 0 before the first"))
    slope: float | None = Field(
        None, description="ramp slope [unit/s]")
    t_end: PositiveFloat | None = Field(
        None, description="ramp: time it stops and is held [s]")
    target: float | None = Field(
        None, description="ramp, trapezoid, s-curve: final value [unit]")
    v_max: PositiveFloat | None = Field(
        None, description="trapezoid, s-curve: largest |dr/dt| [unit/s]")
    a_max: PositiveFloat | None = Field(
        None, description="trapezoid, s-curve: largest |d²r/dt²| [unit/s²]")
    j_max: PositiveFloat | None = Field(
        None, description="s-curve: largest |d³r/dt³| [unit/s³]")
    frequency: PositiveFloat | None = Field(
        None, description="sine frequency [Hz]")
    offset: float = Field(
        0.0, description="sine offset [unit]")
    phase: float = Field(
        0.0, description="sine phase [rad]")
    file: str | None = Field(
        None,
        description=("table: CSV with columns t, r (optional header), relative to the scenario "
                     "file"))
    table: list[tuple[float, float]] | None = Field(
        None,
        description=("table: inline [[t, r], ...] rows [s, unit]; linear interpolation, held "
                     "outside"))
    derivatives: Literal["td", "profile"] = Field(
        "td",
        description=("td: the TD's v1, v2 (or r, 0) feed the controller; profile: r, dr/dt and "
                     "d²r/dt² feedforward"))
    _rows: Any = PrivateAttr(None)

    @model_validator(mode="after")
    def _profile(self) -> "Reference":
        k = self.kind
        used = _REFERENCE_KEYS[k]
        for name in self.model_fields_set - {"kind", "derivatives"}:
            # a dumped scenario carries every key at its default: only a value counts
            if name not in used and getattr(self, name) != type(self).model_fields[name].default:
                raise ValueError(f"{name} is not used by kind = {k!r} (it reads "
                                 f"{', '.join(used)}); remove it")
        for name in _REFERENCE_REQUIRED.get(k, ()):
            if getattr(self, name) is None:
                raise ValueError(f"kind = {k!r} needs {name}")
        if k in ("step", "sine") and self.amplitude == 0.0:
            raise ValueError(f"amplitude = 0: a {k} reference needs a non-zero amplitude")
        if k == "steps":
            _increasing("levels", [t for t, _ in self.levels])
            if all(v == 0.0 for _, v in self.levels):
                raise ValueError("levels: every level is 0; the reference must leave 0")
        if k == "ramp":
            if self.slope == 0.0:
                raise ValueError("slope = 0: a ramp needs a non-zero slope")
            if self.t_end is not None and self.target is not None:
                raise ValueError("give the ramp's end as t_end or as target, not both")
            if self.t_end is not None and not self.t_end > self.t_start:
                raise ValueError(f"t_end = {self.t_end} must be after t_start = "
                                 f"{self.t_start}")
            if self.target is not None and not self.target / self.slope > 0.0:
                raise ValueError(f"target = {self.target}: a ramp of slope {self.slope} "
                                 "never reaches it (zero or of the other sign)")
        if k in ("trapezoid", "s-curve") and self.target == 0.0:
            raise ValueError("target = 0: a move needs a non-zero target")
        if k in ("trapezoid", "s-curve"):
            self._check_move_timing()
        if k == "table":
            if (self.file is None) == (self.table is None):
                raise ValueError("kind = 'table' needs either file (a CSV path) or table "
                                 "(inline [[t, r], ...]), not both")
            rows = _csv_rows(self.file) if self.file is not None else self.table
            if len(rows) < 1:
                raise ValueError("table: no rows")
            _increasing("file" if self.file is not None else "table", [t for t, _ in rows])
            if all(v == 0.0 for _, v in rows):
                raise ValueError("table: every r is 0; the reference must leave 0")
            self._rows = [(float(t), float(v)) for t, v in rows]
        return self

    def _check_move_timing(self) -> None:
        """A move whose limits are so far apart that its segment times overflow or vanish
        (``j_max = 1e-300``) is refused naming the limit, not left to an OverflowError."""
        from ..blocks.reference import motion_segments

        jerk = self.j_max if self.kind == "s-curve" else None
        names = ["target", "v_max", "a_max"] + (["j_max"] if jerk is not None else [])
        given = ", ".join(f"{n} = {getattr(self, n)!r}" for n in names)
        try:
            segs = motion_segments(self.target, self.v_max, self.a_max, jerk)
            ok = all(math.isfinite(d) and math.isfinite(c) for d, c in segs)
            total = sum(d for d, _ in segs)
        except (OverflowError, ZeroDivisionError, ValueError):
            ok, total = False, math.nan
        if not ok or not math.isfinite(total):
            # the limit furthest from the others is the one to change
            culprit = "j_max" if jerk is not None and not (1e-100 < jerk < 1e100) else \
                next((n for n in names if not 1e-100 < abs(getattr(self, n)) < 1e100),
                     names[-1])
            raise ValueError(f"{culprit} = {getattr(self, culprit)!r}: the move's segment "
                             f"times overflow a float ({given}); keep the limits within "
                             "a few hundred orders of magnitude of each other")

    @property
    def rows(self) -> list[tuple[float, float]] | None:
        """The ``(t, r)`` rows of a table reference (read from ``file`` when given)."""
        return self._rows

    def stop_time(self) -> float:
        """Instant [s] after which the reference stays constant (``inf`` if never)."""
        k = self.kind
        if k == "step":
            return self.t_start
        if k == "steps":
            return self.levels[-1][0]
        if k == "ramp":
            if self.t_end is not None:
                return self.t_end
            if self.target is not None:
                return self.t_start + self.target / self.slope
            return math.inf
        if k in ("trapezoid", "s-curve"):
            from ..blocks.reference import motion_duration

            return self.t_start + motion_duration(self.target, self.v_max, self.a_max,
                                                  self.j_max if k == "s-curve" else None)
        if k == "table":
            return self._rows[-1][0]
        return math.inf

    def params(self) -> dict[str, Any]:
        """Keyword arguments of this kind's profile in :mod:`tdeadrc.blocks.reference`."""
        k = self.kind
        if k == "step":
            return {"amplitude": self.amplitude, "t_start": self.t_start}
        if k == "steps":
            return {"times": [t for t, _ in self.levels], "values": [v for _, v in self.levels]}
        if k == "ramp":
            return {"slope": self.slope, "t_start": self.t_start, "t_stop": self.stop_time()}
        if k in ("trapezoid", "s-curve"):
            return {"target": self.target, "v_max": self.v_max, "a_max": self.a_max,
                    "t_start": self.t_start, "j_max": self.j_max if k == "s-curve" else None}
        if k == "sine":
            return {"amplitude": self.amplitude, "frequency": self.frequency,
                    "offset": self.offset, "phase": self.phase, "t_start": self.t_start}
        return {"times": [t for t, _ in self._rows], "values": [v for _, v in self._rows]}

    def samples(self, t):
        """``(r, dr/dt, d²r/dt²)`` on the grid ``t`` [s] (:mod:`tdeadrc.blocks.reference`)."""
        from ..blocks.reference import reference_samples

        return reference_samples(self.kind, t, self.params())

    @property
    def single_move(self) -> bool:
        """A single rest-to-rest change from 0 to a constant final value (step, trapezoid,
        S-curve, ramp with an end): rise time, settling time and overshoot apply."""
        return self.kind in ("step", "trapezoid", "s-curve") or (
            self.kind == "ramp" and math.isfinite(self.stop_time()))

    def final_value(self, t_final: float) -> float:
        """``r(t_final)``: the level the step metrics and the steady-state error refer to."""
        import numpy as np

        return float(self.samples(np.array([float(t_final)]))[0][0])

    def scale(self, t_final: float, dt: float) -> float:
        """``max |r|`` over the run (``|amplitude|`` for a step; ``|offset| + |amplitude|``
        for a sine, the largest ``|r_i|`` of a table): the output scale of the divergence
        bound, the status thresholds and the derived defaults.  ``dt`` is not used (the
        scale is in closed form) but kept for callers that pass the grid."""
        k = self.kind
        if k == "step":
            return abs(self.amplitude)
        # closed forms (bounds where the peak falls between samples): no grid needed
        if k == "steps":
            return max(abs(v) for _, v in self.levels)
        if k == "ramp":
            return abs(self.slope) * max(min(self.stop_time(), t_final) - self.t_start, 0.0)
        if k in ("trapezoid", "s-curve"):
            return abs(self.target)
        if k == "sine":
            return abs(self.offset) + abs(self.amplitude)
        return max(abs(v) for _, v in self._rows)

    def level(self, t_final: float, dt: float) -> float:
        """Signed characteristic level: the step ``amplitude``, else the final value, or
        (when that is 0) the signed peak of ``r``: where a nonlinear plant is linearised."""
        if self.kind == "step":
            return self.amplitude
        f = self.final_value(t_final)
        return f if f != 0.0 else self.scale(t_final, dt)


def _reference_times(ref: Reference, t_final: float) -> None:
    """The reference's instants must fall inside the run (one-line errors)."""
    eps = 1e-12
    if ref.t_start > t_final + eps and "t_start" in _REFERENCE_KEYS[ref.kind]:
        raise ValueError(f"reference.t_start = {ref.t_start} is after t_final = {t_final}")
    if ref.kind == "steps":
        for i, (t, _) in enumerate(ref.levels):
            if t > t_final + eps:
                raise ValueError(f"reference.levels[{i}]: t = {t} is after t_final = "
                                 f"{t_final}")
    if ref.kind == "ramp" and ref.t_end is not None and ref.t_end > t_final + eps:
        raise ValueError(f"reference.t_end = {ref.t_end} is after t_final = {t_final}")
    if ref.kind in ("trapezoid", "s-curve") and ref.stop_time() > t_final + eps:
        raise ValueError(f"reference: the {ref.kind} move ends at t = {ref.stop_time():.6g} s, "
                         f"after t_final = {t_final}; lengthen the run or speed up the move")
    if ref.kind == "table" and ref.rows[0][0] > t_final + eps:
        raise ValueError(f"reference.table: the first time {ref.rows[0][0]} is after "
                         f"t_final = {t_final}")


def _increasing(key: str, times: list[float]) -> None:
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise ValueError(f"{key}: times must increase strictly; row {i} has t = "
                             f"{times[i]} after t = {times[i - 1]}")


#: a reference table file larger than this is refused before it is read [B]
CSV_MAX_BYTES = 64 * 2**20
#: longest line of a reference table [characters]
CSV_MAX_LINE = 4096


def _number(cell: str) -> float | None:
    try:
        return float(cell)
    except ValueError:
        return None


def _csv_rows(path: str) -> list[tuple[float, float]]:
    """``(t, r)`` rows of a two-column CSV, with an optional header line.

    A UTF-8 byte-order mark is skipped.  The first line is a header only if none of its
    cells reads as a number (``t,r``); a first line with a number in it is data, so a
    typo there is an error, not a dropped row.  The file's size (:data:`CSV_MAX_BYTES`)
    is checked before it is read and each line's length (:data:`CSV_MAX_LINE`) as it is
    read, so ``/dev/zero`` or a file without newlines is refused at once.  Errors name
    the file, the line and the column, never the file's content (the path may be
    anything the user can name).
    """
    import csv
    import io
    import os
    import stat

    def bad(msg: str) -> ValueError:
        return ValueError(f"file = {path!r}: {msg}")

    try:
        # stat first: opening a FIFO would block, reading a device would never end
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise bad("not a regular file")
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            if st.st_size > CSV_MAX_BYTES:
                raise bad(f"{st.st_size} bytes, more than the {CSV_MAX_BYTES} a reference "
                          "table may have")
            lines = []
            while True:
                raw = f.readline(CSV_MAX_LINE + 2)
                if not raw:
                    break
                if len(raw.rstrip(b"\r\n")) > CSV_MAX_LINE:
                    raise bad(f"line {len(lines) + 1}: longer than {CSV_MAX_LINE} "
                              "characters")
                lines.append(raw)
                if sum(map(len, lines)) > CSV_MAX_BYTES:    # grew while being read
                    raise bad(f"more than {CSV_MAX_BYTES} bytes")
    except OSError as e:
        raise bad(f"cannot be read ({e.strerror or e})") from None
    data = b"".join(lines)
    nul, newline = b"\0", b"\n"
    if nul in data:
        line = data[:data.index(nul)].count(newline) + 1
        raise bad(f"line {line}: a NUL byte (not a text file)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(newline) + 1
        raise bad(f"line {line}: not UTF-8 text") from None
    rows: list[tuple[float, float]] = []
    first = True
    for i, row in enumerate(csv.reader(io.StringIO(text, newline="")), 1):
        if not row or not any(c.strip() for c in row):
            continue
        vals = [_number(c) for c in row]
        if first and all(v is None for v in vals):
            first = False
            continue   # a header: no cell is a number
        first = False
        for j, v in enumerate(vals):
            if v is None:
                raise bad(f"line {i}, column {j + 1}: not a number")
            if not math.isfinite(v):
                raise bad(f"line {i}, column {j + 1}: not a finite number")
        if len(row) != 2:
            raise bad(f"line {i}: {len(row)} columns; expected two numbers t, r")
        rows.append((vals[0], vals[1]))
    if not rows:
        raise bad("no (t, r) rows")
    return rows


class PlantModel(_Model):
    """A realisation given either as state space (A, B, C[, D]) or transfer function.

    ``D`` belongs to the state-space form only (and must be 0: plants are strictly
    proper); it is 0 when not given.
    """

    A: list[list[float]] | None = Field(
        None, description="state matrix (n × n) of x' = A x + B u")
    B: list[float] | None = Field(
        None, description="input vector (n)")
    C: list[float] | None = Field(
        None, description="output vector (n) of y = C x")
    num: list[float] | None = Field(
        None, description="transfer function numerator, descending powers of s")
    den: list[float] | None = Field(
        None, description="transfer function denominator, descending powers of s")
    D: float | None = Field(
        None, description="feedthrough of the state-space form; must be 0 (strictly proper)")

    @field_validator("D")
    @classmethod
    def _d_state_space_only(cls, v: float | None, info: ValidationInfo) -> float | None:
        if v is not None and (info.data.get("num") is not None
                              or info.data.get("den") is not None):
            raise ValueError("D belongs to a state-space model (A, B, C, D) and is not used "
                             "with num/den; remove it")
        if v is None and info.data.get("A") is not None:
            return 0.0
        return v

    @model_validator(mode="after")
    def _one_form(self) -> "PlantModel":
        n_ss = (self.A is not None) + (self.B is not None) + (self.C is not None)
        n_tf = (self.num is not None) + (self.den is not None)
        if n_ss and n_tf:
            raise ValueError("give the model either as A, B, C or as num, den, not both")
        if 0 < n_ss < 3:
            raise ValueError("a state-space model needs all of A, B and C")
        if n_tf == 1:
            raise ValueError("a transfer-function model needs both num and den")
        if not n_ss and not n_tf:
            raise ValueError("a model needs A, B, C or num, den")
        if self.D not in (None, 0.0):
            raise rule("D", self.D, "must be 0: only strictly proper plants (no direct "
                                     "feedthrough) are supported")
        if n_ss:
            self._check_ss()
        else:
            self._check_tf()
        return self

    def _check_ss(self) -> None:
        n = len(self.A)
        if n == 0:
            raise rule("A", self.A, "must have at least one row (a plant of order >= 1)")
        for i, row in enumerate(self.A):
            if len(row) != n:
                raise rule("A", self.A, f"must be square ({n} rows of {n} numbers); row {i} "
                                         f"has {len(row)}")
        for name in ("B", "C"):
            v = getattr(self, name)
            if len(v) != n:
                raise rule(name, v, f"must have {n} entries, one per state of A ({n}x{n}), "
                                     f"not {len(v)}")

    def _check_tf(self) -> None:
        num, den = self.num, self.den
        if len(den) < 2:
            raise rule("den", den, "needs at least two coefficients (a plant of order >= 1), "
                                    "highest power first")
        if den[0] == 0.0:
            raise rule("den", den, "the leading coefficient (highest power) must not be 0")
        trimmed = list(num)
        while trimmed and trimmed[0] == 0.0:
            trimmed.pop(0)
        if not trimmed:
            raise rule("num", num, "must have a non-zero coefficient")
        if len(trimmed) >= len(den):
            raise rule("num", num, f"degree {len(trimmed) - 1} must be below the degree "
                                    f"{len(den) - 1} of den (strictly proper: no direct "
                                    "feedthrough)")
        # the state-space form divides by den[0]: refuse coefficients it cannot represent
        for name, v in (("num", num), ("den", den)):
            if not all(math.isfinite(x / den[0]) for x in v):
                raise rule(name, v, f"dividing by the leading coefficient of den "
                                     f"({den[0]!r}) overflows; rescale num and den")

    def lti(self, input_delay: float = 0.0, output_delay: float = 0.0, field: str = "plant"):
        """The realisation as a :class:`tdeadrc.plants.lti.LTIPlant`."""
        from ..plants.lti import LTIPlant

        if self.A is not None:
            return LTIPlant.from_ss(self.A, self.B, self.C, self.D or 0.0, input_delay,
                                    output_delay, field)
        return LTIPlant.from_tf(self.num, self.den, input_delay, output_delay, field)


class Switch(PlantModel):
    """A realisation that takes over at time ``t``; the state vector is kept.

    For a nonlinear plant a switch gives new parameter values instead (``params``, a
    subset of the plant's parameters; the others keep their values in force).
    """

    t: NonNegativeFloat = Field(
        description=("time the new realisation takes over [s]; the state is kept"))
    params: dict[str, float] | None = Field(
        None, description="nonlinear plant: new values of some parameters from t on")

    @model_validator(mode="after")
    def _one_form(self) -> "Switch":
        if self.params is not None:
            if any(v is not None for v in (self.A, self.B, self.C, self.num, self.den)):
                raise ValueError("give a nonlinear plant's switch as params only, without a "
                                 "model (A, B, C or num, den)")
            return self
        return PlantModel._one_form(self)


class DelayChange(_Model):
    """New plant delays from time ``t`` on, absolute [s] or as a multiple of the base delay."""

    t: NonNegativeFloat = Field(description="time the new delays take effect [s]")
    output_delay: NonNegativeFloat | None = Field(
        None, description="new output delay [s]")
    output_delay_scale: NonNegativeFloat | None = Field(
        None, description="new output delay as a multiple of the plant's output_delay")
    input_delay: NonNegativeFloat | None = Field(
        None, description="new input delay [s]")
    input_delay_scale: NonNegativeFloat | None = Field(
        None, description="new input delay as a multiple of the plant's input_delay")

    @model_validator(mode="after")
    def _pairs(self) -> "DelayChange":
        for side in ("output", "input"):
            if (getattr(self, f"{side}_delay") is not None
                    and getattr(self, f"{side}_delay_scale") is not None):
                raise ValueError(f"give {side}_delay or {side}_delay_scale, not both")
        if all(getattr(self, f) is None for f in ("output_delay", "output_delay_scale",
                                                  "input_delay", "input_delay_scale")):
            raise ValueError("a delay change needs output_delay[_scale] or input_delay[_scale]")
        return self


_NONLINEAR_KEYS = ("states", "x0", "params", "f", "y", "python")


class Plant(PlantModel):
    """The controlled plant: a realisation (required, no default) and its delays [s].

    ``kind = "nonlinear"``: ``dx/dt = f(t, x, u, p)``, ``y = h(t, x, u, p)`` with named
    ``states``, initial state ``x0`` (default zeros), parameters ``params`` and one text
    expression per state in ``f`` and the output expression ``y`` (grammar:
    :mod:`tdeadrc.plants.expressions`), integrated by ``substeps`` RK4 steps per simulation
    step under a zero-order hold of the input.  An LTI plant takes ``x0`` too: the initial
    state of its realisation (``A, B, C`` as given; for ``num, den`` the realisation of
    :meth:`tdeadrc.plants.lti.LTIPlant.from_tf`), default zeros.  ``python`` holds a
    :class:`tdeadrc.plants.nonlinear.NonlinearPlant` built from Python functions instead of
    ``f``/``y`` (set by :meth:`Scenario.with_plant`).
    """

    kind: Literal["lti", "nonlinear"] = Field(
        "lti",
        description=("lti (A, B, C or num, den) or nonlinear (text expressions or Python "
                     "functions)"))
    input_delay: NonNegativeFloat = Field(0.0, description="transport delay at the input [s]")
    output_delay: NonNegativeFloat = Field(0.0, description="transport delay at the output [s]")
    switches: list[Switch] = Field(
        [], description="realisations (or parameter values) taking over mid-run, state kept")
    delay_schedule: list[DelayChange] = Field(
        [], description="piecewise-constant delays from given times")
    states: list[str] | None = Field(
        None, description="nonlinear: names of the states")
    x0: list[float] | None = Field(
        None, description="initial state; default zeros")
    params: dict[str, float] = Field(
        {}, description="nonlinear: named parameters used in f and y")
    f: list[str] | None = Field(
        None,
        description=("nonlinear: one expression of dx/dt per state, in t, the states, u and the "
                     "parameters"))
    y: str | None = Field(
        None, description="nonlinear: the output expression (must not depend on u)")
    substeps: Annotated[int, Field(ge=1, le=1000)] = Field(
        1, description="RK4 steps per simulation step (nonlinear plants)")
    python: Any = Field(None, description="a NonlinearPlant of Python functions")

    @model_validator(mode="after")
    def _one_form(self) -> "Plant":
        if self.kind == "lti":
            for k in _NONLINEAR_KEYS:
                if k != "x0" and getattr(self, k) not in (None, {}):
                    raise PydanticCustomError("plant_definition", "{msg}", {
                        "msg": f"plant.{k}: only for kind = \"nonlinear\" (this plant is LTI)"})
            for i, sw in enumerate(self.switches):
                if sw.params is not None:
                    raise PydanticCustomError("plant_definition", "{msg}", {
                        "msg": f"plant.switches[{i}].params: only for kind = \"nonlinear\"; "
                               "an LTI plant switches to a new model (A, B, C or num, den)"})
            return PlantModel._one_form(self)
        for k in ("A", "B", "C", "num", "den"):
            if getattr(self, k) is not None:
                raise PydanticCustomError("plant_definition", "{msg}", {
                    "msg": f"plant.{k}: not for kind = \"nonlinear\" (give states, f and y)"})
        try:
            self.nonlinear()
        except ValueError as e:
            raise PydanticCustomError("plant_definition", "{msg}", {"msg": str(e)}) from None
        for i, sw in enumerate(self.switches):
            if sw.params is None:
                raise PydanticCustomError("plant_definition", "{msg}", {
                    "msg": f"plant.switches[{i}]: a nonlinear plant switches parameters; "
                           "give params = {{name = value, ...}}"})
            for name in sw.params:
                if name not in self.params and not (self.python is not None
                                                    and name in self.python.params):
                    raise PydanticCustomError("plant_definition", "{msg}", {
                        "msg": f"plant.switches[{i}].params.{name}: no parameter {name!r} "
                               f"(have {', '.join(self.params) or 'none'})"})
        return self

    def nonlinear(self):
        """The plant as a :class:`tdeadrc.plants.nonlinear.NonlinearPlant` (kind "nonlinear").

        Raises
        ------
        ValueError
            (:class:`~tdeadrc.plants.expressions.ExpressionError` or
            :class:`~tdeadrc.plants.nonlinear.PlantError`) one line naming the key.
        """
        from ..plants.nonlinear import NonlinearPlant, PlantError, cached_expression_plant

        if self.kind != "nonlinear":
            raise ValueError("plant.kind: not a nonlinear plant")
        if self.python is not None:
            if not isinstance(self.python, NonlinearPlant):
                raise PlantError(f"plant.python: expected a NonlinearPlant, got "
                                 f"{type(self.python).__name__}")
            for k in ("states", "f", "y"):
                if getattr(self, k) is not None:
                    raise PlantError(f"plant.{k}: not with a plant of Python functions")
            return self.python.with_values(None if self.x0 is None else tuple(self.x0),
                                           dict(self.params), self.input_delay,
                                           self.output_delay, self.substeps)
        for k in ("states", "f", "y"):
            if getattr(self, k) is None:
                raise PlantError(f"plant.{k}: required for kind = \"nonlinear\"")
        return cached_expression_plant(tuple(self.states), tuple(self.f), self.y,
                                 None if self.x0 is None else tuple(self.x0),
                                 tuple(self.params.items()), self.input_delay,
                                 self.output_delay, self.substeps)


class Hysteresis(_Model):
    """Duhem backlash-like hysteresis at the actuator (Eq. 1)."""

    enabled: bool = Field(
        False, description="apply the Duhem hysteresis at the actuator")
    gamma: PositiveFloat = Field(
        0.1, description="γ of dw/dt = γ|dv/dt|(αv − w) + β dv/dt")
    alpha: float = Field(
        1.16, description="α, slope of the loop's asymptotes (must exceed β)")
    beta: float = Field(
        0.35, description="β, slope of w on an input reversal")
    placement: Literal["series", "additive", "state"] = Field(
        "series", description="series: u_p = w(v); additive: u_p = v + w(v); "
                              "state: w enters the equation of plant state `state_index`")
    state_index: NonNegativeInt = Field(
        1, description="placement = state: index of the plant state whose equation w enters")
    method: Literal["exact", "euler"] = Field(
        "exact", description="exact update in v, or explicit Euler")

    @model_validator(mode="after")
    def _alpha_beta(self) -> "Hysteresis":
        if not self.alpha > self.beta:
            raise ValueError(f"alpha = {self.alpha} must be greater than beta = {self.beta}")
        return self


class Eq26(_Model):
    """The paper's external disturbance (Eq. 26), added at the plant input after hysteresis.

    ``d1 = exp_cos_gain·exp(cos x[state_index]) + control_gain·u
    + square_amplitude·sign(sin(2π t / square_period))``.
    """

    enabled: bool = Field(
        False, description="add the paper's Eq. 26 disturbance at the plant input")
    exp_cos_gain: float = Field(
        0.2, description="gain of exp(cos x[state_index])")
    state_index: NonNegativeInt = Field(
        1, description="index of the plant state inside exp(cos ·)")
    control_gain: float = Field(
        0.1, description="gain on the controller output u")
    square_amplitude: float = Field(
        0.2, description="amplitude of the square-wave term")
    square_period: PositiveFloat = Field(
        16.0, description="period of the square-wave term [s]")


class Disturbances(_Model):
    """External disturbances: the paper's Eq. 26, and time signals added at the plant input
    and to the measured output."""

    eq26: Eq26 = Field(
        Eq26(), description="the paper's external disturbance (Eq. 26)")
    input: list[Signal] = Field([], description="added to the plant input")
    output: list[Signal] = Field([], description="added to the measured output")


class TD(_Model):
    """Tracking differentiator (Eq. 6); ``kind = "none"`` passes the reference through.

    For ``kind = "han"``: ``h0`` defaults to ``1/ωc`` (the reference is smoothed at the
    controller bandwidth, linear zone ``1/(h0 s + 1)²``) and ``r0`` to
    ``10·|A|/h0²`` (linear for errors up to ten reference amplitudes ``A``).
    """

    kind: Literal["han", "none"] = Field(
        "none", description="han: tracking differentiator (Eq. 6); none: v1 = r, v2 = 0")
    r0: PositiveFloat | None = Field(None, description="speed factor (acceleration bound)")
    h0: PositiveFloat | None = Field(None, description="filter factor [s]")

    _unused = field_validator("r0", "h0")(classmethod(_not_for("kind", ("none",), "td")))


class NLSEF(_Model):
    """State error feedback: fhan (Eq. 8), a linear PD (linear ADRC) or a fal combination.

    Set from the controller bandwidth ``omega_c`` (ωc, rad/s), the gains follow so that the
    feedback is the critically damped PD ``u0 = s (ωc² e1 + 2 ωc e2)``, where ``s = 1``
    for the textbook law (``u0`` is an acceleration) and ``s = 1/b0`` for the paper's law
    (``u0`` is a control): fhan ``h1 = 1/(ωc √s)``, ``c = √s`` (its linear zone is
    ``kp = 1/h1²``, ``kd = 2c/h1``), ``r = 10·|A|/h1²`` (linear for errors up to ten
    reference amplitudes); linear ``kp = s ωc²``, ``kd = 2 s ωc``.  Explicit values win;
    ``h1``, ``kp`` or ``kd`` that contradict a given ``omega_c`` are refused.

    ADRC of order ``n`` (``eso.order``) feeds back ``e_i = v_i − z_i``, ``i = 1..n``, with
    ``v1, v2`` from the TD (``v2 = 0`` without it) and ``v3 = 0``: ``u0 = s (kp e1 + kd e2
    + kdd e3)``, gains from ``(σ + ωc)^n``: order 1 ``kp = ωc``; order 3 ``kp = ωc³``,
    ``kd = 3ωc²``, ``kdd = 3ωc``.  Kind ``"fal"`` is Han's nonlinear combination
    ``u0 = Σ k_i δ^(1−α_i) fal(e_i, α_i, δ)`` with the same linear-zone gains
    ``k = (kp, kd, kdd)``: inside ``|e_i| ≤ δ`` it is the linear law.  Defaults:
    ``α1 = 0.75`` (more gain for small output errors), ``α2 = α3 = 1.5`` (less for small
    rate errors), ``δ = |A|/10``.  fhan is a second-order law (order 2 only).
    """

    kind: Literal["fhan", "linear", "fal"] = Field(
        "fhan",
        description=("fhan (Eq. 8), linear PD (LADRC default) or fal combination (orders 1 and 3 "
                     "default)"))
    c: PositiveFloat | None = Field(None, description="fhan damping factor")
    h1: PositiveFloat | None = Field(None, description="fhan precision factor [s]")
    r: PositiveFloat | None = Field(None, description="fhan gain (bound on |u0|)")
    kp: float | None = Field(None, description="linear: proportional gain")
    kd: float | None = Field(None, description="linear: derivative gain")
    omega_c: PositiveFloat | None = Field(None, description="controller bandwidth ωc [rad/s] "
                                                            "(first order: kp = ωc)")
    kdd: float | None = Field(None, description="third order: gain on e3 = v3 − z3")
    alpha1: Annotated[float, Field(gt=0.0, le=2.0)] | None = Field(
        None, description="fal: exponent on e1")
    alpha2: Annotated[float, Field(gt=0.0, le=2.0)] | None = Field(
        None, description="fal: exponent on e2")
    alpha3: Annotated[float, Field(gt=0.0, le=2.0)] | None = Field(
        None, description="fal: exponent on e3")
    delta: PositiveFloat | None = Field(None, description="fal: linear-zone half-width")

    _unused_fhan = field_validator("c", "h1", "r")(
        classmethod(_not_for("kind", ("linear",), "nlsef")))
    _unused_linear = field_validator("kp", "kd", "kdd")(
        classmethod(_not_for("kind", ("fhan",), "nlsef")))
    _unused_fal = field_validator("alpha1", "alpha2", "alpha3", "delta")(
        classmethod(_not_for("kind", ("fhan", "linear"), "nlsef")))

    def pd_gains(self, order: int = 2) -> tuple[float, float]:
        """``(kp, kd)`` of the linear law (for ``fhan``: its linear zone 1/h1², 2c/h1).

        ``order = 1`` (first-order LADRC): ``(ωc, 0)``, or ``(kp, 0)`` when given.
        """
        if order == 1:
            if self.omega_c is not None and self.kp is None:
                return self.omega_c, 0.0
            return (self.kp if self.kp is not None else inv_square(self.h1)), 0.0
        if self.kind == "fhan":
            # IEEE arithmetic: a gain out of the float range is inf or 0 (derive refuses those)
            return inv_square(self.h1), 2.0 * self.c / self.h1
        return self.kp, self.kd

    def state_gains(self, order: int = 2) -> tuple[float, float, float]:
        """``(kp, kd, kdd)``: linear(-zone) gains on ``e1, e2, e3`` (0 beyond the order)."""
        kp, kd = self.pd_gains(order)
        if order == 3:
            return kp, kd, self.kdd
        return kp, kd, 0.0

    def fal_exponents(self) -> tuple[float, float, float]:
        """``(α1, α2, α3)`` of kind ``"fal"`` (1, the linear law, otherwise)."""
        if self.kind != "fal":
            return 1.0, 1.0, 1.0
        return tuple(1.0 if a is None else a for a in (self.alpha1, self.alpha2, self.alpha3))

    @model_validator(mode="after")
    def _pair(self) -> "NLSEF":
        if (self.kp is None) != (self.kd is None):
            raise ValueError("give both kp and kd, or neither")
        return self


class ESO(_Model):
    """Extended state observer with delayed input (Eq. 9).

    ``b0`` (the input gain of ``ÿ = f + b0 u``) is required.  The gains follow from the
    observer bandwidth ``omega_o`` (ωo, rad/s; default ``5 ωc``), all observer poles at
    ``−ωo``: linear ``β = (3ωo, 3ωo², ωo³)``; nonlinear ``β01 = 3ωo``,
    ``β02 = 3ωo² δ^(1−a2)``, ``β03 = ωo³ δ^(1−a3)``, so that inside fal's linear zone
    ``|e| ≤ δ`` the nonlinear observer is the linear one.  ``delta`` defaults to 1 % of the
    reference amplitude, ``a2, a3`` to Han's 0.5, 0.25 and ``design_delay`` to the plant's
    delay (input + output).  Explicit gains win; gains that contradict a given
    ``omega_o`` are refused.

    ``order`` ``n`` (1, 2, 3) is the order of the ADRC model ``y⁽ⁿ⁾ = f + b0 u``; the ESO
    has ``n + 1`` states and its bandwidth gains are the coefficients of ``(s + ωo)^(n+1)``:
    order 1 ``(2ωo, ωo²)``, order 3 ``(4ωo, 6ωo², 4ωo³, ωo⁴)`` (``beta04``), each
    nonlinear ``β_i`` times ``δ^(1−a_i)``.  The fal exponent ``a_i`` sits on the equation of
    ``z_i``: Han's rule ``a_i = 1/2^(i−1)`` gives the defaults ``a2 = 0.5``, ``a3 = 0.25``,
    ``a4 = 0.125``; order 1 uses ``a2`` only.
    """

    kind: Literal["nonlinear", "linear"] = Field(
        "nonlinear", description="nonlinear (fal, Eq. 9) or linear (LADRC default)")
    beta01: PositiveFloat | None = Field(
        None, description="gain of the z1 equation; default 3ωo")
    beta02: PositiveFloat | None = Field(
        None, description="gain of the z2 equation; default 3ωo² δ^(1−a2)")
    beta03: PositiveFloat | None = Field(
        None, description="gain of the z3 equation; default ωo³ δ^(1−a3)")
    beta04: PositiveFloat | None = Field(None, description="third order: gain of z4")
    a2: Annotated[float, Field(gt=0.0, le=1.0)] | None = Field(
        None, description="fal exponent of the z2 equation; default 0.5")
    a3: Annotated[float, Field(gt=0.0, le=1.0)] | None = Field(
        None, description="fal exponent of the z3 equation; default 0.25")
    a4: Annotated[float, Field(gt=0.0, le=1.0)] | None = Field(
        None, description="third order: fal exponent of z4")
    delta: PositiveFloat | None = Field(None, description="fal linear-zone half-width")
    omega_o: PositiveFloat | None = Field(None, description="observer bandwidth ωo [rad/s]; "
                                                            "gains (3ωo, 3ωo², ωo³), order 1: (2ωo, ωo²)")
    order: Literal[1, 2, 3] = Field(2, description="ADRC order n: 2 (3-state ESO), 1 or 3 "
                                                   "(ESO of n + 1 states)")
    b0: float | None = Field(None, description="input gain estimate (required); negative for "
                                               "reverse-acting plants")
    design_delay: NonNegativeFloat | None = Field(None, description="τd fed to the ESO [s]; "
                                                                    "default: the plant's delay")
    input: Literal["u_A", "applied"] = Field(
        "u_A",
        description=("u_A: the ESO is fed b0·u_A(t − τd) (Eq. 9); applied: the control the plant "
                     "got"))
    discretization: Literal["euler", "zoh"] = Field(
        "euler", description="explicit Euler at the sample time, or (kind = 'linear') the "
                             "exact ZOH observer in current-estimator form, poles at "
                             "e^(-ωo·Ts)")
    init: Literal["zero", "output"] = Field(
        "zero", description="initial z1: z0[0] (zero), or the first measurement y(0)")
    z0: list[float] | None = Field(None, description="initial ESO state (z1, z2[, z3]); "
                                                     "default zeros")

    _unused = field_validator("a2", "a3", "a4", "delta")(
        classmethod(_not_for("kind", ("linear",), "eso")))

    def gains(self) -> tuple[float, float, float, float, float]:
        """``(β01, β02, β03, a2, a3)`` in force (linear ESO: fal exponents 1)."""
        if self.kind == "linear" and self.order == 1:
            from ..blocks.eso import linear_eso1_gains

            b = linear_eso1_gains(self.omega_o) if self.omega_o else (self.beta01, self.beta02)
            return b[0], b[1], 0.0, 1.0, 1.0
        if self.order == 1:  # nonlinear: z2's equation carries a2
            return self.beta01, self.beta02, 0.0, self.a2, 1.0
        if self.kind == "linear":
            return self.beta01, self.beta02, self.beta03, 1.0, 1.0
        return self.beta01, self.beta02, self.beta03, self.a2, self.a3

    def gains4(self) -> tuple[float, float]:
        """``(β04, a4)`` of the third-order ESO (``(0, 1)`` for orders 1 and 2)."""
        if self.order != 3:
            return 0.0, 1.0
        return self.beta04, 1.0 if self.kind == "linear" else self.a4

    def linear_zone_gains(self) -> tuple[float, ...]:
        """``(l1, .., l_{n+1}) = (β01, β02 δ^(a2−1), ...)``: the gains inside fal's linear
        zone (the linear ESO's own gains); 2, 3 or 4 of them (orders 1, 2, 3)."""
        b1, b2, b3, a2, a3 = self.gains()
        b4, a4 = self.gains4()
        n1 = self.order + 1
        if self.kind == "linear":
            return (b1, b2, b3, b4)[:n1]
        d = self.delta
        return (b1, b2 * d ** (a2 - 1.0), b3 * d ** (a3 - 1.0), b4 * d ** (a4 - 1.0))[:n1]


    @model_validator(mode="after")
    def _b0(self) -> "ESO":
        # b0 = None is "not given": the controller requires it where it is used
        if self.b0 is not None and (self.b0 == 0.0 or not math.isfinite(self.b0)):
            raise ValueError(f"b0 = {self.b0}: the input gain estimate must be non-zero")
        if self.discretization == "zoh" and self.kind != "linear":
            raise ValueError("discretization = 'zoh': the exact discrete ESO is linear; needs "
                             "kind = 'linear' (or discretization = 'euler')")
        if self.discretization == "zoh" and self.order == 3:
            raise ValueError("discretization = 'zoh': the exact discrete ESO is available for "
                             "orders 1 and 2; use discretization = 'euler' at order = 3")
        if self.z0 is not None and self.order == 3:
            raise ValueError("z0: an initial ESO state is available for orders 1 and 2; at "
                             "order = 3 the ESO starts at zero (or use init = 'output')")
        if self.z0 is not None and len(self.z0) != self.order + 1:
            raise ValueError(f"z0 = {self.z0!r}: needs {self.order + 1} values (z1 … "
                             f"z{self.order + 1}) for order = {self.order}")
        for name, used in (("beta03", self.order >= 2), ("a3", self.order >= 2),
                           ("beta04", self.order == 3), ("a4", self.order == 3)):
            if not used and name in self.model_fields_set and getattr(self, name) is not None:
                raise ValueError(f"{name} is not used by order = {self.order} (an ESO of "
                                 f"{self.order + 1} states); remove it")
        return self

    def initial_state(self) -> tuple[float, float, float]:
        """``(z1, z2, z3)`` at ``t = 0`` (``eso.z0``, zeros when not given)."""
        z = list(self.z0 or ()) + [0.0, 0.0, 0.0]
        return float(z[0]), float(z[1]), float(z[2])


class Law(_Model):
    """Control law ``u_A``: ``"textbook"`` ``(u0 − z3)/b0`` or ``"paper"``
    ``u0 − g0·b0DC·z3``.

    For ``"paper"``, ``b0dc`` defaults to 1 and ``g0`` to ``1/(b0·b0dc)``.
    """

    kind: Literal["paper", "textbook"] = Field(
        "textbook", description="textbook: u_A = (u0 − z3)/b0; paper: u_A = u0 − g0·b0dc·z3")
    g0: float | None = Field(
        None, description="paper law: gain on b0dc·z3; default 1/(b0·b0dc)")
    b0dc: float | None = Field(
        None, description="paper law: static gain factor; default 1")

    _unused = field_validator("g0", "b0dc")(
        classmethod(_not_for("kind", ("textbook",), "law")))


class ESPO(_Model):
    """Predictor observer of PESO-ADRC (Eqs. 12-13); ``omega_e`` defaults to ``ωo/5``."""

    kind: Literal["model", "model_free"] = Field(
        "model",
        description=("model: nominal-model predictor observer; model_free: double-integrator ESO "
                     "read through the delay"))
    omega_e: PositiveFloat | None = Field(None, description="predictor bandwidth [rad/s]")
    input: Literal["u_P", "applied"] = Field(
        "u_P",
        description=("u_P: fed the PESO output before any TDE term; applied: the control the plant"
                     " got"))
    discretization: Literal["zoh", "euler"] = Field(
        "zoh", description="exact ZOH or explicit Euler of the predictor's model")
    model: PlantModel | None = Field(None, description="nominal model; default: the plant's "
                                                       "initial realisation")


class TDE(_Model):
    """Time-delay estimation (Eqs. 15-20).

    ``L`` defaults to one step ``dt``; ``eta`` to 0 for the paper's law (the ``η ÿ`` term
    feeds the measured acceleration back through the plant delay; see the user guide, "TDE-ADRC
    on your plant") and to
    ``1/b0`` for classical time-delay control.
    """

    kind: Literal["paper", "classical"] = Field(
        "paper",
        description=("paper: ζ = u_A(t − L) − η ÿ(t − L) added to u_A; classical: u = u(t − L) + η"
                     " (u0 − ÿ(t − L))"))
    eta: NonNegativeFloat | None = Field(
        None,
        description=("η, gain on the delayed acceleration [control unit · s²/output unit]; default"
                     " 0 (paper law) or 1/b0 (classical)"))
    L: NonNegativeFloat | None = Field(None, description="estimation delay [s]")
    ydd: Literal["measured", "eso"] = Field(
        "measured",
        description=("measured: backward second difference of y; eso: z3 + b0·u_A(t − τd)"))


class Saturation(_Model):
    """Actuator limits on the controller output: magnitude, then rate.

    ``u_sat[k] = clip(clip(u[k], u_min, u_max), u_sat[k-1] − rate_max·dt, u_sat[k-1] +
    rate_max·dt)`` with ``u_sat[-1] = 0``.  With ``observers = "applied"`` (default) the
    ESO, the predictor observer and the TDE are fed what the actuator got: each observer
    input loses the excess ``u − u_sat`` (for LADRC the ESO then sees ``u_sat`` itself), which
    is the observer-based anti-windup of ADRC.  ``"command"`` feeds them the unlimited
    command, as the first versions of this package did (it winds up).
    """

    enabled: bool = Field(
        False, description="apply the limits")
    u_min: float = Field(
        -1e6, description="lower magnitude limit [control unit]")
    u_max: float = Field(
        1e6, description="upper magnitude limit [control unit]")
    rate_max: PositiveFloat | None = Field(None, description="largest |du/dt| [unit/s]; "
                                                             "default: no rate limit")
    observers: Literal["applied", "command"] = Field(
        "applied", description="applied: observers see the limited signal (anti-windup); "
                               "command: they see the controller's command")

    @model_validator(mode="after")
    def _order(self) -> "Saturation":
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min = {self.u_min} must be less than u_max = {self.u_max}")
        return self


class PID(_Model):
    """Parallel PID of the PID, SP-PID and FSP-PID structures (:mod:`tdeadrc.blocks.pid`).

    ``u = kp (b r − y) + ki ∫(r − y) dt + kd s/(tf s + 1) (c r − y)``; P, PI, PD: zero
    gains.  Negative gains (reverse-acting plants) are allowed.
    """

    kp: float = Field(
        1.0, description="proportional gain")
    ki: float = Field(0.0, description="integral gain [1/s]")
    kd: float = Field(0.0, description="derivative gain [s]")
    tf: NonNegativeFloat = Field(0.0, description="derivative filter time constant [s]; "
                                                  "0: unfiltered backward difference")
    b: float = Field(1.0, description="setpoint weight of the proportional term")
    c: float = Field(1.0, description="setpoint weight of the derivative term")
    anti_windup: Literal["back_calculation", "clamping", "none"] = Field(
        "back_calculation",
        description=("back_calculation (tracking time tt), clamping (conditional integration) or "
                     "none"))
    tt: PositiveFloat | None = Field(None, description="back-calculation tracking time [s]; "
                                                       "default sqrt(Ti Td), or Ti if kd = 0")

    def tracking_time(self) -> float:
        """Tracking time in force [s] (``inf``: no back-calculation)."""
        from ..blocks.pid import default_tracking_time

        if self.anti_windup != "back_calculation" or self.ki == 0.0:
            return math.inf
        return self.tt if self.tt is not None else default_tracking_time(self.kp, self.ki,
                                                                         self.kd)

    @model_validator(mode="after")
    def _tt(self) -> "PID":
        if math.isnan(self.tracking_time()):
            raise ValueError(f"tt: kp = 0 with ki = {self.ki}: the default tracking time "
                             "sqrt(Ti Td) is undefined; give tt")
        return self


class Smith(_Model):
    """Internal model of the SP-PID / FSP-PID structures (:mod:`tdeadrc.blocks.smith`).

    ``model`` (num/den or A, B, C) and ``delay`` default to the scenario's plant and its
    total delay; ``gain_factor``, ``time_factor`` and ``delay_factor`` give the model a
    deliberate mismatch: ``G_m(s) = gain_factor · G(time_factor · s)``, delay
    ``delay_factor · θ``.
    """

    model: PlantModel | None = Field(None, description="delay-free model; default: the "
                                                       "plant's initial realisation")
    delay: NonNegativeFloat | None = Field(None, description="model delay [s]; default: the "
                                                             "plant's input + output delay")
    gain_factor: float = Field(
        1.0, description="model gain = gain_factor × the plant's (deliberate mismatch)")
    time_factor: PositiveFloat = Field(
        1.0,
        description=("model G_m(s) = G(time_factor·s): its time constants divided by time_factor"))
    delay_factor: NonNegativeFloat = Field(
        1.0, description="model delay = delay_factor × θ")
    filter_tf: PositiveFloat | None = Field(
        None, description="FSP robustness filter time constant T_f [s]; default θm/2")
    filter_lead: NonNegativeFloat = Field(0.0, description="FSP filter lead λ [s]: "
                                                           "F_r = (λ s + 1)/(T_f s + 1)")

    @model_validator(mode="after")
    def _gain(self) -> "Smith":
        if self.gain_factor == 0.0:
            raise ValueError("gain_factor = 0: the model needs a non-zero gain")
        return self


_LINEAR_DEFAULTS = {"nlsef": {"kind": "linear"}, "eso": {"kind": "linear"}}


class Controller(_Model):
    """One controller of a scenario; ``structure`` picks the blocks, the rest sets them.

    Every structure uses ``td``, ``nlsef``, ``eso``, ``law`` and ``saturation``; only the
    PESO structures use ``espo`` and only the TDE structures ``tde``: giving one of these
    to a structure without it is an error.  LADRC and TDE-LADRC default to the linear
    NLSEF and ESO.  The values a scenario leaves out are filled in by
    :func:`tdeadrc.scenario.derive.resolve_controllers` when the scenario is validated.
    """

    name: str = Field(
        "", description="unique name (default: the structure); names the run's CSV file")
    structure: Structure = Field(
        description=("which controller: ADRC family, LADRC family or PID family"))
    td: TD = Field(
        TD(), description="tracking differentiator")
    nlsef: NLSEF = Field(
        NLSEF(), description="state error feedback")
    eso: ESO = Field(
        ESO(), description="extended state observer")
    law: Law = Field(
        Law(), description="control law u_A")
    espo: ESPO | None = Field(
        None, description="predictor observer (PESO structures only)")
    tde: TDE | None = Field(
        None, description="time-delay estimation (TDE structures only)")
    saturation: Saturation = Field(
        Saturation(), description="actuator limits")
    pid: PID = Field(
        PID(), description="PID gains (PID, SP-PID, FSP-PID)")
    smith: Smith = Field(
        Smith(), description="Smith predictor model (SP-PID, FSP-PID)")
    sample_time: PositiveFloat | None = Field(
        None, description="controller sample time Ts [s], a whole number of simulation "
                          "steps: the controller computes every Ts and holds its output in "
                          "between; default simulation.dt")

    # derived values: "block.field" -> (formula, dotted sources); filled by resolve_controllers
    _derived: dict[str, tuple[str, tuple[str, ...]]] = PrivateAttr(default_factory=dict)

    @model_validator(mode="before")
    @classmethod
    def _structure_defaults(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("structure") in ("LADRC", "TDE-LADRC"):
            data = dict(data)
            for block, defaults in _LINEAR_DEFAULTS.items():
                given = data.get(block) or {}
                if isinstance(given, dict):
                    data[block] = {**defaults, **given}
        elif isinstance(data, dict) and data.get("structure") in ADRC_NONLINEAR:
            # fhan is a second-order law: other orders default to the fal combination
            eso, nl = data.get("eso") or {}, data.get("nlsef") or {}
            order = eso.get("order") if isinstance(eso, dict) else getattr(eso, "order", 2)
            if order in (1, 3) and isinstance(nl, dict) and "kind" not in nl:
                data = dict(data)
                data["nlsef"] = {**nl, "kind": "fal"}
        return data

    @field_validator("name")
    @classmethod
    def _file_name(cls, v: str) -> str:
        # the name becomes part of output file names (``tdeadrc run --out``)
        rule = name_rule(v) if v else None
        if rule is not None:
            raise ValueError(f"used in output file names: {rule}")
        return v

    @field_validator("espo")
    @classmethod
    def _espo_used(cls, v: ESPO | None, info: ValidationInfo) -> ESPO | None:
        s = info.data.get("structure")
        if v is not None and s is not None and "PESO" not in s:
            raise ValueError(f"predictor (ESPO) settings given for structure {s}, which has "
                             "no predictor (only PESO-ADRC and TDE-PESO-ADRC use espo)")
        return v

    @field_validator("tde")
    @classmethod
    def _tde_used(cls, v: TDE | None, info: ValidationInfo) -> TDE | None:
        s = info.data.get("structure")
        if v is not None and s is not None and not s.startswith("TDE"):
            raise ValueError(f"TDE settings given for structure {s}, which has no time-delay "
                             "estimation (only the TDE-* structures use tde)")
        return v

    def unused_tables(self) -> tuple[str, ...]:
        """Tables of this controller that its structure does not use: ``pid`` and
        ``smith`` on an ADRC, ``td``, ``nlsef``, ``eso`` and ``law`` on a PID-family
        structure, ``smith`` on a plain PID (``espo`` and ``tde`` have their own checks)."""
        if self.is_pid:
            return ("td", "nlsef", "eso", "law") + (() if self.uses_smith else ("smith",))
        return ("pid", "smith")

    def _refuse_unused_tables(self) -> None:
        # a table at its defaults (as a full dump of the model writes it) is harmless; a
        # value in a table the structure never reads is a mistake the run would hide
        for t in self.unused_tables():
            if t in self.model_fields_set and getattr(self, t) != \
                    type(self).model_fields[t].default:
                family = "a PID-family structure" if self.is_pid else "an ADRC structure"
                raise ValueError(f"table {t!r} is not used by structure {self.structure} "
                                 f"({family}); remove it")

    @model_validator(mode="after")
    def _name(self) -> "Controller":
        self._refuse_unused_tables()
        if not self.name:
            # not through __setattr__: that would validate the model again
            self.__dict__["name"] = self.structure
        n = self.eso.order
        if n != 2 and not self.is_pid:
            if self.nlsef.kind == "fhan":
                raise ValueError(f"eso.order = {n}: nlsef.kind = 'fhan' is a second-order law "
                                 f"(structure {self.structure}); use nlsef.kind = 'fal' or "
                                 "'linear'")
            if self.espo is not None and self.espo.kind == "model_free":
                raise ValueError(f"eso.order = {n}: espo.kind = 'model_free' is the "
                                 f"double-integrator predictor of order 2 (structure "
                                 f"{self.structure}); use espo.kind = 'model'")
        if (n != 3 and "kdd" in self.nlsef.model_fields_set and self.nlsef.kdd is not None
                and not self.is_pid):
            raise ValueError(f"nlsef.kdd is not used by eso.order = {n} (only order 3 feeds "
                             "back e3); remove it")
        return self

    @property
    def uses_predictor(self) -> bool:
        return "PESO" in self.structure

    @property
    def uses_tde(self) -> bool:
        return self.structure.startswith("TDE")

    @property
    def is_pid(self) -> bool:
        """A PID-family structure (PID, SP-PID, FSP-PID): no ESO, TD, NLSEF, TDE."""
        return self.structure in PID_STRUCTURES

    @property
    def uses_smith(self) -> bool:
        return self.structure in ("SP-PID", "FSP-PID")

    def derived(self) -> dict[str, tuple[str, tuple[str, ...]]]:
        """Values filled in from others: ``"block.field" -> (formula, sources)``.

        ``sources`` are dotted paths, relative to the controller (``nlsef.omega_c``) or to
        the scenario (``plant.output_delay``), that the value was computed from.
        """
        return dict(self._derived)


class Metrics(_Model):
    """How the performance indices are measured (SPEC §13)."""

    horizon: PositiveFloat | None = Field(None, description="ITAE/IAE/ISE upper limit [s]; "
                                                            "default: t_final")
    band: Annotated[float, Field(gt=0.0, lt=1.0)] = Field(
        0.02, description="settling band, a fraction of the reference step")
    rise_low: Annotated[float, Field(gt=0.0, lt=1.0)] = Field(
        0.1, description="rise time starts at this fraction of the step")
    rise_high: Annotated[float, Field(gt=0.0, lt=1.0)] = Field(
        0.9, description="rise time ends at this fraction of the step")
    settling_from: NonNegativeFloat = Field(
        0.0, description="settling time is measured from this time on [s]")
    settling_reference: Literal["reference", "final_value"] = Field(
        "reference", description="settle around the reference amplitude or around the "
                                 "response's last value (useful with a steady offset)")
    overshoot_windows: dict[str, tuple[NonNegativeFloat, NonNegativeFloat]] = Field(
        default_factory=dict, description="name -> (t0, t1) [s]; default {'overshoot': whole run}")
    windows: dict[str, tuple[NonNegativeFloat, NonNegativeFloat]] = Field(
        default_factory=dict, description="name -> (t0, t1) [s]: ITAE, IAE and ISE over [t0, t1] "
                                          "as itae_<name>, iae_<name>, ise_<name> (t from 0)")
    steady_state: tuple[NonNegativeFloat, NonNegativeFloat] | None = Field(
        None, description="(t0, t1) [s] over which the steady-state error sse = mean |r - y| "
                          "of the samples is taken; default: the last 10 % of the run")

    @model_validator(mode="after")
    def _windows(self) -> "Metrics":
        if not self.rise_low < self.rise_high:
            raise ValueError(f"rise_low = {self.rise_low} must be below rise_high = "
                             f"{self.rise_high}")
        for name, (t0, t1) in self.overshoot_windows.items():
            if not t0 < t1:
                raise ValueError(f"overshoot_windows.{key_part(name)} = [{t0}, {t1}]: t0 "
                                 "must be < t1")
        for name, (t0, t1) in self.windows.items():
            if not t0 < t1:
                raise ValueError(f"windows.{name} = [{t0}, {t1}]: t0 must be < t1")
            if not name.isidentifier():
                # the indices are names in objective and constraint expressions
                raise ValueError(f"windows.{name!r}: a window name must be an identifier "
                                 "(letters, digits, underscores)")
        if self.steady_state is not None and not self.steady_state[0] < self.steady_state[1]:
            raise ValueError(f"steady_state = {list(self.steady_state)}: t0 must be < t1")
        return self


class Status(_Model):
    """Thresholds of the run status (converged / oscillating / diverged).

    See :mod:`tdeadrc.sim.status`: the last ``tail_fraction`` of the run is split into two
    windows and the envelope of ``|dy/dt|`` is compared between them.
    """

    tail_fraction: Annotated[float, Field(gt=0.0, lt=1.0)] = Field(
        0.5, description="part of the run, at its end, that is judged (two equal windows)")
    decay_rate: NonNegativeFloat = Field(
        1e-3, description="the envelope must shrink faster than this [1/s] to converge")
    growth_rate: PositiveFloat = Field(
        1e-2, description="an envelope growing faster than this [1/s] is diverged")
    swing: PositiveFloat = Field(
        0.5, description="largest max y - min y over the last window, times |reference "
                         "amplitude|, of a decaying run that counts as converged")
    band: NonNegativeFloat = Field(
        0.02, description="a run whose max y - min y over the last window is at most this, "
                          "times |reference amplitude|, has settled whatever its trend "
                          "(measurement noise, a tiny limit cycle)")
    rest_level: NonNegativeFloat = Field(
        1e-10, description="max |dy/dt| [1/s, times |reference amplitude|] below which the "
                           "output is at rest")


class Sweep(_Model):
    """Run every controller once per value of one configuration field."""

    path: str = Field(description="dotted field path, e.g. plant.output_delay")
    values: list[float] = Field(min_length=1, description="values of the swept field")
    per_controller: dict[str, list[float]] = Field(
        default_factory=dict, description="controller name -> its own list of values")
    grid: dict[str, list[float] | str] = Field(
        default_factory=dict,
        description="further axes for `tdeadrc sweep` (full factorial with path/values): "
                    "field -> list of values, or 'a:b:n' (linear) / 'a:b:n:log'")


def plant_table(plant) -> dict[str, Any] | None:
    """The ``[plant]`` table of a plant object, or ``None`` if ``plant`` is not one.

    A :class:`~tdeadrc.plants.nonlinear.NonlinearPlant` from expressions becomes
    ``kind = "nonlinear"`` with its text, one of Python functions is carried as
    ``plant.python``; an :class:`~tdeadrc.plants.lti.LTIPlant` becomes its ``A, B, C`` and
    delays [s]; a continuous-time SISO ``control.TransferFunction`` or ``control.StateSpace``
    becomes its state-space realisation with no delay (give the delays with
    ``LTIPlant.from_control(sys, input_delay=.., output_delay=..)``).
    """
    from ..plants.lti import LTIPlant
    from ..plants.nonlinear import NonlinearPlant

    if type(plant).__module__.split(".")[0] == "control" and hasattr(plant, "ninputs"):
        try:
            plant = LTIPlant.from_control(plant)
        except ValueError as e:
            raise ConfigError(str(e)) from None
    if isinstance(plant, LTIPlant):
        new = {"A": plant.A.tolist(), "B": plant.B.tolist(), "C": plant.C.tolist()}
    elif isinstance(plant, NonlinearPlant):
        new = {"kind": "nonlinear", "x0": plant.x0.tolist(), "params": dict(plant.params),
               "substeps": plant.substeps}
        if plant.expressions is not None:
            e = plant.expressions
            new.update(states=list(e.states), f=list(e.f_text), y=e.y_text)
        else:
            new["python"] = plant
    else:
        return None
    new.update(input_delay=plant.input_delay, output_delay=plant.output_delay)
    return new


#: id(scenario) -> (weak reference, origin) of the scenarios read from a file or name
_SOURCES: dict[int, tuple[Any, tuple[str, tuple[str, ...]]]] = {}


class Scenario(_Model):
    """A complete experiment: one plant and conditions, one or more controllers."""

    name: str = Field(description="scenario name")
    description: str = Field(
        "", description="free text, shown by tdeadrc list and in reports")
    experiment: str | None = Field(None, description="paper section this reproduces, e.g. 4.1")
    simulation: Simulation = Field(
        Simulation(), description="fixed-step grid and run control")
    reference: Reference = Field(
        Reference(), description="reference input r(t)")
    plant: Plant = Field(description="the controlled plant (required)")
    hysteresis: Hysteresis = Field(
        Hysteresis(), description="Duhem hysteresis at the actuator")
    disturbance: Disturbances = Field(
        Disturbances(), description="external disturbances")
    metrics: Metrics = Field(
        Metrics(), description="how the indices are measured")
    status: Status = Field(
        Status(), description="thresholds of the run status")
    controllers: list[Controller] = Field(
        min_length=1, description="one or more controllers, each run on the same plant and "
                                  "conditions")
    sweep: Sweep | None = Field(
        None, description="a one-field sweep (tdeadrc sweep without --grid)")
    expected_status: dict[str, Literal["converged", "oscillating", "diverged"]] = Field(
        default_factory=dict,
        description="controller name -> the status its run ends in when that is not "
                    "'converged' (the description must name the controller and say why); "
                    "every controller not listed is expected to converge.  The shipped "
                    "scenarios are checked against it")

    @property
    def source(self) -> tuple[str, tuple[str, ...]] | None:
        """``(file or shipped name, overrides)`` this scenario was loaded from by
        :func:`tdeadrc.load_scenario`, or ``None`` (built in Python, or a copy);
        :func:`tdeadrc.scenario.toml.write_tuned` writes into that text.  Kept beside the
        model, not in it, so that it takes no part in comparisons and copies."""
        hit = _SOURCES.get(id(self))
        return hit[1] if hit is not None and hit[0]() is self else None

    def _set_source(self, origin: tuple[str, tuple[str, ...]]) -> None:
        import weakref

        key = id(self)
        _SOURCES[key] = (weakref.ref(self, lambda _r: _SOURCES.pop(key, None)), origin)

    @model_validator(mode="after")
    def _consistency(self) -> "Scenario":
        names = [c.name for c in self.controllers]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"controller names must be unique; repeated: {sorted(dup)}")
        self._times_in_run()
        t_end = self.simulation.t_final
        _reference_times(self.reference, t_end)
        ss = self.metrics.steady_state
        if ss is not None and ss[1] > t_end + 1e-12:
            raise rule("metrics.steady_state[1]", ss[1],
                       f"is after the end of the run (simulation.t_final = {t_end})")
        for name, (_, t1) in self.metrics.windows.items():
            if t1 > t_end + 1e-12:
                raise ValueError(f"metrics.windows.{name}: t1 = {t1} is after t_final = {t_end}")
            clash = {f"{k}_{name}" for k in ("itae", "iae", "ise")} & set(
                self.metrics.overshoot_windows)
            if clash:
                raise ValueError(f"metrics.windows.{name}: its index {sorted(clash)[0]} is "
                                 "also an overshoot window's name")
        for cname, status in self.expected_status.items():
            if cname not in names:
                from .errors import suggest

                raise rule(f"expected_status.{cname}", status, "names no controller of the "
                           f"scenario{suggest(cname, names)} (have {', '.join(names)})")
            if status != "converged" and cname not in self.description:
                raise rule(f"expected_status.{cname}", status, "a controller expected not "
                           "to converge must be named in the description, with the reason")
        if self.sweep is not None:
            for cname in self.sweep.per_controller:
                if cname not in names:
                    raise ValueError(f"sweep.per_controller: no controller named {cname!r} "
                                     f"(have {names})")
        from .derive import resolve_controllers

        problems = resolve_controllers(self)
        if problems:
            raise ValueError("\n  ".join(problems))
        return self

    def given(self) -> dict:
        """The scenario as given: only the values set explicitly, none filled in.

        Validating this mapping again gives this scenario; changing a value in it (as
        :func:`tdeadrc.scenario.load.with_values` and the batch runner do) derives every
        dependent default again.  :meth:`model_dump` has every value filled in.
        """
        return self.model_dump(exclude_unset=True)

    def _times_in_run(self) -> None:
        """Every time of the scenario lies within the run ``[0, simulation.t_final]``."""
        t_end = self.simulation.t_final

        def refuse(key: str, t: float) -> None:
            raise rule(key, t, f"is after the end of the run (simulation.t_final = {t_end})")

        # plain loops: this runs for every validated scenario (batches validate thousands)
        if self.reference.t_start > t_end:
            refuse("reference.t_start", self.reference.t_start)
        if self.metrics.settling_from > t_end:
            refuse("metrics.settling_from", self.metrics.settling_from)
        if self.metrics.horizon is not None and self.metrics.horizon > t_end + 1e-12:
            refuse("metrics.horizon", self.metrics.horizon)
        for key, items in (("plant.switches", self.plant.switches),
                           ("plant.delay_schedule", self.plant.delay_schedule)):
            for i, item in enumerate(items):
                if item.t > t_end:
                    refuse(f"{key}[{i}].t", item.t)
        for name, (t0, _) in self.metrics.overshoot_windows.items():
            if t0 > t_end:
                refuse(f"metrics.overshoot_windows.{key_part(name)}[0]", t0)
        for side in ("input", "output"):
            for i, sg in enumerate(getattr(self.disturbance, side)):
                if sg.t_start > t_end:
                    refuse(f"disturbance.{side}[{i}].t_start", sg.t_start)

    def controller(self, name: str) -> Controller:
        """The controller called ``name`` (a clear error lists the ones there are)."""
        for c in self.controllers:
            if c.name == name:
                return c
        from .errors import suggest

        names = [c.name for c in self.controllers]
        raise KeyError(f"controller {name!r} not in scenario {self.name!r}"
                       f"{suggest(name, names)} (have {', '.join(names)})")

    def with_plant(self, plant) -> "Scenario":
        """A copy of this scenario controlling ``plant`` (switches and delay schedule kept).

        Parameters
        ----------
        plant : NonlinearPlant or LTIPlant
            A nonlinear plant from expressions becomes ``kind = "nonlinear"`` with its text;
            one of Python functions is carried as ``plant.python``; an LTI plant as its
            ``A, B, C``.  The plant's delays replace the scenario's.
        """
        old = self.plant.model_dump(exclude_defaults=True)
        keep = {k: old[k] for k in ("switches", "delay_schedule") if k in old}
        new = plant_table(plant)
        if new is None:
            raise TypeError(f"with_plant: expected a NonlinearPlant or LTIPlant, got "
                            f"{type(plant).__name__}")
        new.update(keep)
        data = self.model_dump()
        data["plant"] = new
        for c, raw in zip(self.controllers, data["controllers"]):
            for t in c.unused_tables():
                raw.pop(t, None)
        return validate_scenario(data, self.name)

    def overshoot_windows(self) -> dict[str, tuple[float, float]]:
        return dict(self.metrics.overshoot_windows) or {
            "overshoot": (0.0, self.simulation.t_final)}

    def window_metrics(self) -> dict[str, tuple[float, float, int]]:
        """Every windowed index: name -> ``(t0, t1, kind)`` [s], in output order.

        The overshoot windows first (kind 0), then ``itae_``, ``iae_``, ``ise_<name>`` of
        each ``metrics.windows`` entry (kinds 1, 2, 3; see :mod:`tdeadrc.sim.metrics`).
        """
        out = {n: (t0, t1, 0) for n, (t0, t1) in self.overshoot_windows().items()}
        for n, (t0, t1) in self.metrics.windows.items():
            for kind, idx in enumerate(("itae", "iae", "ise"), start=1):
                out[f"{idx}_{n}"] = (t0, t1, kind)
        return out

    def steady_state_window(self) -> tuple[float, float]:
        """``(t0, t1)`` [s] of the steady-state error: ``metrics.steady_state`` or the last
        10 % of the run."""
        if self.metrics.steady_state is not None:
            return tuple(self.metrics.steady_state)
        t = self.simulation.t_final
        return 0.9 * t, t

    def reference_scale(self) -> float:
        """``max |r|`` over the run (``|amplitude|`` for a step; see
        :meth:`Reference.scale`)."""
        return self.reference.scale(self.simulation.t_final, self.simulation.dt)

    def reference_level(self) -> float:
        """Signed level of the reference (:meth:`Reference.level`): the step amplitude or
        the final value."""
        return self.reference.level(self.simulation.t_final, self.simulation.dt)

    def horizon(self) -> float:
        return self.metrics.horizon if self.metrics.horizon is not None else \
            self.simulation.t_final


class LoopInput(_Model):
    """Sinusoidal hysteresis input ``v(t) = amplitude · sin(omega t)``."""

    amplitude: PositiveFloat = Field(3.0, description="input amplitude [input unit]")
    omega: PositiveFloat = Field(2.5, description="angular frequency [rad/s]")
    t_final: PositiveFloat = Field(10.0, description="length of the input [s]")
    dt: PositiveFloat = Field(0.001, description="sample step [s]")

    @model_validator(mode="after")
    def _grid(self) -> "LoopInput":
        if self.t_final < self.dt:
            raise rule("t_final", self.t_final, f"must be at least dt = {self.dt}")
        if self.t_final / self.dt > MAX_STEPS:
            raise rule("t_final", self.t_final, f"t_final/dt = {self.t_final / self.dt:.3g} "
                                                 f"steps is more than the {MAX_STEPS:.0e} "
                                                 "allowed")
        return self


class HysteresisLoop(_Model):
    """An open-loop hysteresis experiment (the paper's Figure 1), ``kind = "hysteresis-loop"``."""

    kind: Literal["hysteresis-loop"] = Field(description="marks this kind of scenario")
    name: str = Field(description="scenario name")
    description: str = Field("", description="free text, shown by tdeadrc list")
    experiment: str | None = Field(None, description="paper figure this reproduces")
    hysteresis: Hysteresis = Field(Hysteresis(enabled=True, gamma=1.0),
                                   description="the Duhem model driven by the input")
    input: LoopInput = Field(LoopInput(), description="the sinusoidal input v(t)")


def validate_scenario(data: dict, source: str = "", warn: bool = True
                      ) -> Scenario | HysteresisLoop:
    """Validate a raw mapping, raising :class:`ConfigError` with readable messages.

    A mapping with ``kind = "hysteresis-loop"`` validates as :class:`HysteresisLoop`,
    anything else as :class:`Scenario`.  With ``warn``, the checks of
    :mod:`tdeadrc.scenario.checks` issue their warnings (see
    :class:`~tdeadrc.scenario.checks.TdeadrcWarning`).
    """
    try:
        if isinstance(data, dict) and data.get("kind") == "hysteresis-loop":
            return HysteresisLoop.model_validate(data)
        scn = Scenario.model_validate(data)
    except ValidationError as e:
        raise ConfigError(format_errors(e, source)) from None
    if warn:
        from .checks import issue_warnings

        issue_warnings(scn, stacklevel=3)
    return scn
