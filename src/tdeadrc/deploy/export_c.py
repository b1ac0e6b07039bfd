"""C99 export of a configured controller: ``<prefix>.h``, ``<prefix>.c`` and a replay harness.

:func:`export_c` writes the controller sample of the closed loop
(:func:`tdeadrc.sim.controller.controller_step`, SPEC §11 steps 2–8) for one controller of a
scenario as a self-contained C99 module: a ``<prefix>_params`` struct holding the tuned
values (one comment per field, with its unit and scenario key), a ``<prefix>_state`` struct
with ring buffers sized at export time from the delays, and
``<prefix>_init / _set_params / _reset / _step / _step_applied``.  No dynamic memory, no
global state, no recursion, only ``<math.h>`` and ``<stdint.h>``.  ``<prefix>_replay.c``
reads a recorded ``(t, r, y)`` trace and prints the commands, so a user can check a build
against the simulation on their own toolchain.

Exactness.  The C code performs the simulation's floating-point operations in the same
order, so a double-precision build without FMA contraction (``-ffp-contract=off``, GCC's
default under ``-std=c99``) returns the simulation's commands bit for bit (the test suite
replays every structure).  Structural choices (TD kind, feedback, law, ESO input, predictor,
TDE kind and ``ÿ`` source, saturation and anti-windup) are resolved at export time: the
code for options not configured is left out, not switched off at run time.

Families.  Each controller family is one pair of C templates in ``c_templates/`` plus a
function that turns ``(scenario, controller)`` into the template's flags and values
(:class:`CFamily`, :func:`register_family`); the ADRC family covers every second-order
ADRC structure, the PID family ``PID``, ``SP-PID`` and ``FSP-PID``
(:func:`tdeadrc.sim.controller.pid_step`).
A structure without a family, or a configuration option the family was not written for
(an option value it does not know, or a field it does not know set away from its
default), is refused by name with :class:`ExportError`: the exporter never emits code
that computes something else than the simulation.
The module is long because each family's context (its accepted options, parameter
table and configuration summary) sits next to the shared renderer and option checker.

Reset.  ``<prefix>_reset(s, y0)`` zeroes every state and history and makes ``y0`` the
output origin: the controller then computes what the simulation computes from its zero
state for ``r − y0`` and ``y − y0`` (so ``reset(s, 0)`` is the simulation's start).
"""

from __future__ import annotations

import math
import re
import textwrap
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from ..blocks import eso as eso_mod
from ..blocks import espo as espo_mod
from ..blocks import nlsef as nlsef_mod
from ..blocks import td as td_mod
from ..blocks import tde as tde_mod
from ..output.files import write_text
from ..scenario.config import Controller, Scenario
from ..sim.build import CompileError, compile_run
from ..sim import controller as ctrl_mod
from ..blocks import pid as pid_mod
from ..sim.controller import controller_rings
from .sample import INPUT_LIMIT, guard_settings
from ..sim.layout import (F_A2, F_A3, F_B0, F_B01, F_B02, F_B03, F_B0DC, F_C, F_DELTA, F_TS,
                     F_ETA, F_G0, F_H0, F_H1, F_KD, F_KP, F_R, F_R0, F_RATE, F_UMAX, F_UMIN,
                     I_AW, I_ESO_IN, I_ESPO_IN, I_LAW, I_ND, I_NL, I_NLSEF, I_NP, I_PESO,
                     I_SAT, I_TD, I_TDE, I_YDD)
from ..sim.layout import (F_PAW, F_PB, F_PC, F_PKD, F_PKI, F_PKP, F_PTF, F_SLR, F_STF, I_PAW,
                     I_PID, I_REFD, I_SN)


class ExportError(CompileError):
    """The controller (or one of its options) cannot be exported as C."""


#: largest finite float (a parameter beyond it does not fit a ``--float`` export)
_FLT_MAX = 3.4028234663852886e38
#: smallest normal float
_FLT_MIN = 1.1754943508222875e-38

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split())
_PREFIX_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_PREFIX_MAX = 40


@dataclass(frozen=True)
class CExport:
    """Paths of the files :func:`export_c` wrote."""

    header: Path
    source: Path
    replay: Path

    def __iter__(self):
        return iter((self.header, self.source, self.replay))


