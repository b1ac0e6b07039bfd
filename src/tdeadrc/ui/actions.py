"""What the tuner's buttons do, each through the package's public functions.

* design knobs: speed = the controller bandwidth ωc (``nlsef.omega_c``); robustness = the
  observer-to-controller bandwidth ratio ωo/ωc (``eso.omega_o / nlsef.omega_c``; a slower
  observer relative to the loop tolerates more unmodelled delay, a faster one rejects
  disturbances sooner) — plain fields of the scenario, set as the user would set them;
  gains given without bandwidths (the paper's fhan ``h1, c, r`` and ``β01..β03``) are read
  as the bandwidths that would derive them and scaled as those would move them
  (:func:`design_knobs`);
* a baseline from the plant's FOPDT fit (:mod:`tdeadrc.studies.tuning_rules`, as
  ``tdeadrc fit-fopdt``): SIMC PI, AMIGO PI/PID as a ``PID`` controller, a Smith predictor
  PI on the fitted model, a first-order LADRC with ``b0 = K/T``;
* a robustness band: :func:`tdeadrc.simulate_batch` over plant variants (delay ± x %,
  gain ± y %: an LTI plant's numerator, a nonlinear plant's plant-gain factor of the margin
  analysis; or the scenario's own variant grid) and the worst case of every metric;
* the optimiser: :mod:`tdeadrc.ui.tuning`;
* ``tuned.toml`` (:func:`tdeadrc.scenario.toml.write_tuned`, the writer ``tdeadrc tune
  --out`` uses: the user's file with only the changed keys set), and C
  (:func:`tdeadrc.export_c`), both into the output folder only, names checked by
  :func:`tdeadrc.output.files.out_path`.
"""

from __future__ import annotations

import html
import io
import math
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..output.files import out_path
from ..scenario.load import load_scenario
from ..sim.timeresp import simulate
from .session import COMPUTE_LOCK, Analysis, Design, Evaluation

#: derived gains that follow a bandwidth: shown, not set (setting them would contradict it)
FOLLOWS_BANDWIDTH = frozenset({"nlsef.h1", "nlsef.kp", "nlsef.kd", "nlsef.kdd", "eso.beta01",
                               "eso.beta02", "eso.beta03", "eso.beta04"})
#: baseline rules offered
BASELINES = ("SIMC PI", "AMIGO PI", "AMIGO PID", "Smith PI", "LADRC")
#: ratio range of the robustness knob
RATIO_RANGE = (1.5, 30.0)


class ActionError(Exception):
    """An action that cannot be done for this design (the message says why)."""


# ---- design knobs ------------------------------------------------------------------------
@dataclass
class DesignKnobs:
    """The two design knobs of one controller and the fields they move.

    Attributes
    ----------
    speed : float or None
        ωc [rad/s]: ``nlsef.omega_c``, or for gains given without it the bandwidth they
        correspond to (:func:`design_knobs`); ``None``: no knobs (``why`` says why).
    ratio : float or None
        ωo/ωc, observer to controller bandwidth.
    speed_range, ratio_range : (float, float)
        Slider ranges.
    why : str or None
        One line saying why there are no knobs.
    feedback, observer : tuple of (path, power)
        The fields moved by the controller's and the observer's time scale: a bandwidth
        scaled by ``k`` multiplies each field by ``k**power``.
    speed_sets, robustness_sets : str
        The fields each knob sets, in words (shown under it).
    """

    speed: float | None
    ratio: float | None
    speed_range: tuple[float, float] = (1.0, 10.0)
    ratio_range: tuple[float, float] = RATIO_RANGE
    why: str | None = None
    feedback: tuple[tuple[str, int], ...] = ()
    observer: tuple[tuple[str, int], ...] = ()
    speed_sets: str = ""
    robustness_sets: str = ""


def _law_scale(c) -> float:
    """The control law's scale ``s`` (1 textbook, ``1/b0`` paper; see NLSEF)."""
    return 1.0 / c.eso.b0 if c.law.kind == "paper" else 1.0


