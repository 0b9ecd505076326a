"""The fuzzy gain tuner of Section 4 (Table 2): kfuzz = FIS(s, s').

The paper's membership-function figures (Fig. 4-5) are missing, so the sets are chosen here
and documented: normalised universes, evenly spaced triangles with shoulders at the ends.

* input ``s``  (normalised s / s_scale, clipped to [-1, 1]):
  NB (-1,-1,-0.5) NS (-1,-0.5,0) ZE (-0.5,0,0.5) PS (0,0.5,1) PB (0.5,1,1)
* input ``s'`` (normalised s' / sdot_scale, clipped to [-1, 1]): N (-1,-1,0) Z (-1,0,1) P (0,1,1)
* output ``kfuzz`` on [0, 1]: S (0,0,0.5) M (0,0.5,1) B (0.5,1,1)

Inference is what the text says: Mamdani, AND = min, implication = min, aggregation = max,
centroid defuzzification.  (Eq. 31 prints a centre-average formula that contradicts the text;
it is not used: docs/paper-errata.md E12-E13.)  Three evaluators of the same system:

* ``build_skfuzzy_system``: scikit-fuzzy, the independent reference (20-60 ms a call);
* ``mamdani_centroid``: exact, vectorised numpy (the aggregate is piecewise linear, so the
  centroid is integrated exactly between its breakpoints): for plots and as a second check;
* ``controller.laws.steps.kfuzz_exact`` / ``fuzzy_gain`` / ``FuzzyTuner``: the same exact
  centroid in closed form and plain floats, a few microseconds a call, with the law steps
  that call it in the 1 kHz loop (and, compiled, in the batch).  (A bilinear table on a
  401^2 grid was tried first: 0.002 worst error at the rule kinks, over budget; the closed
  form has none.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from uwarm_common.config import Bounds, Range, check_bounds

S_SETS = {"NB": (-1.0, -1.0, -0.5), "NS": (-1.0, -0.5, 0.0), "ZE": (-0.5, 0.0, 0.5),
          "PS": (0.0, 0.5, 1.0), "PB": (0.5, 1.0, 1.0)}
SDOT_SETS = {"N": (-1.0, -1.0, 0.0), "Z": (-1.0, 0.0, 1.0), "P": (0.0, 1.0, 1.0)}
K_SETS = {"S": (0.0, 0.0, 0.5), "M": (0.0, 0.5, 1.0), "B": (0.5, 1.0, 1.0)}

# Table 2: RULES[sdot][s] -> kfuzz
RULES: dict[str, dict[str, str]] = {
    "N": {"NB": "B", "NS": "B", "ZE": "M", "PS": "S", "PB": "B"},
    "Z": {"NB": "B", "NS": "M", "ZE": "S", "PS": "M", "PB": "B"},
    "P": {"NB": "B", "NS": "S", "ZE": "M", "PS": "B", "PB": "B"},
}


def _tri(x: np.ndarray, abc: tuple[float, float, float]) -> np.ndarray:
    a, b, c = abc
    x = np.asarray(x, dtype=float)
    left = np.ones_like(x) if b == a else (x - a) / (b - a)
    right = np.ones_like(x) if c == b else (c - x) / (c - b)
    return np.clip(np.minimum(left, right), 0.0, 1.0)


def firing_strengths(s_n: np.ndarray, sdot_n: np.ndarray) -> dict[str, np.ndarray]:
    """Per output set, the max over its rules of min(mu_s, mu_sdot)."""
    s_n = np.clip(np.asarray(s_n, dtype=float), -1.0, 1.0)
    sdot_n = np.clip(np.asarray(sdot_n, dtype=float), -1.0, 1.0)
    mu_s = {k: _tri(s_n, v) for k, v in S_SETS.items()}
    mu_d = {k: _tri(sdot_n, v) for k, v in SDOT_SETS.items()}
    w = {k: np.zeros(np.broadcast(s_n, sdot_n).shape) for k in K_SETS}
    for d_label, row in RULES.items():
        for s_label, out in row.items():
            w[out] = np.maximum(w[out], np.minimum(mu_s[s_label], mu_d[d_label]))
    return w


def _lines() -> list[tuple[float, float, float, float]]:
    """The non-vertical edges of the output triangles as (slope, intercept, lo, hi)."""
    lines = []
    for a, b, c in K_SETS.values():
        if b > a:
            lines.append((1.0 / (b - a), -a / (b - a), a, b))
        if c > b:
            lines.append((-1.0 / (c - b), c / (c - b), b, c))
    return lines


def mamdani_centroid(s_n: np.ndarray, sdot_n: np.ndarray) -> np.ndarray:
    """Exact Mamdani min/max centroid, vectorised over inputs.

    mu(y) = max_k min(w_k, tri_k(y)) is piecewise linear; between consecutive candidate
    breakpoints (vertices, edge-meets-level points, edge-edge crossings) it is linear, so
    the trapezoid rule integrates mu and y*mu exactly.
    """
    w = firing_strengths(s_n, sdot_n)
    shape = np.broadcast(np.asarray(s_n), np.asarray(sdot_n)).shape
    levels = np.stack([w[k].reshape(-1) for k in K_SETS], axis=1)  # (P, 3)
    lines = _lines()
    fixed = sorted({v for abc in K_SETS.values() for v in abc})
    for i, (m1, c1, _, _) in enumerate(lines):
        for m2, c2, _, _ in lines[i + 1 :]:
            if m1 != m2:
                fixed.append((c2 - c1) / (m1 - m2))
    cand = [np.broadcast_to(np.array(fixed), (levels.shape[0], len(fixed)))]
    for m, c, _, _ in lines:
        cand.append((levels - c) / m)  # where this edge meets each level
    y = np.clip(np.concatenate(cand, axis=1), 0.0, 1.0)
    y.sort(axis=1)
    mu = np.zeros_like(y)
    for j, abc in enumerate(K_SETS.values()):
        mu = np.maximum(mu, np.minimum(levels[:, j : j + 1], _tri(y, abc)))
    dy = np.diff(y, axis=1)
    a, b = y[:, :-1], y[:, 1:]
    fa, fb = mu[:, :-1], mu[:, 1:]
    area = np.sum(dy * (fa + fb) / 2.0, axis=1)
    moment = np.sum(dy * (a * (2 * fa + fb) + b * (fa + 2 * fb)) / 6.0, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(area > 0, moment / area, 0.5)
    return z.reshape(shape)


def build_skfuzzy_system(resolution: int = 1001):
    """The same system in scikit-fuzzy (reference only; imports it lazily: it is slow)."""
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    u_in = np.linspace(-1.0, 1.0, resolution)
    s = ctrl.Antecedent(u_in, "s")
    sdot = ctrl.Antecedent(u_in, "sdot")
    k = ctrl.Consequent(np.linspace(0.0, 1.0, resolution), "kfuzz", defuzzify_method="centroid")
    for label, abc in S_SETS.items():
        s[label] = fuzz.trimf(s.universe, list(abc))
    for label, abc in SDOT_SETS.items():
        sdot[label] = fuzz.trimf(sdot.universe, list(abc))
    for label, abc in K_SETS.items():
        k[label] = fuzz.trimf(k.universe, list(abc))
    rules = [ctrl.Rule(s[s_label] & sdot[d_label], k[out])
             for d_label, row in RULES.items() for s_label, out in row.items()]
    system = ctrl.ControlSystem(rules)
    return ctrl.ControlSystemSimulation(system, cache=False)


@dataclass(frozen=True)
class FuzzyScaling:
    """Input scaling gains: s and s' are divided by these before the normalised FIS."""

    s_scale: float = 0.5  # [rad/s]
    sdot_scale: float = 5.0  # [rad/s^2]

    BOUNDS: ClassVar[Bounds] = {"s_scale": Range(0.0, 1e6, low_open=True, unit="rad/s"),
                                "sdot_scale": Range(0.0, 1e6, low_open=True, unit="rad/s^2")}

    def __post_init__(self) -> None:
        if not (self.s_scale > 0 and self.sdot_scale > 0):
            raise ValueError("fuzzy s_scale and sdot_scale must be > 0")
        check_bounds(self, self.BOUNDS)