@dataclass(frozen=True)
class CFamily:
    """One family of controllers exported from one pair of C templates.

    Attributes
    ----------
    name : str
        Family name (used in messages).
    structures : tuple of str
        Controller structures it exports.
    header, source : str
        Template file names in ``tdeadrc/deploy/c_templates/``.
    context : callable
        ``context(scenario, controller, single) -> (flags, values)``: the template's
        ``//@if`` flags and ``@{name}`` substitutions (raises :class:`ExportError` for an
        option it cannot export).  Every family provides the API the replay harness
        calls: ``<prefix>_state``, ``_params``, ``_default_params``, ``_init``, ``_step``,
        ``_step_applied``, ``<PREFIX>_DT`` and the ``u`` field of the state.
    """

    name: str
    structures: tuple[str, ...]
    header: str
    source: str
    context: Callable[[Scenario, Controller, bool], tuple[dict[str, bool], dict[str, str]]]


#: structure -> family
FAMILIES: dict[str, CFamily] = {}


def _add_limits(add) -> None:
    """The actuator limits' rows of a parameter table (both families use the same)."""
    add("u_min", F_UMIN, "actuator lower limit [u]", "saturation.u_min")
    add("u_max", F_UMAX, "actuator upper limit [u]", "saturation.u_max")
    add("rate_max", F_RATE, "actuator rate limit [u/s] (INFINITY: none)",
        "saturation.rate_max")


def register_family(family: CFamily) -> None:
    """Make ``family`` the exporter of each of its structures."""
    for s in family.structures:
        FAMILIES[s] = family


# ---- public entry point -----------------------------------------------------------------

def export_c(scenario: Scenario, controller: str | Controller, out_dir, prefix: str = "ctrl",
             single: bool = False, on_bad_input: str = "hold", u_safe: float | None = None,
             input_limit: float = INPUT_LIMIT) -> CExport:
    """Write ``controller`` of ``scenario`` as C99: ``<prefix>.h``, ``<prefix>.c``, ``<prefix>_replay.c``.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario; its simulation step, delays and plant (for a model-based
        predictor) fix the discretisation.  Plant-side settings (hysteresis,
        disturbances, switches after the start) do not enter the controller.
    controller : str or Controller
        Controller name in the scenario, or a controller object.
    out_dir : path-like
        Folder to write into (created if missing); files are written atomically.
    prefix : str
        C identifier prefixing every exported name and the file names.
    single : bool
        Emit single precision (``float``) for microcontrollers instead of ``double``.
        Over a replayed trace its commands drift from the double ones as the
        controller's integral action accumulates float rounding: of the order of 5e-5 of
        max ``|u|`` after 3,000 samples, 6e-4 to 3.3e-3 after the full 40 s (40,000 samples)
        of the Section 4.4 run (1.43e-3 for its TDE-PESO-ADRC, 3.3e-3 for PESO-ADRC).
    on_bad_input, u_safe, input_limit
        The bad-input guard, as in :class:`~tdeadrc.deploy.realtime.RealTimeController`
        (checked by the same :func:`~tdeadrc.deploy.realtime.guard_settings`); they become
        the defaults of the ``on_bad_input``, ``u_safe`` and ``input_limit`` parameters.

    Returns
    -------
    CExport
        The three paths.

    Raises
    ------
    ExportError
        Bad prefix, a structure without a C template, or an option the template does not
        implement (named in the message).
    """
    _check_prefix(prefix)
    if not isinstance(scenario, Scenario):
        raise ExportError(f"scenario {getattr(scenario, 'name', scenario)!r}: not a closed-loop "
                          "scenario; there is no controller to export")
    ctrl = scenario.controller(controller) if isinstance(controller, str) else controller
    family = FAMILIES.get(ctrl.structure)
    if family is None:
        raise ExportError(f"controller {ctrl.name!r}: structure = {ctrl.structure!r} has no C "
                          f"export (supported: {', '.join(sorted(FAMILIES))})")
    code, safe, limit = guard_settings(scenario, ctrl, on_bad_input, u_safe, input_limit)
    flags, values = family.context(scenario, ctrl, single)
    values = {**values, **_guard_values(code, safe, limit, single), "prefix": prefix, "PREFIX": prefix.upper(),
              "structure": _comment_text(ctrl.structure),
              "controller": _comment_text(ctrl.name), "scenario": _comment_text(scenario.name),
              "precision": "single" if single else "double",
              "real": "float" if single else "double"}
    # values may themselves name the prefix (e.g. array sizes in the parameter struct)
    values = {k: _SUBST.sub(lambda m: values.get(m.group(1), m.group(0)), v)
              for k, v in values.items()}
    flags = {**flags, "single": single}
    for key, name in (("guard_defs", "guard_defs.h.in"), ("guard_api", "guard_api.h.in"),
                      ("guard_c", "guard.c.in")):
        values[key] = render(_template(name), flags, values, name).rstrip("\n")
    out = Path(out_dir)
    texts = {f"{prefix}.h": _template(family.header), f"{prefix}.c": _template(family.source),
             f"{prefix}_replay.c": _template("replay.c.in")}
    rendered = {name: render(text, flags, values, name) for name, text in texts.items()}
    paths = [write_text(out / name, text) for name, text in rendered.items()]
    return CExport(*paths)