def design_knobs(scn, controller: str) -> DesignKnobs:
    """Speed ωc and robustness ωo/ωc of an ADRC, however its gains are given.

    Set by bandwidths, the knobs are ``nlsef.omega_c`` and ``eso.omega_o``.  Gains given
    without them are read as the bandwidths that would derive them, and a knob move scales
    them as a bandwidth move would (the package's bandwidth tuning, see
    :class:`~tdeadrc.scenario.config.NLSEF` and :class:`~tdeadrc.scenario.config.ESO`):

    * fhan: ``ωc = 1/(h1 √s)`` (``s = 1`` textbook law, ``1/b0`` paper law); ωc times
      ``k`` sets ``h1/k`` and, when ``r`` is given, ``r k²`` (its linear zone
      ``r h1²`` kept); ``c`` (the damping) is kept;
    * linear or fal law with ``kp, kd (, kdd)`` of order ``n``: ``ωc = (kp/s)^(1/n)``;
      ωc times ``k`` multiplies the gain on ``e_i`` by ``k^(n+1-i)``;
    * ESO with ``β01..β0(n+1)``: ``ωo = β01/(n+1)``; ωo times ``k`` multiplies ``β0i`` by
      ``k^i``.

    Inside the linear zones (fhan's, fal's) these scalings multiply every closed-loop and
    observer pole by ``k``: the loop runs ``k`` times faster with the same shape.  The
    tracking differentiator is left as set (it shapes the reference, not the loop).
    """
    c = scn.controller(controller)
    if c.is_pid:
        return DesignKnobs(None, None, why="a PID has no bandwidths to set: tune its gains "
                                           "below, or add a SIMC/AMIGO baseline")
    nl, eso, n = c.nlsef, c.eso, c.eso.order
    s = _law_scale(c)
    derived = c.derived()
    if nl.omega_c is not None:
        wc, feedback, fb_how = nl.omega_c, (("nlsef.omega_c", 1),), "nlsef.omega_c"
    elif s <= 0.0:
        return DesignKnobs(None, None, why="the paper law with b0 < 0 has no bandwidth "
                                           "reading of its gains: tune the fields below")
    elif nl.kind == "fhan":
        wc = 1.0 / (nl.h1 * math.sqrt(s))
        feedback = (("nlsef.h1", -1),) + (() if "nlsef.r" in derived else (("nlsef.r", 2),))
        fb_how = "nlsef.h1" + ("" if "nlsef.r" in derived else " and nlsef.r")
    else:
        gains = (("nlsef.kp", n), ("nlsef.kd", n - 1), ("nlsef.kdd", n - 2))[:n]
        wc = (nl.kp / s) ** (1.0 / n) if nl.kp > 0 else math.nan
        feedback = tuple((p, e) for p, e in gains if e > 0)
        fb_how = ", ".join(p for p, _ in feedback)
    if eso.omega_o is not None:
        wo, observer, ob_how = eso.omega_o, (("eso.omega_o", 1),), "eso.omega_o"
    else:
        wo = eso.beta01 / (n + 1)
        observer = tuple((f"eso.beta0{i}", i) for i in range(1, n + 2))
        ob_how = f"eso.beta01..beta0{n + 1}"
    if not (math.isfinite(wc) and wc > 0 and math.isfinite(wo) and wo > 0):
        return DesignKnobs(None, None, why=f"the gains give no positive bandwidth (ωc = "
                                           f"{wc:.4g}, ωo = {wo:.4g}): tune the fields below")
    return DesignKnobs(wc, wo / wc, (wc / 10, wc * 10), RATIO_RANGE, None, feedback,
                       observer, f"{fb_how}, {ob_how}", ob_how)


def apply_design_knob(design: Design, kind: str, value: float) -> dict:
    """The design's values with the speed (ωc, keeping ωo/ωc) or the robustness (ωo/ωc,
    keeping ωc) set, through the fields :func:`design_knobs` names."""
    scn = design.scenario()
    dk = design_knobs(scn, design.controller)
    if dk.speed is None:
        raise ActionError(f"design.{kind}: {dk.why}")
    ctrl = scn.controller(design.controller)
    wc, ratio = (value, dk.ratio) if kind == "speed" else (dk.speed, value)
    k_fb, k_ob = wc / dk.speed, wc * ratio / (dk.speed * dk.ratio)
    v = {k: dict(x) for k, x in design.values.items()}
    mine = v.setdefault(design.controller, {})
    moves = [(dk.observer, k_ob, wc * ratio)]
    if kind == "speed":
        moves.append((dk.feedback, k_fb, wc))
    for fields, k, target in moves:
        for path, power in fields:
            if power == 1 and path in ("nlsef.omega_c", "eso.omega_o"):
                mine[path] = float(target)     # the bandwidth itself, not a rounded product
            else:
                block, name = path.split(".")
                mine[path] = float(getattr(getattr(ctrl, block), name) * k ** power)
    return v


