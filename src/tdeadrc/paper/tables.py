"""The numbers the paper publishes (Tables 1-6 and the Section 4.7 margins), as data.

Values are transcribed from the paper; ``None`` marks an entry the paper leaves empty
("–").  ``"unstable"`` marks the runs it reports as unstable.  :func:`printed_improvement`
holds the printed P_i columns, so the report can recompute them and flag the entries that
do not follow from the paper's own values.
"""

from __future__ import annotations

UNSTABLE = "unstable"

#: experiment -> controller -> metric -> value
TABLES: dict[str, dict[str, dict[str, float | str | None]]] = {
    "4.1": {
        "ADRC-DI": {"itae": 0.5916, "rise_time": 0.6492, "settling_time": None, "overshoot": None},
        "TDE-ADRC": {"itae": 0.5480, "rise_time": 0.5806, "settling_time": None,
                     "overshoot": None},
        "PESO-ADRC": {"itae": 0.5916, "rise_time": 0.6492, "settling_time": 3.7300,
                      "overshoot": 5.9532},
        "TDE-PESO-ADRC": {"itae": 0.2771, "rise_time": 0.4946, "settling_time": 1.4223,
                          "overshoot": 2.6234},
    },
    "4.2": {
        "ADRC-DI": {"itae": 2.3790, "rise_time": 0.6525, "settling_time": 6.2432,
                    "overshoot": 29.7770},
        "TDE-ADRC": {"itae": 0.4152, "rise_time": 0.4208, "settling_time": 2.4114,
                     "overshoot": 20.3113},
        "PESO-ADRC": {"itae": 5.3570, "rise_time": 0.6715, "settling_time": 10.9744,
                      "overshoot": 43.3960},
        "TDE-PESO-ADRC": {"itae": 1.0130, "rise_time": 0.4032, "settling_time": 4.8639,
                          "overshoot": 20.8108},
    },
    "4.3": {
        "ADRC-DI": {"itae": 19.98, "rise_time": 0.6725, "settling_time": 25.8333,
                    "overshoot_0_3": 30.3688, "overshoot_20_22": 8.57},
        "TDE-ADRC": {"itae": 5.742, "rise_time": 0.4132, "settling_time": 22.9382,
                     "overshoot_0_3": 22.7978, "overshoot_20_22": 7.29},
        "PESO-ADRC": {"itae": 27.99, "rise_time": 0.6931, "settling_time": 34.4842,
                      "overshoot_0_3": 44.2609, "overshoot_20_22": 10.75},
        "TDE-PESO-ADRC": {"itae": 6.786, "rise_time": 0.4010, "settling_time": 24.3004,
                          "overshoot_0_3": 23.8516, "overshoot_20_22": 9.46},
    },
    "4.4": {
        "ADRC-DI": {"itae": 70.66, "rise_time": 0.6732, "overshoot_0_3": 49.5175,
                    "overshoot_20_22": 13.55},
        "TDE-ADRC": {"itae": 26.84, "rise_time": 0.4047, "overshoot_0_3": 31.6211,
                     "overshoot_20_22": 9.10},
        "PESO-ADRC": {"itae": UNSTABLE, "rise_time": UNSTABLE, "overshoot_0_3": UNSTABLE,
                      "overshoot_20_22": UNSTABLE},
        "TDE-PESO-ADRC": {"itae": 15.92, "rise_time": 0.4017, "overshoot_0_3": 32.0155,
                          "overshoot_20_22": 8.50},
    },
}

#: Tables 5 (TDE-ADRC) and 6 (TDE-PESO-ADRC): tau_s -> metric -> value.  "Response time"
#: is reported as settling_time; the overshoot is over the whole run.
DELAY_TABLES: dict[str, dict[float, dict[str, float]]] = {
    "TDE-ADRC": {
        0.11: {"rise_time": 0.4037, "settling_time": 35.3057, "overshoot": 22.8240, "itae": 20.15},
        0.13: {"rise_time": 0.3769, "settling_time": 35.2035, "overshoot": 21.7502, "itae": 19.32},
        0.15: {"rise_time": 0.3552, "settling_time": 34.7406, "overshoot": 25.1789, "itae": 18.69},
        0.17: {"rise_time": 0.3392, "settling_time": 34.6135, "overshoot": 31.1730, "itae": 17.31},
        0.19: {"rise_time": 0.3270, "settling_time": 28.6165, "overshoot": 43.4998, "itae": 20.50},
    },
    "TDE-PESO-ADRC": {
        0.11: {"rise_time": 0.3893, "settling_time": 33.1176, "overshoot": 31.4353, "itae": 15.06},
        0.13: {"rise_time": 0.3728, "settling_time": 33.0609, "overshoot": 36.6789, "itae": 15.60},
        0.15: {"rise_time": 0.3605, "settling_time": 32.9865, "overshoot": 43.7253, "itae": 18.23},
        0.17: {"rise_time": 0.3516, "settling_time": 32.8235, "overshoot": 58.4140, "itae": 33.17},
    },
}

