"""The paper's tables, with SPEC defaults and nothing tuned to them.

Where the paper reproduces, entries are compared with its values; where it does not (PESO
rows, Table 4, the 4.4 PESO instability) our own values are pinned as regression anchors,
and the report explains the deviation.
"""

import pytest

from tdeadrc.paper import tables as paper

TABLE_METRICS = {
    "4.1": ("itae", "rise_time"),
    "4.2": ("itae", "rise_time", "settling_time", "overshoot"),
    "4.3": ("itae", "rise_time", "settling_time", "overshoot_0_3", "overshoot_20_22"),
}


def _rel(ours, theirs):
    return abs(ours - theirs) / abs(theirs)


@pytest.mark.parametrize("exp", ["4.1", "4.2", "4.3"])
def test_adrc_di_within_5_percent(exp, paper_results):
    res = paper_results(f"paper-{exp}")["ADRC-DI"]
    for m in TABLE_METRICS[exp]:
        if exp == "4.3" and m == "rise_time":
            continue  # Tables 2 and 3 disagree before 20 s, where nothing differs
        assert _rel(res.metrics[m], paper.paper_value(exp, "ADRC-DI", m)) <= 0.05, m


def test_43_rise_time_equals_42(paper_results):
    # the documented reason for the exception above: identical runs before 20 s
    a = paper_results("paper-4.2")["ADRC-DI"].metrics["rise_time"]
    b = paper_results("paper-4.3")["ADRC-DI"].metrics["rise_time"]
    assert a == b
    assert paper.paper_value("4.2", "ADRC-DI", "rise_time") != \
        paper.paper_value("4.3", "ADRC-DI", "rise_time")


@pytest.mark.parametrize("exp", ["4.1", "4.2"])
def test_tde_adrc_itae_within_5_percent(exp, paper_results):
    res = paper_results(f"paper-{exp}")["TDE-ADRC"]
    assert _rel(res.metrics["itae"], paper.paper_value(exp, "TDE-ADRC", "itae")) <= 0.05


@pytest.mark.parametrize("exp", ["4.1", "4.2", "4.3"])
@pytest.mark.parametrize("ctrl", ["ADRC-DI", "TDE-ADRC"])
def test_every_adrc_entry_within_20_percent(exp, ctrl, paper_results):
    res = paper_results(f"paper-{exp}")[ctrl]
    for m in TABLE_METRICS[exp]:
        assert _rel(res.metrics[m], paper.paper_value(exp, ctrl, m)) <= 0.20, (m, res.metrics[m])


@pytest.mark.parametrize("exp", ["4.1", "4.2", "4.3"])
@pytest.mark.parametrize("base,tde", list(paper.PAIRS.items()))
def test_tde_lowers_itae_and_rise_time(exp, base, tde, paper_results):
    res = paper_results(f"paper-{exp}")
    for m in ("itae", "rise_time"):
        assert res[tde].metrics[m] < res[base].metrics[m], m


# Regression anchors: our values where the paper does not reproduce (see report.md).
ANCHORS = {
    ("4.1", "TDE-PESO-ADRC"): {"itae": 0.27063328, "rise_time": 0.410643, "settling_time": 2.3110397},
    ("4.2", "PESO-ADRC"): {"itae": 3.0659101, "overshoot": 40.602758},
    ("4.2", "TDE-PESO-ADRC"): {"itae": 1.3076918, "overshoot": 23.693924},
    ("4.3", "PESO-ADRC"): {"itae": 20.759953, "overshoot_20_22": 11.484669},
    ("4.3", "TDE-PESO-ADRC"): {"itae": 7.1286249, "overshoot_20_22": 11.22607},
    ("4.4", "ADRC-DI"): {"itae": 32.015151, "overshoot_0_3": 29.349262},
    ("4.4", "TDE-ADRC"): {"itae": 14.967661, "overshoot_0_3": 13.672424},
    ("4.4", "PESO-ADRC"): {"itae": 28.423977, "overshoot_0_3": 31.285187},
    ("4.4", "TDE-PESO-ADRC"): {"itae": 15.014122, "overshoot_0_3": 33.065361},
}


@pytest.mark.parametrize("key", list(ANCHORS))
def test_regression_anchors(key, paper_results):
    exp, ctrl = key
    res = paper_results(f"paper-{exp}")[ctrl]
    assert res.status == "converged"
    for m, v in ANCHORS[key].items():
        assert res.metrics[m] == pytest.approx(v, rel=1e-6), m


def test_table4_peso_converges_here_unlike_the_paper(paper_results):
    # documented deviation: the paper reports PESO-ADRC unstable in Section 4.4
    assert paper.paper_value("4.4", "PESO-ADRC", "itae") == paper.UNSTABLE
    assert paper_results("paper-4.4")["PESO-ADRC"].converged


def test_paper_miscopied_rise_time_improvements():
    for exp, base in (("4.1", "PESO-ADRC"), ("4.2", "ADRC-DI"), ("4.3", "PESO-ADRC")):
        printed = paper.PRINTED_IMPROVEMENT[exp][base]["rise_time"]
        assert abs(printed - paper.recomputed_improvement(exp, base, "rise_time")) > 1
        os_key = "overshoot" if exp != "4.3" else "overshoot_0_3"
        assert printed == pytest.approx(paper.PRINTED_IMPROVEMENT[exp][base][os_key], abs=5e-3)
