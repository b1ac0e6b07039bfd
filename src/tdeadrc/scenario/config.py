"""Validated configuration of a simulation scenario (pydantic v2).

A :class:`Scenario` is the whole experiment: simulation grid, reference, plant (with its
realisation switches and delay schedule), hysteresis, disturbances, metric definitions and
one or more :class:`Controller` entries.  Every interpretation choice of the paper is a
named option here, with the default that reproduces the paper.  Unknown keys and impossible
values are refused; :func:`format_errors` turns pydantic's report into one line per
problem that names the key, the value and the rule (helpers in
:mod:`tdeadrc.scenario.rules`).

The module is long because every field of a scenario is here with its default, its units
and the rules that tie it to the others, so that one file documents the whole format.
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
    ValidationError,
    model_validator,
)

from .rules import (
    NOT_NUMBERS,
    NUMERIC_FIELDS,
    brief,
    inv_square,
    key_part,
    numeric_fields,
    plain_numbers,
    refuse_non_number,
    rule,
    shown,
    square,
)

#: the four controllers of the paper plus linear ADRC (with and without TDE)
STRUCTURES = ("ADRC-DI", "PESO-ADRC", "TDE-ADRC", "TDE-PESO-ADRC", "LADRC", "TDE-LADRC")
Structure = Literal["ADRC-DI", "PESO-ADRC", "TDE-ADRC", "TDE-PESO-ADRC", "LADRC", "TDE-LADRC"]

#: the paper's plant G(s) = 2/(s²+3s+2) e^{-0.1 s} (Eq. 22)
PAPER_A = [[-3.0, 1.0], [-2.0, 0.0]]
PAPER_B = [0.0, 2.0]
PAPER_C = [1.0, 0.0]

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


class Simulation(_Model):
    """Fixed-step grid and run control."""

    dt: PositiveFloat = Field(0.001, description="step [s]")
    t_final: PositiveFloat = Field(20.0, description="run length [s]")
    divergence_bound: PositiveFloat = Field(
        1e3, description="|y| above this stops the run and marks it unstable")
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

    kind: Literal["step", "square", "sine", "noise"]
    amplitude: float = 1.0
    t_start: NonNegativeFloat = 0.0
    t_end: PositiveFloat | None = None
    period: PositiveFloat = 1.0
    frequency: PositiveFloat = 1.0
    phase: float = 0.0
    offset: float = 0.0
    std: NonNegativeFloat = 1.0
    seed: NonNegativeInt = 0

    @model_validator(mode="after")
    def _interval(self) -> "Signal":
        if self.t_end is not None and not self.t_end > self.t_start:
            raise rule("t_end", self.t_end, f"must be after t_start = {self.t_start}")
        return self


class Reference(_Model):
    """Reference input; the metrics take ``amplitude`` as the final value."""

    kind: Literal["step"] = "step"
    amplitude: float = 1.0
    t_start: NonNegativeFloat = 0.0

    @model_validator(mode="after")
    def _nonzero(self) -> "Reference":
        if self.amplitude == 0.0:
            raise ValueError("amplitude = 0: a step reference needs a non-zero amplitude")
        return self


class PlantModel(_Model):
    """A realisation given either as state space (A, B, C[, D]) or transfer function."""

    A: list[list[float]] | None = None
    B: list[float] | None = None
    C: list[float] | None = None
    D: float = 0.0
    num: list[float] | None = None
    den: list[float] | None = None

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
        if self.D != 0.0:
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
            return LTIPlant.from_ss(self.A, self.B, self.C, self.D, input_delay, output_delay,
                                    field)
        return LTIPlant.from_tf(self.num, self.den, input_delay, output_delay, field)


class Switch(PlantModel):
    """A realisation that takes over at time ``t``; the state vector is kept."""

    t: NonNegativeFloat


class DelayChange(_Model):
    """New plant delays from time ``t`` on, absolute [s] or as a multiple of the base delay."""

    t: NonNegativeFloat
    output_delay: NonNegativeFloat | None = None
    output_delay_scale: NonNegativeFloat | None = None
    input_delay: NonNegativeFloat | None = None
    input_delay_scale: NonNegativeFloat | None = None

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


class Plant(PlantModel):
    """The controlled plant; the paper's G(s) = 2/(s²+3s+2) with a 0.1 s output delay by default."""

    input_delay: NonNegativeFloat = 0.0
    output_delay: NonNegativeFloat = 0.1
    switches: list[Switch] = []
    delay_schedule: list[DelayChange] = []

    @model_validator(mode="before")
    @classmethod
    def _paper_default(cls, data: Any) -> Any:
        if isinstance(data, dict) and not any(k in data for k in ("A", "B", "C", "num", "den")):
            data = {**data, "A": PAPER_A, "B": PAPER_B, "C": PAPER_C}
        return data


