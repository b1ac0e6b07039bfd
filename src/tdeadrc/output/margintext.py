"""The margins report in words: the lines ``tdeadrc margins`` prints under a controller's
figures, and the tuner shows in its margins section.

Every function reads the plain dictionary of
:meth:`tdeadrc.analysis.stability.ControllerStability.to_dict` (so it needs no numerical
library) and returns text; one wording for the command line and the page.
"""

from __future__ import annotations


def value_text(v, unit: str) -> str:
    """``v`` to four significant digits with its unit, or ``"none"``."""
    return "none" if v is None else f"{v:.4g} {unit}"


_s = value_text


def describe(d: dict) -> list[str]:
    """The lines under a controller's margins: model and why, headline figures and their
    source, the simulated check, every crossing when there are several, warnings."""
    lines = [f"model: {d['mode']} ({d['model_reason']})"]
    o = d.get("other_model")
    if o is not None:
        ost = {True: "stable", False: "unstable", None: "undetermined"}[o["closed_loop_stable"]]
        lines.append(f"{o['mode']} model: Gm {_s(o['gain_margin_db'], 'dB')}, "
                     f"Pm {_s(o['phase_margin_deg'], 'deg')}, delay margin "
                     f"{_s(o['delay_margin_s'], 's')}, closed loop {ost}")
    if d.get("verdict_reason") and d["closed_loop_stable"] is None:
        lines.append(f"undetermined on this model: {d['verdict_reason']}")
    lines.append(f"verdict: {d['verdict']} ({d['verdict_source']})")
    h = d["headline"]
    lines.append(f"headline delay margin {_s(h['delay_margin_s'], 's')} [{h['delay_source']}]; "
                 f"linearisation's: {_s(h['linear_delay_margin_s'], 's')}")
    lines.append(f"headline gain margin {_s(h['gain_margin_db'], 'dB')} (gain increase) "
                 f"[{h['gain_source']}]; linearisation's: "
                 f"{_s(h['linear_gain_margin_db'], 'dB')}")
    c = d.get("confirmation")
    if c:
        lines.append(confirmation_line(c))
    cr = d["crossings"]
    lines += [f"{kind}: " + "; ".join(texts) for kind, texts, _ in crossing_lists(d)]
    lines += [f"note: {n}" for n in cr["notes"]]
    lines += [f"warning: {w}" for w in d["warnings"]]
    return lines


def crossing_lists(d: dict) -> list[tuple[str, list[str], list[bool]]]:
    """Every crossing of the loop when it crosses more than once (``to_dict()["crossings"]``):
    ``(kind, texts, sets_margin)`` for the gain crossings and then the phase crossings, one
    text per crossing (its frequency and the margin it gives) and whether it sets one of the
    headline margins (it names what it limits); empty when each kind has at most one."""
    cr = d["crossings"]
    if len(cr["gain_crossovers"]) <= 1 and len(cr["phase_crossovers"]) <= 1:
        return []

    def limits(x: dict) -> str:
        return f" (limits {', '.join(x['limits'])})" if x["limits"] else ""

    gain, phase = cr["gain_crossovers"], cr["phase_crossovers"]
    return [
        ("gain crossings",
         [f"{x['omega_rad_s']:.4g} rad/s Pm {_s(x['phase_margin_deg'], 'deg')} DM "
          f"{_s(x['delay_margin_s'], 's')}" + limits(x) for x in gain],
         [bool(x["limits"]) for x in gain]),
        ("phase crossings",
         [f"{x['omega_rad_s']:.4g} rad/s Gm {_s(x['gain_margin_db'], 'dB')}" + limits(x)
          for x in phase],
         [bool(x["limits"]) for x in phase]),
    ]


def confirmation_line(c: dict) -> str:
    """The simulated confirmation of the margins (``to_dict()["confirmation"]``) in one
    line: the runs' horizon, the nominal run's status, the last extra delay and plant gain
    that still converge and the first that do not, and the work it took."""
    dl, g = c["delay"], c["gain"]
    txt = f"simulation ({c['horizon_s']:g} s runs, nominal {c['nominal_status']}): "
    if dl["last_converging_s"] is not None:
        txt += (f"extra delay {_s(dl['last_converging_s'], 's')} converges, "
                + (f"{_s(dl['first_failing_s'], 's')} {dl['first_failing_status']}"
                   if dl["first_failing_s"] is not None else
                   f"none fails up to {_s(dl['searched_to_s'], 's')}"))
    if g["available"] and g["last_converging_db"] is not None:
        k_ok = 10 ** (g["last_converging_db"] / 20)
        txt += f"; plant gain x{k_ok:.4g} ({_s(g['last_converging_db'], 'dB')}) converges"
        if g["first_failing_db"] is not None:
            k_bad = 10 ** (g["first_failing_db"] / 20)
            txt += (f", x{k_bad:.4g} ({_s(g['first_failing_db'], 'dB')}) "
                    f"{g['first_failing_status']}")
    elif not g["available"]:
        txt += f"; gain not simulated: {g['reason']}"
    return txt + f" ({dl['runs'] + g['runs']} runs, {c['seconds']:.2g} s)"


def sweep_line(sim: dict) -> str:
    """The simulated delay sweep (``to_dict()["simulated"]``, ``--simulate``) in one line."""
    return (f"simulation stops converging at extra delay "
            f"{_s(sim['extra_delay_at_loss_s'], 's')}")


__all__ = ["confirmation_line", "crossing_lists", "describe", "sweep_line", "value_text"]