def _guard_values(code: int, safe: float, limit: float, single: bool) -> dict[str, str]:
    """The guard's parameter fields, defaults, state fields and reset lines (every family
    has the same; the code is ``guard.c.in``)."""
    policy = ("@{PREFIX}_HOLD", "@{PREFIX}_SAFE", "@{PREFIX}_RAISE")[code]
    return {
        "guard_fields": (
            "    /* bad-input policy: @{PREFIX}_HOLD, @{PREFIX}_SAFE or @{PREFIX}_RAISE (see "
            "\"Bad input\") */\n    int on_bad_input;\n"
            "    /* fallback output [u]: under SAFE and RAISE, and under HOLD before the "
            "first good sample */\n    @{prefix}_real u_safe;\n"
            "    /* largest |r|, |y| [y] and |u_applied| [u] accepted */\n"
            "    @{prefix}_real input_limit;"),
        "guard_defaults": (f"    .on_bad_input = {policy},\n"
                           f"    .u_safe = {c_literal(safe, single, 'u_safe')},\n"
                           f"    .input_limit = {c_literal(limit, single, 'input_limit')},"),
        "guard_state": (
            "    /* the bad-input guard: status word of the last sample, samples rejected "
            "since\n     * the reset, state lost (latched until reset), the value held "
            "[u] */\n    uint32_t status;\n    uint32_t faults;\n    int lost;\n"
            "    @{prefix}_real u_hold;"),
        "guard_reset": ("    s->status = 0u;\n    s->faults = 0u;\n    s->lost = 0;\n"
                        "    s->u_hold = s->p.u_safe;"),
    }


def _check_prefix(prefix: str) -> None:
    if not isinstance(prefix, str) or not _PREFIX_RE.match(prefix):
        raise ExportError(f"prefix = {prefix!r}: must be a C identifier (a letter, then "
                          "letters, digits or underscores)")
    if prefix in _C_KEYWORDS:
        raise ExportError(f"prefix = {prefix!r}: is a C keyword")
    if len(prefix) > _PREFIX_MAX:
        raise ExportError(f"prefix = {prefix!r}: at most {_PREFIX_MAX} characters")


def _comment_text(s: str) -> str:
    """``s`` made safe inside a C comment or string, whatever the compiler's warnings:
    printable ASCII; no ``*/`` (ends the comment) or ``/*`` (``-Wcomment``); no
    backslash (a line splice) and no ``??`` (C99 trigraphs, ``??/`` is a backslash)."""
    s = "".join(ch if 32 <= ord(ch) < 127 else "?" for ch in s)
    s = s.replace('"', "'").replace("\\", "/")
    while "/*" in s or "*/" in s or "??" in s:
        s = s.replace("/*", "/ *").replace("*/", "* /").replace("??", "? ?")
    return s


def _template(name: str) -> str:
    return resources.files("tdeadrc.deploy").joinpath("c_templates", name).read_text("utf-8")


# ---- template rendering -----------------------------------------------------------------

_SUBST = re.compile(r"@\{([A-Za-z_][A-Za-z0-9_]*)\}")


def render(text: str, flags: dict[str, bool], values: dict[str, str], name: str = "template"
           ) -> str:
    """Expand a C template.

    Lines ``//@if FLAG`` / ``//@if !FLAG``, ``//@else`` and ``//@endif`` (nestable) keep
    or drop the lines between them; ``@{name}`` is replaced by ``values[name]``.  An
    unknown flag or value, or unbalanced directives, raise ``RuntimeError`` (a template
    bug, not bad input).
    """
    out: list[str] = []
    stack: list[tuple[bool, bool]] = []     # (enclosing active, this branch active)
    active = True
    for lineno, line in enumerate(text.splitlines(keepends=True), 1):
        stripped = line.strip()
        if stripped.startswith("//@"):
            word, _, arg = stripped[3:].partition(" ")
            arg = arg.strip()
            if word == "if":
                neg = arg.startswith("!")
                key = arg[1:] if neg else arg
                if key not in flags:
                    raise RuntimeError(f"{name}:{lineno}: unknown flag {key!r}")
                cond = bool(flags[key]) != neg
                stack.append((active, cond))
                active = active and cond
            elif word == "else" and stack:
                outer, cond = stack[-1]
                stack[-1] = (outer, not cond)
                active = outer and not cond
            elif word == "endif" and stack:
                active = stack.pop()[0]
            else:
                raise RuntimeError(f"{name}:{lineno}: bad directive {stripped!r}")
            continue
        if active:
            missing = [k for k in _SUBST.findall(line) if k not in values]
            if missing:
                raise RuntimeError(f"{name}:{lineno}: no value for @{{{missing[0]}}}")
            out.append(_SUBST.sub(lambda m: values[m.group(1)], line))
    if stack:
        raise RuntimeError(f"{name}: {len(stack)} unclosed //@if")
    return "".join(out)