#: printed P_i (%) columns: experiment -> base method -> metric -> value
PRINTED_IMPROVEMENT: dict[str, dict[str, dict[str, float]]] = {
    "4.1": {"ADRC-DI": {"itae": 7.3700, "rise_time": 10.5669},
            "PESO-ADRC": {"itae": 53.1609, "rise_time": 55.9300, "settling_time": 61.8686,
                          "overshoot": 55.9329}},
    "4.2": {"ADRC-DI": {"itae": 82.5473, "rise_time": 31.7886, "settling_time": 61.3756,
                        "overshoot": 31.7886},
            "PESO-ADRC": {"itae": 81.0901, "rise_time": 52.0444, "settling_time": 55.6796,
                          "overshoot": 52.0444}},
    "4.3": {"ADRC-DI": {"itae": 71.2613, "rise_time": 24.9301, "settling_time": 11.2069,
                        "overshoot_0_3": 24.9302, "overshoot_20_22": 14.9358},
            "PESO-ADRC": {"itae": 75.7556, "rise_time": 46.1113, "settling_time": 29.5318,
                          "overshoot_0_3": 46.1114, "overshoot_20_22": 12.0000}},
    "4.4": {"ADRC-DI": {"itae": 62.0153, "rise_time": 39.8841, "overshoot_0_3": 36.0000,
                        "overshoot_20_22": 32.8413}},
}

#: base method -> its TDE counterpart
PAIRS = {"ADRC-DI": "TDE-ADRC", "PESO-ADRC": "TDE-PESO-ADRC"}

#: Section 4.7 as published (see the stability analysis for why these cannot be the loop's)
MARGINS = {
    "TDE-ADRC": {"gain_margin_db": 24.8, "phase_crossover_rad_s": 41.8, "phase_margin_deg": 150.0,
                 "gain_crossover_rad_s": 1.64, "delay_margin_s": 1.6},
    "TDE-PESO-ADRC": {"gain_margin_db": 23.8, "phase_crossover_rad_s": 36.9,
                      "phase_margin_deg": 161.0, "gain_crossover_rad_s": 1.23,
                      "delay_margin_s": 2.28},
}

TABLE_OF_EXPERIMENT = {"4.1": 1, "4.2": 2, "4.3": 3, "4.4": 4}


def paper_value(experiment: str, controller: str, metric: str) -> float | str | None:
    """The paper's value for one table entry (``None`` where it prints none)."""
    return TABLES.get(experiment, {}).get(controller, {}).get(metric)


def recomputed_improvement(experiment: str, base: str, metric: str) -> float | None:
    """P_i recomputed from the paper's own P0 and P1 values (Eq. 23)."""
    p0 = paper_value(experiment, base, metric)
    p1 = paper_value(experiment, PAIRS[base], metric)
    if not isinstance(p0, float) or not isinstance(p1, float) or p0 == 0:
        return None
    return (p0 - p1) / p0 * 100.0


#: Section 4.7 of the paper (Gm dB, phase-crossover rad/s, Pm deg, gain-crossover rad/s, DM s)
PAPER_MARGINS: dict[str, dict[str, float]] = {
    "TDE-ADRC": {"gain_margin_db": 24.8, "phase_crossover_rad_s": 41.8,
                 "phase_margin_deg": 150.0, "gain_crossover_rad_s": 1.64,
                 "delay_margin_s": 1.6},
    "TDE-PESO-ADRC": {"gain_margin_db": 23.8, "phase_crossover_rad_s": 36.9,
                      "phase_margin_deg": 161.0, "gain_crossover_rad_s": 1.23,
                      "delay_margin_s": 2.28},
}
