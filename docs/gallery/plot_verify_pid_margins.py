"""
Verify: loop frequency response and margins against python-control
===================================================================

A PID with a filtered derivative on ``3/(s³+4s²+5s+2)``: the package's linearised loop
(:class:`tdeadrc.analysis.freqresp.LinearLoop`, broken at the plant input) against the
same loop built from transfer functions in python-control, and the margins of
``tdeadrc``'s ``allmargin`` against ``control.stability_margins``.
"""

import control
import matplotlib.pyplot as plt
import numpy as np

import tdeadrc
from tdeadrc.analysis.freqresp import LinearLoop

kp, ki, kd, tf = 2.5, 0.25, 1.0, 0.2
den = [1.0, 4.0, 5.0, 2.0]
scn = tdeadrc.load_scenario({
    "name": "pid-check", "simulation": {"dt": 0.001, "t_final": 30.0},
    "plant": {"num": [3.0], "den": den},
    "controllers": [{"name": "PID", "structure": "PID",
                     "pid": {"kp": kp, "ki": ki, "kd": kd, "tf": tf}}]})
loop = LinearLoop(scn, "PID")
s = control.tf("s")
ref = (kp + ki / s + kd * s / (tf * s + 1)) * control.tf([3.0], den)

w = np.logspace(-2, 2, 400)
ours = loop.loop(w)
theirs = ref(1j * w)
print(f"largest relative difference of L(jw): {np.max(np.abs(ours - theirs) / np.abs(theirs)):.1e}")
m = loop.margins()
gm, pm, _, wpc, wgc, _ = control.stability_margins(ref)
print(f"gain margin  tdeadrc {m.gain_margin_db:.4f} dB   python-control {20 * np.log10(gm):.4f} dB")
print(f"phase margin tdeadrc {m.phase_margin_deg:.4f} deg  python-control {pm:.4f} deg")

fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
a1.semilogx(w, 20 * np.log10(np.abs(theirs)), lw=3, alpha=0.4, label="python-control")
a1.semilogx(w, 20 * np.log10(np.abs(ours)), "--", label="tdeadrc LinearLoop")
a1.set_ylabel("|L| [dB]")
a1.legend()
a2.semilogx(w, np.degrees(np.unwrap(np.angle(theirs))), lw=3, alpha=0.4)
a2.semilogx(w, np.degrees(np.unwrap(np.angle(ours))), "--")
a2.set_ylabel("phase [deg]")
a2.set_xlabel("omega [rad/s]")
fig.tight_layout()
plt.show()