def c_literal(x: float, single: bool = False, field: str = "value") -> str:
    """``x`` as a C floating literal that reads back as the same double (or as a float).

    Raises :class:`ExportError` for NaN, and for a finite value outside float's range in a
    single-precision export.
    """
    x = float(x)
    if math.isnan(x):
        raise ExportError(f"{field} = nan: not exportable")
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    if single:
        if abs(x) > _FLT_MAX:
            raise ExportError(f"{field} = {x!r}: beyond single precision's range "
                              f"(|x| <= {_FLT_MAX:.7g}); export in double precision")
        if 0.0 < abs(x) < _FLT_MIN:
            raise ExportError(f"{field} = {x!r}: below single precision's normal range "
                              f"(|x| >= {_FLT_MIN:.7g}); export in double precision")
    text = repr(x)
    return text + "f" if single else text


# ---- option checking --------------------------------------------------------------------

#: a field whose value the family reads through the compiled settings (any value is fine)
ANY = None


def check_options(ctrl: Controller, known: dict[str, Any], family: str) -> None:
    """Refuse any controller setting the family does not implement.

    ``known`` maps each field of the controller (and, nested, of its blocks) to ``ANY``,
    to the set of values the family supports, or to a nested mapping for a block.  A
    field not in ``known`` (added to the configuration after the family was written) is
    accepted only at its default value.
    """
    _check_model(ctrl, known, family, ctrl.name, "")


def _check_model(model, known: dict[str, Any], family: str, cname: str, path: str) -> None:
    for fname, info in type(model).model_fields.items():
        value = getattr(model, fname)
        key = f"{path}{fname}"
        if fname not in known:
            default = info.get_default(call_default_factory=True)
            if value != default:
                raise ExportError(f"controller {cname!r}: option {key} = {_show(value)} is not "
                                  f"supported by the C export ({family} family)")
            continue
        spec = known[fname]
        if isinstance(spec, dict):
            if value is not None:
                _check_model(value, spec, family, cname, f"{key}.")
        elif spec is not ANY and value not in spec:
            raise ExportError(f"controller {cname!r}: option {key} = {_show(value)} is not "
                              f"supported by the C export ({family} family supports "
                              f"{', '.join(sorted(map(str, spec)))})")


def _show(v: Any) -> str:
    return "{...}" if hasattr(v, "model_fields") else repr(v)


# ---- the ADRC family --------------------------------------------------------------------

ADRC_STRUCTURES = ("ADRC-DI", "PESO-ADRC", "TDE-ADRC", "TDE-PESO-ADRC", "LADRC", "TDE-LADRC")

#: every controller option the ADRC template implements
_ADRC_OPTIONS: dict[str, Any] = {
    "name": ANY,
    # the C controller runs at the controller's own sample time, one sample per call
    "sample_time": ANY,
    "structure": set(ADRC_STRUCTURES),
    "td": {"kind": {"han", "none"}, "r0": ANY, "h0": ANY},
    "nlsef": {"kind": {"fhan", "linear"}, "c": ANY, "h1": ANY, "r": ANY, "kp": ANY,
              "kd": ANY, "omega_c": ANY},
    "eso": {"kind": {"nonlinear", "linear"}, "beta01": ANY, "beta02": ANY, "beta03": ANY,
            "a2": ANY, "a3": ANY, "delta": ANY, "omega_o": ANY, "b0": ANY,
            "design_delay": ANY, "input": {"u_A", "applied"}},
    "law": {"kind": {"paper", "textbook"}, "g0": ANY, "b0dc": ANY},
    # the predictor reaches the C code as its discrete matrices, whatever produced them
    "espo": {"kind": {"model", "model_free"}, "omega_e": ANY, "input": {"u_P", "applied"},
             "discretization": {"zoh", "euler"}, "model": ANY},
    "tde": {"kind": {"paper", "classical"}, "eta": ANY, "L": ANY,
            "ydd": {"measured", "eso"}},
    "saturation": {"enabled": ANY, "u_min": ANY, "u_max": ANY, "rate_max": ANY,
                   "observers": {"applied", "command"}},
}