# ---- baselines ---------------------------------------------------------------------------
def fopdt_of(design: Design):
    """The FOPDT fit of the scenario's plant (as ``tdeadrc fit-fopdt`` makes it)."""
    from ..studies.tuning_rules import fit_fopdt, step_of_plant

    scn = design.scenario()
    try:
        with COMPUTE_LOCK:
            t, y = step_of_plant(scn)
            return fit_fopdt(t, y, 1.0, 0.0)
    except Exception as e:  # noqa: BLE001
        raise ActionError(f"baseline: the plant's open-loop step has no FOPDT fit "
                          f"({type(e).__name__}: {' '.join(str(e).split())})") from None


def baseline_controller(design: Design, rule: str) -> tuple[dict, str]:
    """The ``[[controllers]]`` table of a baseline and a description of it."""
    from ..studies.tuning_rules import amigo_pi, amigo_pid, simc_pi

    m = fopdt_of(design)
    K, T, th = m.K, m.T, m.theta
    fit = f"FOPDT fit K = {K:.4g}, T = {T:.4g} s, θ = {th:.4g} s"
    name = "baseline-" + rule.replace(" ", "-")
    if rule in ("SIMC PI", "AMIGO PI", "AMIGO PID"):
        r = {"SIMC PI": simc_pi, "AMIGO PI": amigo_pi, "AMIGO PID": amigo_pid}[rule](K, T, th)
        return {"name": name, "structure": "PID", "pid": r.pid_config()}, f"{rule} from {fit}"
    if rule == "Smith PI":
        tc = max(th, 1e-9)
        kp = T / (K * tc)
        return ({"name": name, "structure": "SP-PID", "pid": {"kp": kp, "ki": kp / T},
                 "smith": {"model": {"num": [K], "den": [T, 1.0]}, "delay": th}},
                f"Smith predictor PI (λ = θ) on the {fit}")
    if rule == "LADRC":
        wc = 1.0 / max(2.0 * th, 1e-9) if th > 0 else 1.0 / T
        return ({"name": name, "structure": "LADRC",
                 "eso": {"order": 1, "b0": K / T, "omega_o": 5.0 * wc},
                 "nlsef": {"omega_c": wc}},
                f"first-order LADRC, b0 = K/T, ωc = 1/(2θ), ωo = 5ωc, from the {fit}")
    raise ActionError(f"baseline rule {rule!r}: must be one of {', '.join(BASELINES)}")


def baseline(design: Design, rule: str) -> tuple[Evaluation, str]:
    """Simulate a baseline beside the design, in a scenario of its own (so the design's
    loop is not changed by it)."""
    table, how = baseline_controller(design, rule)
    scn = design.scenario()
    data = scn.given()
    data["controllers"] = [table]
    for key in ("sweep", "expected_status"):  # about the scenario's own controllers
        data.pop(key, None)
    bscn = load_scenario(data)
    with COMPUTE_LOCK:
        t0 = time.perf_counter()
        res = simulate(bscn, table["name"])
    return Evaluation(bscn, table["name"], res, time.perf_counter() - t0), how


# ---- robustness band ---------------------------------------------------------------------
@dataclass
class Band:
    t: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n: int
    status: str
    worst: dict[str, float | None]
    describe: str
    elapsed_s: float


def _factor_grid(n: int, two: bool) -> tuple[int, int]:
    if not two:
        return n, 1
    a = max(d for d in range(1, int(math.isqrt(n)) + 1) if n % d == 0)
    return a, n // a


#: where a band's variants come from
BAND_RANGES = "delay and gain ranges"


def variant_grid(design: Design) -> tuple[str, list[float]] | None:
    """The scenario's own grid of plant variants: its ``[sweep]`` field and values (the
    controller's own list where ``per_controller`` gives one), when that field is a plant,
    disturbance or other scenario-level field rather than a controller gain."""
    from ..scenario.fields import resolve_field

    scn = design.scenario()
    sw = scn.sweep
    if sw is None:
        return None
    ref = resolve_field(scn, scn.controller(design.controller), sw.path)
    if ref.scenario_block is None:
        return None
    return ref.path, [float(v) for v in sw.per_controller.get(design.controller, sw.values)]