class Hysteresis(_Model):
    """Duhem backlash-like hysteresis at the actuator (Eq. 1)."""

    enabled: bool = False
    gamma: PositiveFloat = 0.1
    alpha: float = 1.16
    beta: float = 0.35
    placement: Literal["series", "additive", "state"] = Field(
        "series", description="series: u_p = w(v); additive: u_p = v + w(v); "
                              "state: w enters the equation of plant state `state_index`")
    state_index: NonNegativeInt = 1
    method: Literal["exact", "euler"] = "exact"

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

    enabled: bool = False
    exp_cos_gain: float = 0.2
    state_index: NonNegativeInt = 1
    control_gain: float = 0.1
    square_amplitude: float = 0.2
    square_period: PositiveFloat = 16.0


class Disturbances(_Model):
    eq26: Eq26 = Eq26()
    input: list[Signal] = Field([], description="added to the plant input")
    output: list[Signal] = Field([], description="added to the measured output")


class TD(_Model):
    kind: Literal["han", "none"] = "han"
    r0: PositiveFloat = 100.0
    h0: PositiveFloat = 0.1


class NLSEF(_Model):
    """State error feedback: fhan (paper) or a linear PD (linear ADRC)."""

    kind: Literal["fhan", "linear"] = "fhan"
    c: PositiveFloat = 0.7645
    h1: PositiveFloat = 1.0831
    r: PositiveFloat = 56.0350
    kp: float | None = None
    kd: float | None = None
    omega_c: PositiveFloat | None = Field(None, description="linear: kp = ωc², kd = 2ωc")

    def pd_gains(self) -> tuple[float, float]:
        """``(kp, kd)`` of the linear law (for ``fhan``: its linear zone 1/h1², 2c/h1).

        IEEE arithmetic throughout: a gain out of the float range is ``inf`` or ``0``
        (validation refuses the settings that make one infinite).
        """
        if self.kind == "fhan":
            return inv_square(self.h1), 2.0 * self.c / self.h1
        if self.kp is not None and self.kd is not None:
            return self.kp, self.kd
        if self.omega_c is not None:
            return square(self.omega_c), 2.0 * self.omega_c
        return inv_square(self.h1), 2.0 * self.c / self.h1

    @model_validator(mode="after")
    def _pair(self) -> "NLSEF":
        if (self.kp is None) != (self.kd is None):
            raise ValueError("give both kp and kd, or neither")
        kp, kd = self.pd_gains()
        if not (math.isfinite(kp) and math.isfinite(kd)):
            if self.kind == "linear" and self.kp is None and self.omega_c is not None:
                raise rule("omega_c", self.omega_c, f"the gains kp = omega_c^2 = {kp:g} and "
                                                     f"kd = 2 omega_c = {kd:g} must be finite")
            raise rule("h1", self.h1, f"the linear-zone gains kp = 1/h1^2 = {kp:g} and "
                                       f"kd = 2c/h1 = {kd:g} (c = {self.c:g}) must be finite")
        return self


class ESO(_Model):
    """Extended state observer with delayed input (Eq. 9)."""

    kind: Literal["nonlinear", "linear"] = "nonlinear"
    beta01: PositiveFloat = 100.0
    beta02: PositiveFloat = 300.0
    beta03: PositiveFloat = 1000.0
    a2: Annotated[float, Field(gt=0.0, le=1.0)] = 0.5
    a3: Annotated[float, Field(gt=0.0, le=1.0)] = 0.25
    delta: PositiveFloat = 0.01
    omega_o: PositiveFloat | None = Field(None, description="linear: β = (3ωo, 3ωo², ωo³)")
    b0: PositiveFloat = 3.1303
    design_delay: NonNegativeFloat = Field(0.1, description="τd fed to the ESO [s]")
    input: Literal["u_A", "applied"] = "u_A"

    def gains(self) -> tuple[float, float, float, float, float]:
        """``(β01, β02, β03, a2, a3)`` in force (linear ESO: fal exponents 1)."""
        if self.kind == "linear":
            from ..blocks.eso import linear_eso_gains

            b = linear_eso_gains(self.omega_o) if self.omega_o else (
                self.beta01, self.beta02, self.beta03)
            return b[0], b[1], b[2], 1.0, 1.0
        return self.beta01, self.beta02, self.beta03, self.a2, self.a3

    @model_validator(mode="after")
    def _finite_gains(self) -> "ESO":
        if self.kind == "linear" and self.omega_o:
            try:
                ok = all(math.isfinite(g) for g in self.gains())
            except OverflowError:
                ok = False
            if not ok:
                raise rule("omega_o", self.omega_o, "the observer gains 3 omega_o, "
                                                     "3 omega_o^2, omega_o^3 must be finite")
        return self


