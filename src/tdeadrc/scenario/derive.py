"""Derived defaults: every value a controller leaves out, computed from what is given.

A user sets a controller from what is known about the plant: the input gain ``eso.b0``,
the controller bandwidth ``nlsef.omega_c`` and the observer bandwidth ``eso.omega_o``
(default ``5 ωc``), and possibly the design delay.  :func:`resolve_controllers` fills in
the rest when a :class:`~tdeadrc.scenario.config.Scenario` is validated, so that the
nonlinear blocks in their linear zones are exactly the linear (bandwidth) design; the
The user guide's "TDE-ADRC on your plant" is the user's side of the same rules.  A value given
explicitly always wins; a gain that contradicts a given bandwidth is refused.  Filled
values are not marked as given (:meth:`~tdeadrc.scenario.config.Scenario.given` leaves
them out), and each derived one is recorded with its formula and sources
(:meth:`~tdeadrc.scenario.config.Controller.derived`), so that a changed source derives it
again and the batch runner knows which fields others follow.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel

from ..blocks.eso import linear_eso_gains, linear_eso_gains_n
from .config import ESPO, TDE, Controller

if TYPE_CHECKING:
    from .config import Scenario

#: ``eso.omega_o = OMEGA_O_PER_OMEGA_C · nlsef.omega_c`` when no observer bandwidth is given
OMEGA_O_PER_OMEGA_C = 5.0
#: ``espo.omega_e = ωo / OMEGA_O_PER_OMEGA_E`` when the predictor bandwidth is not given
OMEGA_O_PER_OMEGA_E = 5.0
#: the fhan blocks (NLSEF, TD) stay linear for errors up to this many reference amplitudes
LINEAR_ZONE_STEPS = 10.0
#: the ESO's fal linear zone δ as a fraction of the reference amplitude
DELTA_PER_AMPLITUDE = 0.01
#: default fal exponents of the ESO's equations of z2, z3, z4 (Han: a_i = 1/2^(i-1))
ESO_FAL_EXPONENTS = (0.5, 0.25, 0.125)
#: default exponents of the fal NLSEF on e1, e2, e3 (Han: α1 < 1 < α2)
NLSEF_FAL_EXPONENTS = (0.75, 1.5, 1.5)
#: fal NLSEF linear zone: a tenth of the reference amplitude
NLSEF_DELTA_PER_AMPLITUDE = 0.1


def _pow(x: float, p: float) -> float:
    """``x**p`` as IEEE arithmetic gives it: ``inf`` where Python raises ``OverflowError``
    (identical to ``x**p`` wherever that has a value)."""
    try:
        return x**p
    except OverflowError:
        return math.inf
    except ZeroDivisionError:      # 0.0 ** negative
        return math.inf


def _div(a: float, b: float) -> float:
    """``a / b`` as IEEE arithmetic gives it (``±inf`` or ``nan`` for ``b = 0``)."""
    try:
        return a / b
    except ZeroDivisionError:
        return math.nan if a == 0.0 else math.copysign(math.inf, a) * math.copysign(1.0, b)


def _fill(model: BaseModel, name: str, value: Any) -> None:
    """Set a derived or default value without marking the field as given by the user.

    The field stays out of ``model_fields_set``, so ``model_dump(exclude_unset=True)``
    (:meth:`Scenario.given`) returns exactly what was given and a changed source is
    derived again when the scenario is re-validated.
    """
    model.__dict__[name] = value


def _sources(ctrl: Controller, *paths: str) -> tuple[str, ...]:
    """``paths`` and, for those that are themselves derived, their sources (transitively)."""
    out: list[str] = []
    for p in paths:
        if p not in out:
            out.append(p)
        for q in ctrl._derived.get(p, ("", ()))[1]:
            if q not in out:
                out.append(q)
    return tuple(out)


def _b0_hint(scn: "Scenario", ctrl: Controller) -> str:
    """For an LTI plant: what its Markov parameters suggest for b0 (the user guide's recipe)."""
    try:
        p = scn.plant.lti(field="plant")
    except Exception:  # the plant's own error is reported where it is compiled
        return ""
    scale = max(1.0, float(np.abs(p.A).max()), float(np.abs(p.B).max()),
                float(np.abs(p.C).max()))
    cb = float(p.C @ p.B)
    cab = float(p.C @ p.A @ p.B)
    tol = 1e-12 * scale**3
    if abs(cb) > tol:
        return (f"; the plant has relative degree 1 (C·B = {cb:.6g}): for K/(Ts+1)·e^(-τs) "
                "use b0 = 2K/(Tτ) and eso.design_delay = τ/2 (user guide, 'TDE-ADRC on your "
                "plant')")
    if abs(cab) > tol:
        tde = (f"; TDE structures with the paper's TDE law: 2·C·A·B = {2 * cab:.6g}"
               if ctrl.uses_tde else "")
        return f"; for this plant (relative degree 2) C·A·B = {cab:.6g}{tde}"
    return ("; the plant has relative degree 3 or more: reduce it to a second-order model "
            "plus delay (user guide, 'TDE-ADRC on your plant')")


def resolve_controllers(scn: "Scenario") -> list[str]:
    """Fill every value a controller of ``scn`` leaves out; return the problems found.

    Derived defaults (documented in the user guide, "TDE-ADRC on your plant"), with ``A`` the
    reference amplitude and ``s`` the law's scale (1 textbook, ``1/b0`` paper):

    ============== =========================================================
    law (paper)    ``b0dc = 1``, ``g0 = 1/(b0·b0dc)``
    nlsef fhan     ``h1 = 1/(ωc √s)``, ``c = √s``, ``r = 10·|A|/h1²``
    nlsef linear   ``kp = s ωc²``, ``kd = 2 s ωc``; order 1 ``kp = s ωc``, ``kd = 0``;
                   order 3 ``kp = s ωc³``, ``kd = 3 s ωc²``, ``kdd = 3 s ωc``
    nlsef fal      gains as linear; ``α = (0.75, 1.5, 1.5)``, ``δ = |A|/10``
    eso            ``ωo = 5 ωc``; nonlinear ``β01 = 3ωo``, ``β02 = 3ωo² δ^(1−a2)``,
                   ``β03 = ωo³ δ^(1−a3)``, ``δ = |A|/100``, ``a2 = 0.5``, ``a3 = 0.25``;
                   linear ``β = (3ωo, 3ωo², ωo³)``; order 1 ``(2ωo, ωo²)``, order 3
                   ``(4ωo, 6ωo², 4ωo³, ωo⁴)``, ``a4 = 0.125`` (nonlinear: times
                   ``δ^(1−a_i)``);
                   ``design_delay = plant.input_delay + plant.output_delay``
    td han         ``h0 = 1/ωc``, ``r0 = 10·|A|/h0²``
    espo           ``ωe = ωo/5`` (``ωo = β01/3`` when only the gains are given)
    sample_time    ``Ts = simulation.dt``
    tde            ``L = Ts``; ``η = 0`` (paper law) or ``1/b0`` (classical)
    ============== =========================================================

    Values are filled in without marking them as given (:meth:`Scenario.given` leaves
    them out), and each derived one is recorded in :meth:`Controller.derived`.
    """
    problems: list[str] = []
    amp = scn.reference_scale()
    for i, ctrl in enumerate(scn.controllers):
        try:
            found = _resolve_one(scn, i, ctrl, amp)
        except ArithmeticError:
            # Python floats raise where IEEE arithmetic would give inf or 0 (ωo³ past
            # 1e308, 1/h1² when h1² underflows): such settings have no usable gains
            found = [f"controllers[{i}]: the derived gains are out of the float range "
                     f"({_extremes(ctrl)}); use settings of an ordinary size"]
        problems += found or _not_finite(i, ctrl)
    return problems


def _extremes(ctrl: Controller) -> str:
    """The given settings the gains are computed from, for a message."""
    out = []
    for block, names in (("nlsef", ("omega_c", "h1", "c", "kp", "kd")),
                         ("eso", ("omega_o", "b0", "delta", "beta01", "beta02", "beta03")),
                         ("td", ("h0",))):
        model = getattr(ctrl, block)
        for n in names:
            if n in model.model_fields_set and getattr(model, n) is not None:
                out.append(f"{block}.{n} = {getattr(model, n)!r}")
    return ", ".join(out) or "defaults"


def _value(ctrl: Controller, path: str) -> Any:
    block, field = path.split(".", 1)
    model = getattr(ctrl, block, None)
    return getattr(model, field, None) if isinstance(model, BaseModel) else None


def _not_finite(i: int, ctrl: Controller) -> list[str]:
    """A problem line for the first gain in force that is not a finite number: a derived
    value (named with the given values it came from) or a linear-zone gain."""
    where = f"controllers[{i}]"
    for path, (formula, sources) in ctrl._derived.items():
        v = _value(ctrl, path)
        if isinstance(v, float) and not math.isfinite(v):
            given = [f"{p} = {_value(ctrl, p)!r}" for p in sources
                     if p not in ctrl._derived and isinstance(_value(ctrl, p), float)]
            return [f"{where}.{path} = {v!r}: derived as {formula}"
                    f"{' from ' + ', '.join(given) if given else ''}; it must be finite: "
                    "use settings of an ordinary size"]
    if ctrl.is_pid:
        return []
    nl, eso = ctrl.nlsef, ctrl.eso
    kp, kd = nl.pd_gains(eso.order)
    if not (math.isfinite(kp) and math.isfinite(kd)):
        key = "h1" if nl.kind == "fhan" or nl.kp is None else "kp"
        return [f"{where}.nlsef.{key} = {getattr(nl, key)!r}: the linear-zone gains kp = "
                f"{kp:g}, kd = {kd:g} must be finite"]
    if eso.kind == "nonlinear" and not all(math.isfinite(g) for g in _zone_gains(eso)):
        return [f"{where}.eso.delta = {eso.delta!r}: the linear-zone gains "
                "beta0i·delta^(ai−1) must be finite"]
    return []


def _zone_gains(eso) -> tuple[float, ...]:
    try:
        return eso.linear_zone_gains()
    except ArithmeticError:
        return (math.inf,)


def _resolve_one(scn: "Scenario", i: int, ctrl: Controller, amp: float) -> list[str]:
    where = f"controllers[{i}]"
    problems: list[str] = []
    ctrl._derived = dict(ctrl._derived)   # a controller validated before keeps its record

    def put(block: BaseModel, bname: str, field: str, value: float, formula: str,
            *sources: str) -> None:
        _fill(block, field, value)
        ctrl._derived[f"{bname}.{field}"] = (formula, _sources(ctrl, *sources))

    def given(block: BaseModel, field: str) -> bool:
        return field in block.model_fields_set and getattr(block, field) is not None

    # controller sample time: a whole number of simulation steps (every structure)
    dt = scn.simulation.dt
    if ctrl.sample_time is None:
        _fill(ctrl, "sample_time", dt)   # Ts = dt: today's loop (not marked as given)
    else:
        ratio = ctrl.sample_time / dt
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            problems.append(f"{where}.sample_time = {ctrl.sample_time!r}: must be a whole "
                            f"multiple of simulation.dt = {dt!r} (it is {ratio:.6g} steps)")
            return problems
    if ctrl.is_pid:
        return problems      # PID family: its gains are given, nothing to derive
    eso, nl, law, td = ctrl.eso, ctrl.nlsef, ctrl.law, ctrl.td
    if eso.b0 is None:
        problems.append(f"{where}.eso.b0: required key is missing (the input gain b0 of "
                        f"y'' = f + b0·u){_b0_hint(scn, ctrl)}")
        return problems
    b0 = eso.b0

    # control law: its scale s says in which units the feedback u0 is
    if law.kind == "paper":
        if law.b0dc is None:
            put(law, "law", "b0dc", 1.0, "1")
        if law.g0 is None:
            put(law, "law", "g0", _div(1.0, b0 * law.b0dc), "1/(eso.b0·law.b0dc)", "eso.b0",
                "law.b0dc")
        s, s_text, s_src = 1.0 / b0, "/eso.b0", ("eso.b0", "law.kind")
        if b0 < 0.0 and (nl.omega_c is not None and nl.kind == "fhan"):
            problems.append(f"{where}.eso.b0 = {b0!r}: the paper law's fhan gains are derived "
                            "for b0 > 0; give nlsef.h1 and nlsef.c, or use law.kind = "
                            "'textbook'")
            return problems
    else:
        s, s_text, s_src = 1.0, "", ("law.kind",)

    # state error feedback
    wc = nl.omega_c
    if nl.kind == "fhan":
        if wc is None and (nl.h1 is None or nl.c is None):
            missing = "h1" if nl.h1 is None else "c"
            problems.append(f"{where}.nlsef.omega_c: required key is missing (the controller "
                            f"bandwidth ωc [rad/s]; or give nlsef.h1 and nlsef.c; {missing} "
                            "is not given)")
            return problems
        if wc is not None:
            h1 = _div(1.0, wc * math.sqrt(s))
            if nl.h1 is None:
                put(nl, "nlsef", "h1", h1, "sqrt(eso.b0)/nlsef.omega_c" if s_text else
                    "1/nlsef.omega_c", "nlsef.omega_c", *s_src)
            elif given(nl, "h1") and given(nl, "omega_c") and nl.h1 != h1:
                problems.append(f"{where}.nlsef.h1 = {nl.h1!r} contradicts nlsef.omega_c = "
                                f"{wc!r} (which gives h1 = {h1!r}); give one of them")
            if nl.c is None:
                put(nl, "nlsef", "c", math.sqrt(s), "1/sqrt(eso.b0) (critical damping)"
                    if s_text else "1 (critical damping)", *s_src)
        if nl.r is None:
            put(nl, "nlsef", "r", _div(LINEAR_ZONE_STEPS * amp, _pow(nl.h1, 2)),
                "10·|reference.amplitude|/nlsef.h1²", "nlsef.h1", "reference.amplitude")
    else:
        if wc is None and nl.kp is None:
            problems.append(f"{where}.nlsef.omega_c: required key is missing (the controller "
                            "bandwidth ωc [rad/s]; or give nlsef.kp and nlsef.kd)")
            return problems
        n = eso.order
        if n == 3 and wc is None and nl.kdd is None:
            problems.append(f"{where}.nlsef.kdd: required key is missing (eso.order = 3 feeds "
                            "back e3; give nlsef.omega_c or nlsef.kdd)")
            return problems
        if wc is not None:
            # bandwidth tuning: the closed loop's poles at −ωc, (σ + ωc)^n
            if n == 1:      # u = (ωc (r − z1) − z2)/b0
                kp, kd, kdd = s * wc, 0.0, None
                texts = (f"nlsef.omega_c{s_text}", "0 (first order)", "")
            elif n == 2:
                kp, kd, kdd = s * _pow(wc, 2), 2.0 * s * wc, None
                texts = (f"nlsef.omega_c²{s_text}", f"2·nlsef.omega_c{s_text}", "")
            else:
                kp, kd, kdd = s * _pow(wc, 3), 3.0 * s * _pow(wc, 2), 3.0 * s * wc
                texts = (f"nlsef.omega_c³{s_text}", f"3·nlsef.omega_c²{s_text}",
                         f"3·nlsef.omega_c{s_text}")
            if nl.kp is None:
                put(nl, "nlsef", "kp", kp, texts[0], "nlsef.omega_c", "eso.order", *s_src)
                put(nl, "nlsef", "kd", kd, texts[1], "nlsef.omega_c", "eso.order", *s_src)
            elif given(nl, "omega_c") and (nl.kp != kp or nl.kd != kd):
                problems.append(f"{where}.nlsef.kp, kd = {nl.kp!r}, {nl.kd!r} contradict "
                                f"nlsef.omega_c = {wc!r} (which gives kp, kd = {kp!r}, "
                                f"{kd!r}); give one of them")
            if kdd is not None:
                if nl.kdd is None:
                    put(nl, "nlsef", "kdd", kdd, texts[2], "nlsef.omega_c", "eso.order",
                        *s_src)
                elif given(nl, "omega_c") and nl.kdd != kdd:
                    problems.append(f"{where}.nlsef.kdd = {nl.kdd!r} contradicts "
                                    f"nlsef.omega_c = {wc!r} (which gives kdd = {kdd!r}); "
                                    "give one of them")
        if nl.kind == "fal":
            for name, value in zip(("alpha1", "alpha2", "alpha3")[:n], NLSEF_FAL_EXPONENTS):
                if getattr(nl, name) is None:
                    _fill(nl, name, value)
            if nl.delta is None:
                put(nl, "nlsef", "delta", NLSEF_DELTA_PER_AMPLITUDE * amp,
                    "|reference.amplitude|/10", "reference.amplitude")

    # extended state observer (n + 1 states)
    n = eso.order
    betas = ("beta01", "beta02", "beta03", "beta04")[:n + 1]
    exps = ("a2", "a3", "a4")[:n]
    nonlinear = eso.kind == "nonlinear"
    if nonlinear:
        for a, value in zip(exps, ESO_FAL_EXPONENTS):   # Han's a_i = 1/2^(i-1)
            if getattr(eso, a) is None:
                _fill(eso, a, value)
        if eso.delta is None:
            put(eso, "eso", "delta", DELTA_PER_AMPLITUDE * amp, "|reference.amplitude|/100",
                "reference.amplitude")
    wo = eso.omega_o
    if any(getattr(eso, b) is None for b in betas):
        if wo is None:
            if wc is None:
                missing = next(b for b in betas if getattr(eso, b) is None)
                problems.append(f"{where}.eso.omega_o: required key is missing (the observer "
                                "bandwidth ωo [rad/s]; or give nlsef.omega_c for ωo = 5·ωc, "
                                f"or eso.beta01..03; {missing} is not given)")
                return problems
            wo = OMEGA_O_PER_OMEGA_C * wc
            put(eso, "eso", "omega_o", wo, "5·nlsef.omega_c", "nlsef.omega_c")
    if wo is not None:
        if n == 2 and nonlinear:
            want = (3.0 * wo, 3.0 * _pow(wo, 2) * _pow(eso.delta, 1.0 - eso.a2),
                    _pow(wo, 3) * _pow(eso.delta, 1.0 - eso.a3))
            text = ("3·eso.omega_o", "3·eso.omega_o²·eso.delta^(1-eso.a2)",
                    "eso.omega_o³·eso.delta^(1-eso.a3)")
            srcs = ("eso.omega_o", "eso.delta", "eso.a2", "eso.a3")
        elif n == 2:
            try:
                want = linear_eso_gains(wo)
            except OverflowError:       # ωo² or ωo³ past the float range
                want = (3.0 * wo, 3.0 * _pow(wo, 2), _pow(wo, 3))
            text = ("3·eso.omega_o", "3·eso.omega_o²", "eso.omega_o³")
            srcs = ("eso.omega_o",)
        else:
            # binomial coefficients of (s + ωo)^(n+1), nonlinear ones scaled by δ^(1−a_i)
            try:
                want = list(linear_eso_gains_n(wo, n))
            except OverflowError:       # a power of ωo past the float range
                want = [math.comb(n + 1, i) * _pow(wo, i) for i in range(1, n + 2)]
            coef = ("2", "") if n == 1 else ("4", "6", "4", "")
            text = [f"{c}{'·' if c else ''}eso.omega_o{p}"
                    for c, p in zip(coef, ("", "²", "³", "⁴"))]
            srcs = ("eso.omega_o", "eso.order")
            if nonlinear:
                for j, a in enumerate(exps, start=1):
                    want[j] = want[j] * _pow(eso.delta, 1.0 - getattr(eso, a))
                    text[j] += f"·eso.delta^(1-eso.{a})"
                srcs += ("eso.delta",) + exps
        for b, w, t in zip(betas, want, text):
            if getattr(eso, b) is None:
                put(eso, "eso", b, w, t, *srcs)
            elif given(eso, b) and given(eso, "omega_o") and getattr(eso, b) != w:
                problems.append(f"{where}.eso.{b} = {getattr(eso, b)!r} contradicts "
                                f"eso.omega_o = {wo!r} (which gives {b} = {t} = {w!r}); give "
                                "one of them")
    if eso.discretization == "zoh" and eso.omega_o is None:
        problems.append(f"{where}.eso.omega_o: required key is missing (eso.discretization "
                        "= 'zoh' places the observer poles at e^(-ωo·Ts))")
        return problems
    if eso.design_delay is None:
        put(eso, "eso", "design_delay", scn.plant.input_delay + scn.plant.output_delay,
            "plant.input_delay + plant.output_delay", "plant.input_delay",
            "plant.output_delay")

    # tracking differentiator
    if td.kind == "han":
        if td.h0 is None:
            if wc is None:
                problems.append(f"{where}.td.h0: required key is missing (or give "
                                "nlsef.omega_c for h0 = 1/ωc)")
                return problems
            put(td, "td", "h0", 1.0 / wc, "1/nlsef.omega_c", "nlsef.omega_c")
        if td.r0 is None:
            put(td, "td", "r0", _div(LINEAR_ZONE_STEPS * amp, _pow(td.h0, 2)),
                "10·|reference.amplitude|/td.h0²", "td.h0", "reference.amplitude")

    # predictor observer
    if ctrl.uses_predictor:
        if ctrl.espo is None:
            _fill(ctrl, "espo", ESPO())
        if ctrl.espo.omega_e is None:
            if eso.omega_o is not None:
                put(ctrl.espo, "espo", "omega_e", eso.omega_o / OMEGA_O_PER_OMEGA_E,
                    "eso.omega_o/5", "eso.omega_o")
            else:
                # β01 = (n + 1) ωo
                put(ctrl.espo, "espo", "omega_e",
                    eso.beta01 / ((eso.order + 1.0) * OMEGA_O_PER_OMEGA_E),
                    f"eso.beta01/{5 * (eso.order + 1)}", "eso.beta01",
                    *(("eso.order",) if eso.order != 2 else ()))

    # time-delay estimation
    if ctrl.uses_tde:
        if ctrl.tde is None:
            _fill(ctrl, "tde", TDE())
        tde = ctrl.tde
        if tde.L is None:
            put(tde, "tde", "L", ctrl.sample_time, "sample_time", "sample_time")
        if tde.eta is None:
            if tde.kind == "classical":
                put(tde, "tde", "eta", 1.0 / b0, "1/eso.b0", "eso.b0", "tde.kind")
            else:
                put(tde, "tde", "eta", 0.0, "0 (no ÿ term)", "tde.kind")
    return problems