def _codes(ip: np.ndarray, ctrl: Controller) -> None:
    """The compiled codes must be ones the template knows (a second line of defence)."""
    known = {I_TD: (td_mod.HAN, td_mod.NONE), I_NLSEF: (nlsef_mod.FHAN, nlsef_mod.LINEAR),
             I_LAW: (nlsef_mod.LAW_PAPER, nlsef_mod.LAW_TEXTBOOK),
             I_ESO_IN: (eso_mod.INPUT_UA, eso_mod.INPUT_APPLIED), I_PESO: (0, 1),
             I_ESPO_IN: (espo_mod.INPUT_UP, espo_mod.INPUT_APPLIED),
             I_TDE: (tde_mod.OFF, tde_mod.PAPER, tde_mod.CLASSICAL),
             I_YDD: (tde_mod.YDD_MEASURED, tde_mod.YDD_ESO), I_SAT: (0, 1), I_AW: (0, 1)}
    for idx, values in known.items():
        if int(ip[idx]) not in values:
            raise ExportError(f"controller {ctrl.name!r}: compiled setting {idx} = "
                              f"{int(ip[idx])} is not known to the C export")


def _adrc_context(scn: Scenario, ctrl: Controller, single: bool
                  ) -> tuple[dict[str, bool], dict[str, str]]:
    if ctrl.eso.order != 2:
        # the template is the second-order loop (3-state ESO); the order is named first,
        # before the order-specific options it brings along (nlsef.kdd, eso.beta04, ...)
        raise ExportError(f"controller {ctrl.name!r}: option eso.order = {ctrl.eso.order} is "
                          "not supported by the C export (ADRC family supports 2)")
    check_options(ctrl, _ADRC_OPTIONS, "ADRC")
    run = compile_run(scn, ctrl)
    fp, ip = run.fp, run.ip
    if ip[I_REFD] != 0:
        raise ExportError("reference.derivatives = 'profile': the exported C controller takes "
                          "r and y only; export with reference.derivatives = 'td'")
    _codes(ip, ctrl)
    td_han = ip[I_TD] == td_mod.HAN
    nlsef_fhan = ip[I_NLSEF] == nlsef_mod.FHAN
    law_paper = ip[I_LAW] == nlsef_mod.LAW_PAPER
    eso_ua = ip[I_ESO_IN] == eso_mod.INPUT_UA
    peso = bool(ip[I_PESO])
    espo_up = peso and ip[I_ESPO_IN] == espo_mod.INPUT_UP
    tde = ip[I_TDE] != tde_mod.OFF
    tde_paper = ip[I_TDE] == tde_mod.PAPER
    tde_classical = ip[I_TDE] == tde_mod.CLASSICAL
    ydd_measured = ip[I_YDD] == tde_mod.YDD_MEASURED
    sat = bool(ip[I_SAT])
    aw = bool(ip[I_AW])
    u_ring = tde_classical or not eso_ua
    ydd_ring = tde and not ydd_measured
    flags = {
        "td_han": td_han, "nlsef_fhan": nlsef_fhan, "uses_fhan": td_han or nlsef_fhan,
        "law_paper": law_paper, "eso_ua": eso_ua, "peso": peso, "espo_up": espo_up,
        "tde": tde, "tde_paper": tde_paper, "ydd_measured": ydd_measured, "sat": sat,
        "u_ring": u_ring, "y_ring": tde and ydd_measured, "ydd_ring": ydd_ring,
        "need_uad": eso_ua or ydd_ring, "need_base": not tde_classical or espo_up,
        "need_uobs": u_ring or (peso and not espo_up),
    }

    dt = float(fp[F_TS])      # the controller's sample time Ts
    nd, nL, npd = int(ip[I_ND]), int(ip[I_NL]), int(ip[I_NP])
    y_r, ua_r, u_r, ydd_r, yh_r = (int(b.shape[0]) for b in controller_rings(ip))
    P = run.predictor
    m = int(P.Phi.shape[0])

    def lit(x: float, field: str) -> str:
        try:
            return c_literal(x, single, field)
        except ExportError as e:
            raise ExportError(f"controller {ctrl.name!r}: {e}") from None

    params: list[tuple[str, str, str, str]] = []   # (declarator, value, comment, key)

    def add(cname: str, idx: int, what: str, key: str) -> None:
        params.append((cname, lit(fp[idx], key), what, key))

    if td_han:
        add("r0", F_R0, "TD speed factor r0 [y/s^2]", "td.r0")
        add("h0", F_H0, "TD filter factor h0 [s]", "td.h0")
    if nlsef_fhan:
        add("c", F_C, "NLSEF damping c [-]", "nlsef.c")
        add("r", F_R, "NLSEF gain r [y/s^2]", "nlsef.r")
        add("h1", F_H1, "NLSEF precision factor h1 [s]", "nlsef.h1")
    else:
        add("kp", F_KP, "feedback gain kp, u0 = kp e1 + kd e2 [1/s^2]", "nlsef.kp")
        add("kd", F_KD, "feedback gain kd [1/s]", "nlsef.kd")
    add("beta01", F_B01, "ESO gain beta01 [1/s]", "eso.beta01")
    add("beta02", F_B02, "ESO gain beta02 [1/s^2] (times fal(e): [y^(1-a2)/s^2])",
        "eso.beta02")
    add("beta03", F_B03, "ESO gain beta03 [1/s^3] (times fal(e): [y^(1-a3)/s^3])",
        "eso.beta03")
    add("a2", F_A2, "fal exponent of the z2 equation [-] (1: linear ESO)", "eso.a2")
    add("a3", F_A3, "fal exponent of the z3 equation [-] (1: linear ESO)", "eso.a3")
    add("delta", F_DELTA, "fal linear-zone half-width [y]", "eso.delta")
    add("b0", F_B0, "input gain estimate b0 [y/(s^2 u)]", "eso.b0")
    if law_paper:
        add("g0", F_G0, "control-law gain g0, u_A = u0 - g0 b0dc z3 [-]", "law.g0")
        add("b0dc", F_B0DC, "control-law gain b0dc (g0 b0dc in [u s^2/y])", "law.b0dc")
    if tde:
        add("eta", F_ETA, "TDE gain eta, zeta = u(t - L) - eta y''(t - L) [u s^2/y]",
            "tde.eta")
    if sat:
        _add_limits(add)
    if peso:
        M = "@{PREFIX}_M"
        arr = [("espo_Phi", P.Phi, f"[{M}][{M}]",
                "predictor state matrix Phi of xi[k+1] = Phi xi + Gu u + Gi (y - y_hat) [-]"),
               ("espo_Gu", P.Gu, f"[{M}]", "predictor input column Gu [xi/u]"),
               ("espo_Gi", P.Gi, f"[{M}]", "predictor innovation gains Gi [xi/y]"),
               ("espo_c", P.c, f"[{M}]", "predictor output row: y_hat = c.xi(t - tau_d) [y/xi]"),
               ("espo_g", P.g, f"[{M}]", "predictor disturbance row: d_hat = g.xi [u/xi]")]
        for cname, a, dims, what in arr:
            params.append((cname + dims, _array_literal(np.asarray(a, float), lit, cname),
                           what, "espo, discretised at the sample time"))

    values = {
        "dt": lit(dt, "sample_time"), "nd": str(nd), "nL": str(nL), "np": str(npd),
        "m": str(m), "nd_s": repr(nd * dt), "nL_s": repr(nL * dt), "np_s": repr(npd * dt),
        "ua_len": str(ua_r), "u_len": str(u_r), "y_len": str(y_r), "ydd_len": str(ydd_r),
        "yh_len": str(yh_r), "aw": str(int(aw)), "sat": str(int(sat)),
        "config_summary": _adrc_summary(ctrl, dt, nd, nL, peso, tde, sat),
    }
    values["params_fields"], values["params_defaults"] = _params_text(params)
    return flags, values