def band_sources(design: Design) -> list[str]:
    """The choices of where the band's variants come from (the ranges; the scenario's
    variant grid where it has one)."""
    g = variant_grid(design)
    return [BAND_RANGES] + ([f"scenario grid: {g[0]} ({len(g[1])} values)"] if g else [])


def band_variants(design: Design, delay_pct: float, gain_pct: float, n: int,
                  source: str = BAND_RANGES) -> tuple[Any, dict[str, list[float]], str]:
    """The scenario, batch parameters and description of the band's plant variants.

    From the ranges, ``n`` variants on a delay × gain grid: the plant's delays times
    ``1 ± delay_pct/100`` (rounded to whole samples) and its gain times
    ``1 ± gain_pct/100``; the controller is held as designed (a value it derives from a
    varied plant field, such as the default ``eso.design_delay``, keeps its nominal value:
    :func:`tdeadrc.studies.nominal.held_values`, for the scenario's grid too).
    The gain of an LTI plant is its numerator (or ``B``); that of a
    nonlinear plant is the plant-gain factor ``k`` the margin analysis uses
    (:func:`tdeadrc.analysis.confirm.with_plant_gain`: the plant receives ``k`` times the
    applied control, one run-time number, so nothing recompiles per variant).  From the
    scenario's variant grid (:func:`variant_grid`): its field and values.
    """
    from ..studies.nominal import held_values

    scn = design.scenario()
    if source != BAND_RANGES:
        g = variant_grid(design)
        if g is None or source not in band_sources(design):
            raise ActionError(f"band: variants from {source!r}: must be one of "
                              f"{', '.join(band_sources(design))}")
        params = {g[0]: g[1]}
        params.update({path: [value] * len(g[1]) for path, value in
                       held_values(scn.controller(design.controller), params).items()})
        return scn, params, f"{g[0]} = {', '.join(f'{v:g}' for v in g[1])}"
    for name, v, hi in (("band: delay ± %", delay_pct, 90), ("band: gain ± %", gain_pct, 90)):
        if v is None or not math.isfinite(v) or not 0 <= v <= hi:
            raise ActionError(f"{name} = {v!r}: must be between 0 and {hi}")
    if n is None or n < 2:
        raise ActionError(f"band: variants = {n!r}: must be 2 or more")
    p = scn.plant
    dt = scn.simulation.dt
    delays = [k for k in ("input_delay", "output_delay") if getattr(p, k) > 0]
    gains: list[tuple[str, float]] = []
    factor_b: float | None = None   # the plant-gain factor's offset b (k ↔ k(1+b) − 1)
    no_gain = "no num/B coefficients"
    if p.num is not None:
        gains = [(f"plant.num.{i}", c) for i, c in enumerate(p.num)]
    elif p.B is not None:
        gains = [(f"plant.B.{i}", c) for i, c in enumerate(p.B)]
    else:
        from ..analysis.confirm import gain_scenario

        gscn, b, why = gain_scenario(scn)
        if gscn is not None:
            factor_b = b
        else:
            no_gain = why
    use_d = bool(delays) and delay_pct > 0
    use_g = (bool(gains) or factor_b is not None) and gain_pct > 0
    if not use_d and not use_g:
        raise ActionError("band: nothing to vary (no plant delay, or the gain cannot be "
                          f"scaled: {no_gain}, or both ranges 0 %)")
    nd, ng = _factor_grid(n, use_d and use_g) if use_d else (1, n)
    fd = np.linspace(1 - delay_pct / 100, 1 + delay_pct / 100, nd) if use_d else np.ones(1)
    fg = np.linspace(1 - gain_pct / 100, 1 + gain_pct / 100, ng) if use_g else np.ones(1)
    F = [(a, b) for a in fd for b in fg]
    params: dict[str, list[float]] = {}
    for k in delays if use_d else []:
        base = getattr(p, k)
        # on the simulation grid: a delay is a whole number of steps
        params[f"plant.{k}"] = [float(round(base * a / dt) * dt) for a, _ in F]
    if use_g and factor_b is not None:
        scn = gscn
        params["disturbance.eq26.control_gain"] = [float(k * (1.0 + factor_b) - 1.0)
                                                   for _, k in F]
    for k, c in gains if use_g else []:
        params[k] = [float(c * b) for _, b in F]
    # the controller stays as designed while the plant varies: a value it derives from a
    # varied plant field (eso.design_delay follows the plant's delay by default) is held
    # at its nominal value, as the margin confirmation and tune's variants hold it
    for path, value in held_values(scn.controller(design.controller), params).items():
        params[path] = [value] * len(F)
    what = []
    if use_d:
        what.append(f"{'+'.join(delays)} × {fd[0]:.3g}…{fd[-1]:.3g}")
    if use_g:
        what.append(f"{'plant-gain factor' if factor_b is not None else 'gain'} × "
                    f"{fg[0]:.3g}…{fg[-1]:.3g}")
    elif gain_pct > 0:
        what.append(f"gain not varied: {no_gain}")
    return scn, params, ", ".join(what)


