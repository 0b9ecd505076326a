"""All 15 rules of the paper's Table 2, against a transcription typed here from the paper.

The table below is typed from the paper's printed Table 2 (rows s', columns s), not taken
from ``controller.fuzzy``: a rule changed in the code (or mistyped there) fails here.  The
scikit-fuzzy reference is built from this transcription too, so it is independent of the
code's RULES.  Membership sets are the project's documented choice (the paper's figures are
missing): evenly spaced triangles with shoulders, retyped here from the docstring.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.fuzzy import RULES, FuzzyScaling, mamdani_centroid
from controller.laws.steps import FuzzyTuner, kfuzz_exact

# Table 2 as printed:  s' \ s   NB  NS  ZE  PS  PB
PAPER_TABLE_2 = """
N   B   B   M   S   B
Z   B   M   S   M   B
P   B   S   M   B   B
"""
S_LABELS = ("NB", "NS", "ZE", "PS", "PB")
SDOT_LABELS = ("N", "Z", "P")
# Peaks of the evenly spaced input sets on the normalised universes [-1, 1].
S_PEAKS = dict(zip(S_LABELS, (-1.0, -0.5, 0.0, 0.5, 1.0), strict=True))
SDOT_PEAKS = dict(zip(SDOT_LABELS, (-1.0, 0.0, 1.0), strict=True))
# Centroid of each output set alone at full strength: S (0,0,.5) 1/6, M (0,.5,1) 1/2, B 5/6.
OUTPUT_CENTROID = {"S": 1.0 / 6.0, "M": 0.5, "B": 5.0 / 6.0}


def _transcription() -> dict[str, dict[str, str]]:
    table: dict[str, dict[str, str]] = {}
    for line in PAPER_TABLE_2.strip().splitlines():
        row, *outs = line.split()
        table[row] = dict(zip(S_LABELS, outs, strict=True))
    return table


TABLE = _transcription()
ALL_RULES = [(d, s) for d in SDOT_LABELS for s in S_LABELS]


def test_transcription_has_15_rules() -> None:
    assert len(ALL_RULES) == 15 and all(len(TABLE[d]) == 5 for d in SDOT_LABELS)


@pytest.mark.parametrize("sdot_label, s_label", ALL_RULES)
def test_code_rule_table_matches_the_paper(sdot_label: str, s_label: str) -> None:
    assert RULES[sdot_label][s_label] == TABLE[sdot_label][s_label]


@pytest.mark.parametrize("sdot_label, s_label", ALL_RULES)
def test_each_rule_alone_gives_its_output_centroid(sdot_label: str, s_label: str) -> None:
    """At the peak of one s set and one s' set exactly one rule fires, at full strength."""
    s, sd = S_PEAKS[s_label], SDOT_PEAKS[sdot_label]
    expected = OUTPUT_CENTROID[TABLE[sdot_label][s_label]]
    assert kfuzz_exact(s, sd) == pytest.approx(expected, abs=1e-12)
    assert float(mamdani_centroid(np.array(s), np.array(sd))) == pytest.approx(expected,
                                                                               abs=1e-12)


def _skfuzzy_from_transcription():
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    u = np.linspace(-1.0, 1.0, 2001)
    s = ctrl.Antecedent(u, "s")
    sdot = ctrl.Antecedent(u, "sdot")
    k = ctrl.Consequent(np.linspace(0.0, 1.0, 2001), "k", defuzzify_method="centroid")
    peaks = list(S_PEAKS.values())
    for i, label in enumerate(S_LABELS):
        lo, hi = peaks[max(i - 1, 0)], peaks[min(i + 1, 4)]
        s[label] = fuzz.trimf(u, [lo, peaks[i], hi])
    for label, abc in zip(SDOT_LABELS, ([-1, -1, 0], [-1, 0, 1], [0, 1, 1]), strict=True):
        sdot[label] = fuzz.trimf(u, abc)
    for label, abc in zip("SMB", ([0, 0, 0.5], [0, 0.5, 1], [0.5, 1, 1]), strict=True):
        k[label] = fuzz.trimf(k.universe, abc)
    rules = [ctrl.Rule(s[sl] & sdot[dl], k[TABLE[dl][sl]]) for dl, sl in ALL_RULES]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules), cache=False)


def test_closed_form_matches_scikit_fuzzy_built_from_the_paper_table() -> None:
    """Between the peaks (where 2-4 rules mix) too: a 9 x 5 grid of cell centres + random."""
    sim = _skfuzzy_from_transcription()
    rng = np.random.default_rng(14)
    points = [(a, b) for a in np.linspace(-0.875, 0.875, 8) for b in (-0.75, -0.25, 0.25,
                                                                      0.75)]
    points += [tuple(p) for p in rng.uniform(-1.0, 1.0, (16, 2))]
    worst = 0.0
    for s, sd in points:
        sim.input["s"], sim.input["sdot"] = s, sd
        sim.compute()
        worst = max(worst, abs(kfuzz_exact(s, sd) - sim.output["k"]))
    assert worst <= 1e-3, worst


def test_tuner_scaling_reaches_the_same_rules() -> None:
    tuner = FuzzyTuner(FuzzyScaling(s_scale=0.5, sdot_scale=5.0))
    # s = -0.25 rad/s is NS at its peak, s' = +5 rad/s^2 is P: Table 2 says S
    assert tuner(-0.25, 5.0) == pytest.approx(OUTPUT_CENTROID[TABLE["P"]["NS"]])