def _array_literal(a: np.ndarray, lit, name: str) -> str:
    if a.ndim == 1:
        return "{" + ", ".join(lit(x, f"{name}[{i}]") for i, x in enumerate(a)) + "}"
    rows = [_array_literal(row, lit, f"{name}[{i}]") for i, row in enumerate(a)]
    return "{\n        " + ",\n        ".join(rows) + "}"


def _params_text(params: list[tuple[str, str, str, str]]) -> tuple[str, str]:
    """The struct's field declarations and the designated initializers of the defaults."""
    decl = []
    init = []
    for d, value, what, key in params:
        decl.append(f"    /* {what}; scenario key {key} */\n    @{{prefix}}_real {d};")
        init.append(f"    .{d.split('[')[0]} = {value},")
    return "\n".join(decl), "\n".join(init)


def _wrap_summary(lines: list[str]) -> str:
    out = []
    for x in lines:
        out.extend(textwrap.wrap(_comment_text(x), 84, initial_indent=" *   ",
                                 subsequent_indent=" *       "))
    return "\n".join(out)


def _adrc_summary(ctrl: Controller, dt: float, nd: int, nL: int, peso: bool, tde: bool,
                  sat: bool) -> str:
    lines = [f"structure {ctrl.structure}, sample time dt = {dt!r} s"]
    lines.append("tracking differentiator: " + (
        "Han's (fhan), r0, h0" if ctrl.td.kind == "han" else "none (v1 = r, v2 = 0)"))
    lines.append("feedback: " + ("fhan NLSEF, u0 = -fhan(e1, c e2, r, h1)"
                                 if ctrl.nlsef.kind == "fhan" else
                                 "linear, u0 = kp e1 + kd e2"))
    lines.append("control law: " + ("paper, u_A = u0 - g0 b0dc z3" if ctrl.law.kind == "paper"
                                    else "textbook, u_A = (u0 - z3)/b0"))
    e = ctrl.eso
    lines.append(f"ESO: {e.kind} (fal exponents a2, a3), fed "
                 + ("b0 u_A(t - tau_d)" if e.input == "u_A" else
                    "b0 times the applied control delayed by tau_d")
                 + f"; tau_d = {_samples(nd)}")
    if peso:
        p = ctrl.espo
        lines.append(f"predictor observer: {'model-based' if p.kind == 'model' else 'model-free'}"
                     f", {p.discretization} discretisation, omega_e = {p.omega_e!r} rad/s, fed "
                     + ("u_P = u_A - d_hat" if p.input == "u_P" else "the applied control")
                     + "; ESO tracks its prediction y_hat")
    else:
        lines.append("predictor observer: none (ESO tracks y)")
    if tde:
        t = ctrl.tde
        law = ("paper, zeta = u_A(t - L) - eta y''(t - L), u = u_A - d_hat + zeta"
               if t.kind == "paper" else
               "classical, u = u(t - L) + eta (u0 - y''(t - L))")
        lines.append(f"time-delay estimation: {law}; L = {_samples(nL)}; y'' "
                     + ("measured (second backward difference of y)" if t.ydd == "measured"
                        else "from the ESO, z3 + b0 u_A(t - tau_d)"))
    else:
        lines.append("time-delay estimation: none")
    if sat:
        s = ctrl.saturation
        lines.append("actuator limits: magnitude [u_min, u_max] then rate (rate_max); "
                     + ("observers fed the limited value (anti-windup)"
                        if s.observers == "applied" else "observers fed the command"))
    else:
        lines.append("actuator limits: none (the command is the actuator value)")
    out = []
    for x in lines:
        out.extend(textwrap.wrap(_comment_text(x), 84, initial_indent=" *   ",
                                 subsequent_indent=" *       "))
    return "\n".join(out)