def band_params(design: Design, delay_pct: float, gain_pct: float, n: int,
                source: str = BAND_RANGES) -> tuple[dict[str, list[float]], str]:
    """Batch parameters of the band's variants and their description
    (:func:`band_variants` without the scenario)."""
    _, params, what = band_variants(design, delay_pct, gain_pct, n, source)
    return params, what


def band(design: Design, delay_pct: float, gain_pct: float, n: int,
         source: str = BAND_RANGES) -> Band:
    """:func:`tdeadrc.simulate_batch` over the variants; envelope and worst case."""
    from ..sim.batch import simulate_batch

    scn, params, what = band_variants(design, delay_pct, gain_pct, n, source)
    with COMPUTE_LOCK:
        t0 = time.perf_counter()
        res = simulate_batch(scn, params, controller=design.controller, keep="y",
                             on_invalid="mark")
        el = time.perf_counter() - t0
    names = res.status_names()
    ok = res.valid & (res.status != 2)  # envelope of the runs that did not diverge
    ys = res.y[ok] if ok.any() else res.y[res.valid]
    t = res.t()[: ys.shape[1]]
    worst = {}
    for k in res.metric_names:
        col = res.metric(k)[res.valid]
        worst[k] = float(np.nanmax(col)) if np.isfinite(col).any() else None
    counts = {s: names.count(s) for s in set(names)}
    status = ("diverged" if counts.get("diverged") else "oscillating"
              if counts.get("oscillating") else "converged")
    status += " (" + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) + ")"
    return Band(t, ys.min(axis=0), ys.max(axis=0), len(res), status, worst, what, el)


# ---- files -------------------------------------------------------------------------------
def save_toml(design: Design, out_dir: Path, name: str) -> Path:
    """Write the design into ``out_dir`` as ``tdeadrc tune --out`` writes ``tuned.toml``
    (:func:`tdeadrc.scenario.toml.write_tuned`: the user's own file, or the shipped one's
    text, with only the changed keys set)."""
    from ..scenario.toml import TUNED_HEAD, write_tuned

    path = out_path(out_dir, (name or "tuned").removesuffix(".toml"), ".toml", "file name")
    changes = {f"controllers.{c}.{p}": float(v) for c in design.names
               for p, v in design.values.get(c, {}).items()}
    head = f"{TUNED_HEAD} ui: changed: " + (", ".join(f"{k} = {v!r}" for k, v in
                                                   changes.items()) or "nothing")
    design.scenario()  # the values validate (they did when they were set)
    out_dir.mkdir(parents=True, exist_ok=True)
    return write_tuned(design.source, changes, path, head)


def export_zip(design: Design, out_dir: Path, prefix: str = "ctrl") -> tuple[bytes, list[Path]]:
    """:func:`tdeadrc.export_c` into ``out_dir/<controller>-c`` and the files as a zip."""
    from ..deploy.export_c import export_c

    folder = out_path(out_dir, f"{design.controller}-c", "", "export folder")
    try:
        files = list(export_c(design.scenario(), design.controller, folder, prefix=prefix))
    except Exception as e:  # noqa: BLE001  (a structure the exporter does not implement)
        raise ActionError(f"export C: {' '.join(str(e).split())}") from None
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for f in files:
            z.write(f, Path(f).name)
    return buf.getvalue(), files


# ---- margins -----------------------------------------------------------------------------
_SHOW = (("gain_margin_db", "Gm [dB]"), ("phase_crossover_rad_s", "ω180 [rad/s]"),
         ("phase_margin_deg", "Pm [deg]"), ("gain_crossover_rad_s", "ωc [rad/s]"),
         ("delay_margin_s", "DM [s]"), ("closed_loop_stable", "closed loop stable"),
         ("nyquist_encirclements", "Nyquist encirclements"), ("sample_time_s", "sample time [s]"))