class Law(_Model):
    kind: Literal["paper", "textbook"] = "paper"
    g0: float = 0.3097
    b0dc: float = 1.0314


class ESPO(_Model):
    """Predictor observer of PESO-ADRC (Eqs. 12-13)."""

    kind: Literal["model", "model_free"] = "model"
    omega_e: PositiveFloat = 3.0
    input: Literal["u_P", "applied"] = "u_P"
    discretization: Literal["zoh", "euler"] = "zoh"
    model: PlantModel | None = Field(None, description="nominal model; default: the plant's "
                                                       "initial realisation")


class TDE(_Model):
    kind: Literal["paper", "classical"] = "paper"
    eta: NonNegativeFloat = 0.001
    L: NonNegativeFloat = Field(0.001, description="estimation delay [s]")
    ydd: Literal["measured", "eso"] = "measured"


class Saturation(_Model):
    enabled: bool = False
    u_min: float = -1e6
    u_max: float = 1e6

    @model_validator(mode="after")
    def _order(self) -> "Saturation":
        if not self.u_min < self.u_max:
            raise ValueError(f"u_min = {self.u_min} must be less than u_max = {self.u_max}")
        return self


_LINEAR_DEFAULTS = {"td": {"kind": "none"}, "nlsef": {"kind": "linear", "omega_c": 2.0},
                    "eso": {"kind": "linear", "omega_o": 20.0, "design_delay": 0.0},
                    "law": {"kind": "textbook"}}


class Controller(_Model):
    """One controller of a scenario; ``structure`` picks the blocks, the rest sets them."""

    name: str = ""
    structure: Structure
    td: TD = TD()
    nlsef: NLSEF = NLSEF()
    eso: ESO = ESO()
    law: Law = Law()
    espo: ESPO = ESPO()
    tde: TDE = TDE()
    saturation: Saturation = Saturation()

    @model_validator(mode="before")
    @classmethod
    def _structure_defaults(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("structure") in ("LADRC", "TDE-LADRC"):
            data = dict(data)
            for block, defaults in _LINEAR_DEFAULTS.items():
                given = data.get(block) or {}
                if isinstance(given, dict):
                    data[block] = {**defaults, **given}
        return data

    @model_validator(mode="after")
    def _name(self) -> "Controller":
        if not self.name:
            # not through __setattr__: that would validate the model again
            self.__dict__["name"] = self.structure
        return self

    @property
    def uses_predictor(self) -> bool:
        return "PESO" in self.structure

    @property
    def uses_tde(self) -> bool:
        return self.structure.startswith("TDE")


class Metrics(_Model):
    """How the performance indices are measured (SPEC §13)."""

    horizon: PositiveFloat | None = Field(None, description="ITAE/IAE/ISE upper limit [s]; "
                                                            "default: t_final")
    band: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.02
    rise_low: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.1
    rise_high: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.9
    settling_from: NonNegativeFloat = 0.0
    settling_reference: Literal["reference", "final_value"] = Field(
        "reference", description="settle around the reference amplitude or around the "
                                 "response's last value (useful with a steady offset)")
    overshoot_windows: dict[str, tuple[NonNegativeFloat, NonNegativeFloat]] = Field(
        default_factory=dict, description="name -> (t0, t1) [s]; default {'overshoot': whole run}")

    @model_validator(mode="after")
    def _windows(self) -> "Metrics":
        if not self.rise_low < self.rise_high:
            raise ValueError(f"rise_low = {self.rise_low} must be below rise_high = "
                             f"{self.rise_high}")
        for name, (t0, t1) in self.overshoot_windows.items():
            if not t0 < t1:
                raise ValueError(f"overshoot_windows.{key_part(name)} = [{t0}, {t1}]: t0 "
                                 "must be < t1")
        return self


class Sweep(_Model):
    """Run every controller once per value of one configuration field."""

    path: str = Field(description="dotted field path, e.g. plant.output_delay")
    values: list[float] = Field(min_length=1)
    per_controller: dict[str, list[float]] = Field(
        default_factory=dict, description="controller name -> its own list of values")
    grid: dict[str, list[float] | str] = Field(
        default_factory=dict,
        description="further axes for `tdeadrc sweep` (full factorial with path/values): "
                    "field -> list of values, or 'a:b:n' (linear) / 'a:b:n:log'")


class Scenario(_Model):
    """A complete experiment: one plant and conditions, one or more controllers."""

    name: str
    description: str = ""
    experiment: str | None = Field(None, description="paper section this reproduces, e.g. 4.1")
    simulation: Simulation = Simulation()
    reference: Reference = Reference()
    plant: Plant = Plant()
    hysteresis: Hysteresis = Hysteresis()
    disturbance: Disturbances = Disturbances()
    metrics: Metrics = Metrics()
    controllers: list[Controller] = Field(min_length=1)
    sweep: Sweep | None = None

    @model_validator(mode="after")
    def _consistency(self) -> "Scenario":
        names = [c.name for c in self.controllers]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"controller names must be unique; repeated: {sorted(dup)}")
        self._times_in_run()
        if self.sweep is not None:
            for cname in self.sweep.per_controller:
                if cname not in names:
                    raise ValueError(f"sweep.per_controller: no controller named {cname!r} "
                                     f"(have {names})")
        return self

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
        for i, sw in enumerate(self.plant.switches):
            if sw.t > t_end:
                refuse(f"plant.switches[{i}].t", sw.t)
        for i, ch in enumerate(self.plant.delay_schedule):
            if ch.t > t_end:
                refuse(f"plant.delay_schedule[{i}].t", ch.t)
        for name, (t0, _) in self.metrics.overshoot_windows.items():
            if t0 > t_end:
                refuse(f"metrics.overshoot_windows.{key_part(name)}[0]", t0)
        for i, sg in enumerate(self.disturbance.input):
            if sg.t_start > t_end:
                refuse(f"disturbance.input[{i}].t_start", sg.t_start)
        for i, sg in enumerate(self.disturbance.output):
            if sg.t_start > t_end:
                refuse(f"disturbance.output[{i}].t_start", sg.t_start)

    def controller(self, name: str) -> Controller:
        """The controller called ``name`` (a clear error lists the ones there are)."""
        for c in self.controllers:
            if c.name == name:
                return c
        raise KeyError(f"controller {name!r} not in scenario {self.name!r}; "
                       f"have {[c.name for c in self.controllers]}")

    def overshoot_windows(self) -> dict[str, tuple[float, float]]:
        return dict(self.metrics.overshoot_windows) or {
            "overshoot": (0.0, self.simulation.t_final)}

    def horizon(self) -> float:
        return self.metrics.horizon if self.metrics.horizon is not None else \
            self.simulation.t_final