def _samples(n: int) -> str:
    return f"{n} sample" + ("" if n == 1 else "s")


register_family(CFamily("ADRC", ADRC_STRUCTURES, "adrc.h.in", "adrc.c.in", _adrc_context))


# ---- the PID family ---------------------------------------------------------------------

PID_STRUCTURES = ("PID", "SP-PID", "FSP-PID")

#: every controller option the PID template implements.  The ADRC blocks do not enter
#: pid_step (the simulation leaves them inert for these structures), so any value gives
#: the same controller; the Smith model reaches the C code as its discrete matrices.
_PID_OPTIONS: dict[str, Any] = {
    "name": ANY,
    "sample_time": ANY,
    "structure": set(PID_STRUCTURES),
    "td": ANY, "nlsef": ANY, "eso": ANY, "law": ANY, "espo": ANY, "tde": ANY,
    "pid": {"kp": ANY, "ki": ANY, "kd": ANY, "tf": ANY, "b": ANY, "c": ANY,
            "anti_windup": {"back_calculation", "clamping", "none"}, "tt": ANY},
    "smith": {"model": ANY, "delay": ANY, "gain_factor": ANY, "time_factor": ANY,
              "delay_factor": ANY, "filter_tf": ANY, "filter_lead": ANY},
    # pid_step feeds the applied value to the integrator and the model whatever
    # `observers` says
    "saturation": {"enabled": ANY, "u_min": ANY, "u_max": ANY, "rate_max": ANY,
                   "observers": ANY},
}