def _cell(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _readable(v: Any) -> str:
    """A nested entry of the report as words: ``key value, ...`` (``None`` as —)."""
    if isinstance(v, dict):
        return ", ".join(f"{k.replace('_', ' ')} {_readable(x)}" for k, x in v.items()
                         if x is not None)
    if isinstance(v, (list, tuple)):
        return "; ".join(_readable(x) for x in v) or "none"
    return _cell(v)


#: a list of crossings longer than this is folded: its first ones and those that set a
#: margin are shown, the whole list under a <details> the reader opens (a loop with a delay
#: crosses -180° once per turn of its phase, dozens of times over the frequencies swept)
FOLD_OVER = 6
#: how many of a folded list's first crossings are shown (the lowest frequencies, where a
#: margin is usually set), besides those that set a margin
SHOWN_FIRST = 3


def _folded(kind: str, texts: list[str], sets_margin: list[bool]) -> str:
    """One line of crossings, folded: ``kind: first; ...; the margin-setting ones …`` and
    every crossing in a collapsed ``<details>`` (summary ``all N kind``)."""
    shown, last = [], -1
    for i, t in enumerate(texts):
        if i < SHOWN_FIRST or sets_margin[i]:
            shown.append(("… " if i > last + 1 else "") + html.escape(t))
            last = i
    more = " …" if last < len(texts) - 1 else ""
    every = "".join(f"<li>{html.escape(t)}</li>" for t in texts)
    return (f'<li class="crossings" data-kind="{kind}">{kind}: {"; ".join(shown)}{more}'
            f"<details><summary>all {len(texts)} {kind}</summary><ol>{every}</ol></details>"
            "</li>")


def margins_html(an: Analysis | None) -> str:
    """What :meth:`ControllerStability.to_dict` reports: its figures as a table, then the
    lines ``tdeadrc margins`` prints under them (:func:`tdeadrc.output.margintext.describe`:
    model, verdict, headline figures and the simulated confirmation), then its notes.

    A line of more than :data:`FOLD_OVER` crossings is folded (:func:`_folded`): nothing is
    left out of the page, the complete list is one click away."""
    from ..output.margintext import confirmation_line, crossing_lists, describe, sweep_line

    if an is None:
        return ""
    if an.report is None:
        return f'<div role="status">margins not available: {html.escape(an.error or "")}</div>'
    rep = an.report
    rows = "".join(f"<tr><td>{label}</td><td data-key='{k}'>{_cell(rep.get(k))}</td></tr>"
                   for k, label in _SHOW if k in rep)
    conf = confirmation_line(rep["confirmation"]) if rep.get("confirmation") else None
    lines = [(ln, ' class="confirmation"' if ln == conf else "") for ln in describe(rep)]
    if isinstance(rep.get("simulated"), dict):
        lines.append((sweep_line(rep["simulated"]), ""))
    for k in ("hysteresis_small_signal", "operating_point"):
        if isinstance(rep.get(k), dict):
            lines.append((f"{k.replace('_', ' ')}: {_readable(rep[k])}", ""))
    lines += [(f"note: {n}", "") for n in rep.get("notes") or []]
    folded = {f"{kind}: " + "; ".join(texts): _folded(kind, texts, sets)
              for kind, texts, sets in crossing_lists(rep) if len(texts) > FOLD_OVER}
    items = "".join(folded.get(ln) or f"<li{cls}>{html.escape(str(ln))}</li>"
                    for ln, cls in lines)
    err = f"<div style='color:#c62828'>{html.escape(an.error)}</div>" if an.error else ""
    return (f"<div style='font:12px sans-serif'><b>Margins</b> "
            f"(<code>analysis.stability.analyse</code>, {1e3 * an.elapsed_s:.0f} ms)"
            f"<table class='metrics' aria-label='margins'>{rows}</table>"
            f"<ul aria-label='analysis'>{items}</ul>{err}</div>")


__all__ = ["ActionError", "BAND_RANGES", "BASELINES", "Band", "DesignKnobs",
           "FOLLOWS_BANDWIDTH", "apply_design_knob", "band", "band_params", "band_sources",
           "band_variants", "baseline", "baseline_controller", "design_knobs", "export_zip",
           "fopdt_of", "margins_html", "save_toml", "variant_grid"]