class LoopInput(_Model):
    """Sinusoidal hysteresis input ``v(t) = amplitude · sin(omega t)``."""

    amplitude: PositiveFloat = 3.0
    omega: PositiveFloat = Field(2.5, description="angular frequency [rad/s]")
    t_final: PositiveFloat = 10.0
    dt: PositiveFloat = 0.001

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

    kind: Literal["hysteresis-loop"]
    name: str
    description: str = ""
    experiment: str | None = None
    hysteresis: Hysteresis = Hysteresis(enabled=True, gamma=1.0)
    input: LoopInput = LoopInput()


class ConfigError(ValueError):
    """A scenario failed validation; the message has one line per problem."""


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + key_part(part)
    return out


def format_errors(err: ValidationError, source: str = "") -> str:
    """One line per problem: ``source: key.path = value: rule``."""
    lines = []
    for e in err.errors(include_url=False):
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and
                                              (p.startswith("function-") or p in STRUCTURES)))
        key = _loc(loc) or "(top level)"
        value = e.get("input")
        msg = e["msg"]
        if e["type"] == "field_rule":
            ctx = e["ctx"]
            sub = ctx["field"]
            if key == "(top level)":
                key = sub
            else:
                key += ("" if sub.startswith("[") else ".") + sub
            lines.append(f"{key} = {shown(ctx['value'])}: {ctx['rule']}")
        elif e["type"] == "extra_forbidden":
            lines.append(f"{key}: unknown key (value {brief(repr(value))})")
        elif e["type"] == "missing":
            lines.append(f"{key}: required key is missing")
        else:
            lines.append(f"{key} = {shown(value)}: {msg}")
    if not source.isprintable():
        source = repr(source)
    head = f"invalid scenario{' ' + source if source else ''}:"
    return head + "\n  " + "\n  ".join(lines)


def validate_scenario(data: dict, source: str = "") -> Scenario | HysteresisLoop:
    """Validate a raw mapping, raising :class:`ConfigError` with readable messages.

    A mapping with ``kind = "hysteresis-loop"`` validates as :class:`HysteresisLoop`,
    anything else as :class:`Scenario`.
    """
    try:
        if isinstance(data, dict) and data.get("kind") == "hysteresis-loop":
            return HysteresisLoop.model_validate(data)
        return Scenario.model_validate(data)
    except ValidationError as e:
        raise ConfigError(format_errors(e, source)) from None