def _pid_context(scn: Scenario, ctrl: Controller, single: bool
                 ) -> tuple[dict[str, bool], dict[str, str]]:
    check_options(ctrl, _PID_OPTIONS, "PID")
    run = compile_run(scn, ctrl)
    fp, ip = run.fp, run.ip
    known = {I_PID: (ctrl_mod.PID, ctrl_mod.SMITH, ctrl_mod.FSP),
             I_PAW: (pid_mod.BACK_CALCULATION, pid_mod.CLAMPING, pid_mod.NO_ANTI_WINDUP),
             I_SAT: (0, 1)}
    for idx, vals in known.items():
        if int(ip[idx]) not in vals:
            raise ExportError(f"controller {ctrl.name!r}: compiled setting {idx} = "
                              f"{int(ip[idx])} is not known to the C export")
    kind = int(ip[I_PID])
    smith = kind in (ctrl_mod.SMITH, ctrl_mod.FSP)
    fsp = kind == ctrl_mod.FSP
    aw = int(ip[I_PAW])
    sat = bool(ip[I_SAT])
    P = run.predictor
    if smith and (np.any(np.asarray(P.Gi) != 0.0) or np.any(np.asarray(P.g) != 0.0)):
        # pid_step adds Gi * 0; the template adds 0, which equals it only for a zero column
        raise ExportError(f"controller {ctrl.name!r}: the Smith model has a non-zero "
                          "innovation column; not supported by the C export (PID family)")
    flags = {"smith": smith, "fsp": fsp, "sat": sat,
             "aw_back": aw == pid_mod.BACK_CALCULATION, "aw_clamp": aw == pid_mod.CLAMPING,
             "aw_none": aw == pid_mod.NO_ANTI_WINDUP}
    dt = float(fp[F_TS])      # the controller's sample time Ts
    nsm = int(ip[I_SN])
    m = int(P.Phi.shape[0])
    ym_len = int(controller_rings(ip)[4].shape[0])

    def lit(x: float, field: str) -> str:
        try:
            return c_literal(x, single, field)
        except ExportError as e:
            raise ExportError(f"controller {ctrl.name!r}: {e}") from None

    params: list[tuple[str, str, str, str]] = []

    def add(cname: str, idx: int, what: str, key: str) -> None:
        params.append((cname, lit(fp[idx], key), what, key))

    add("kp", F_PKP, "proportional gain kp [u/y]", "pid.kp")
    add("ki", F_PKI, "integral gain ki [u/(y s)]", "pid.ki")
    add("kd", F_PKD, "derivative gain kd [u s/y]", "pid.kd")
    add("tf", F_PTF, "derivative filter time constant tf [s] (0: plain difference)", "pid.tf")
    add("b", F_PB, "setpoint weight of the proportional term b [-]", "pid.b")
    add("c", F_PC, "setpoint weight of the derivative term c [-]", "pid.c")
    if aw == pid_mod.BACK_CALCULATION:
        add("aw_gain", F_PAW, "back-calculation gain DT/tt [-] (0: none)", "pid.tt")
    if sat:
        _add_limits(add)
    if fsp:
        add("filter_tf", F_STF, "robustness filter time constant T_f [s]", "smith.filter_tf")
        add("lead_ratio", F_SLR, "robustness filter lead over T_f, lambda/T_f [-]",
            "smith.filter_lead")
    if smith:
        M = "@{PREFIX}_M"
        arr = [("model_Phi", P.Phi, f"[{M}][{M}]",
                "internal model state matrix Phi of x[k+1] = Phi x + Gu u [-]"),
               ("model_Gu", P.Gu, f"[{M}]", "internal model input column Gu [x/u]"),
               ("model_c", P.c, f"[{M}]", "internal model output row: y_m = c.x [y/x]")]
        for cname, a, dims, what in arr:
            params.append((cname + dims, _array_literal(np.asarray(a, float), lit, cname),
                           what, "smith, discretised at dt"))

    p = ctrl.pid
    lines = [f"structure {ctrl.structure}, sample time dt = {dt!r} s",
             "PID: u = kp (b r - y) + I + D, I by forward Euler, D = kd s/(tf s + 1) "
             "on c r - y by backward Euler",
             "anti-windup: " + {"back_calculation": "back-calculation, gain dt/tt",
                                "clamping": "clamping (conditional integration)",
                                "none": "none"}[p.anti_windup]]
    if smith:
        lines.append(f"Smith predictor: ZOH internal model of order {m}, delay "
                     f"{_samples(nsm)}; the PID is fed y_m + "
                     + ("F_r (y - y_m(t - theta_m)), F_r = (lambda s + 1)/(T_f s + 1) "
                        "by backward Euler" if fsp else "(y - y_m(t - theta_m))"))
    else:
        lines.append("Smith predictor: none (the PID is fed y)")
    lines.append("actuator limits: " + ("magnitude [u_min, u_max] then rate (rate_max); the "
                                        "integrator's anti-windup and the model see the "
                                        "limited value" if sat else
                                        "none (the command is the actuator value)"))
    values = {"dt": lit(dt, "sample_time"), "nsm": str(nsm), "nsm_s": repr(nsm * dt),
              "m": str(m), "ym_len": str(ym_len), "config_summary": _wrap_summary(lines)}
    values["params_fields"], values["params_defaults"] = _params_text(params)
    return flags, values


register_family(CFamily("PID", PID_STRUCTURES, "pid.h.in", "pid.c.in", _pid_context))
