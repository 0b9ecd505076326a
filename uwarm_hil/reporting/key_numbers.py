"""RESULTS.md's key numbers, each with the simulation that produces it.

Each entry is a template: RESULTS.md text with ``{}`` where a number stands.  Whitespace in
the template matches any whitespace, so re-wrapping a paragraph does not matter, but the
words must stay.  For each entry the runs are made (in-process simulations, cached, so a run
shared by several entries is made once), the numbers are formatted as RESULTS.md prints them,
and the file is either checked (a stale number is reported with the old and the new text) or
rewritten in place.  ``fast`` entries are the ones the test suite recomputes (a few seconds of
simulation); ``uwarm-hil results --check`` recomputes them all.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import load_controller_config, with_nominal_error
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import Model
from uwarm_hil.experiments.evaluation import metrics_of, run_paper_case
from uwarm_hil.simulation.closed_loop import Measurement, simulate
from uwarm_hil.simulation.metrics import STEADY_AFTER_S

NUMBER = r"(-?[0-9][0-9,]*(?:\.[0-9]+)?)"
OPERATING_POINT = "configs/operating-point.toml"


def f3(x: float) -> str:
    return f"{x:.3f}"


def f2(x: float) -> str:
    return f"{x:.2f}"


def sig2(x: float) -> str:
    """Two significant digits, no exponent: 67, 4.7, 0.68."""
    return f"{float(f'{x:.2g}'):g}"


def tv(x: float) -> str:
    """A torque TV as RESULTS.md prints it: one decimal below 100, else whole with commas."""
    return f"{x:.1f}" if x < 100 else f"{x:,.0f}"


def percent_more(a: float, b: float) -> str:
    """How much larger a is than b, in whole per cent."""
    return f"{100.0 * (a / b - 1.0):.0f}"


class Runs:
    """The simulations behind the numbers, each made once."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._cache: dict[tuple[Any, ...], dict[str, Any]] = {}

    def paper(self, plant: Model, law: str, measurement: Measurement = "ideal",
              duration: float = 20.0, scale: float = 1.0) -> dict[str, Any]:
        """The paper's case (stated error, the default gains x ``scale``)."""
        key = ("paper", plant, law, measurement, duration, scale)
        if key not in self._cache:
            self._cache[key] = run_paper_case(plant, law, duration, measurement, scale)[0]
        return self._cache[key]

    def error(self, *args: Any, **kwargs: Any) -> float:
        return float(self.paper(*args, **kwargs)["percent_tracking_error"])

    def tv(self, *args: Any, **kwargs: Any) -> float:
        return float(self.paper(*args, **kwargs)["chattering_tv_nm_per_s"])

    def operating_point(self, plant: Model) -> dict[str, Any]:
        """configs/operating-point.toml on the HIL sensing path, +-30 % error, 0.2 m/s, 20 s:
        the lockstep run's plant trajectory, bit for bit."""
        key = ("operating point", plant)
        if key not in self._cache:
            cfg = load_controller_config(self.root / OPERATING_POINT)
            cfg = replace(cfg, nominal=with_nominal_error(cfg.nominal, 0.3))
            plant_cfg = PlantConfig(model=plant, current=CurrentConfig(speed=0.2))
            result = simulate(cfg, plant_cfg, 20.0, "encoder")
            m = metrics_of(result)
            dtau = np.abs(np.diff(result.trace[:, 7:9], axis=0)).sum(axis=1)
            m["first_second_tv_share"] = float(dtau[:round(1.0 / result.period)].sum()
                                               / dtau.sum())
            self._cache[key] = m
        return self._cache[key]


@dataclass(frozen=True)
class KeyNumber:
    name: str
    template: str  # RESULTS.md text, "{}" for each number
    values: Callable[[Runs], tuple[str, ...]]
    fast: bool = False  # recomputed by the test suite (seconds of simulation)


def _paper_row(label: str, law: str, reported: str) -> KeyNumber:
    return KeyNumber(
        f"the paper's table: {law}",
        f"| {label} | {{}} % | {{}} % | {reported} | {{}} |",
        lambda r: (f3(r.error("paper", law)), f3(r.error("cylinder", law)),
                   tv(r.tv("paper", law))))


def _pareto_point(r: Runs, plant: Model, law: str, scale: float = 1.0) -> tuple[str, str]:
    """(error, TV) of a pareto sweep's point, as RESULTS.md prints them: 10 s, ideal sensing."""
    return (f3(r.error(plant, law, duration=10.0, scale=scale)),
            tv(r.tv(plant, law, duration=10.0, scale=scale)))


def _exp_beats_sign(r: Runs) -> tuple[str, ...]:
    exp8, sign8 = _pareto_point(r, "paper", "sm_pidfc_exp", 8.0), \
        _pareto_point(r, "paper", "sm_pidfc_sign", 8.0)
    sign4 = _pareto_point(r, "paper", "sm_pidfc_sign", 4.0)
    cylinder_exp4, cylinder_sign4 = _pareto_point(r, "cylinder", "sm_pidfc_exp", 4.0), \
        _pareto_point(r, "cylinder", "sm_pidfc_sign", 4.0)
    return exp8[0], *sign8, *sign4, cylinder_exp4[0], cylinder_sign4[0]


def _pareto_headlines(r: Runs) -> tuple[str, ...]:
    exp8, smc = _pareto_point(r, "paper", "sm_pidfc_exp", 8.0), _pareto_point(r, "paper", "smc")
    sign4 = _pareto_point(r, "paper", "sm_pidfc_sign", 4.0)
    cylinder_exp4 = _pareto_point(r, "cylinder", "sm_pidfc_exp", 4.0)
    cylinder_sign2 = _pareto_point(r, "cylinder", "sm_pidfc_sign", 2.0)
    return (*exp8, smc[1], smc[0], sign4[1], sign4[0], *cylinder_exp4, cylinder_sign2[1])


def _op_point(r: Runs) -> tuple[str, ...]:
    p, c = r.operating_point("paper"), r.operating_point("cylinder")
    return (f3(p["percent_tracking_error"]), f2(p["chattering_tv_nm_per_s"]),
            f3(c["percent_tracking_error"]), f2(c["chattering_tv_nm_per_s"]))


def _op_steady(r: Runs) -> tuple[str, ...]:
    p, c = r.operating_point("paper"), r.operating_point("cylinder")
    return (f"{STEADY_AFTER_S:g}",
            f"{100 * p['first_second_tv_share']:.0f}", f"{100 * c['first_second_tv_share']:.0f}",
            f2(p["chattering_tv_steady_nm_per_s"]), f2(c["chattering_tv_steady_nm_per_s"]),
            f2(1e3 * max(p["max_error_steady_rad"])), f2(1e3 * max(c["max_error_steady_rad"])),
            f2(1e3 * max(p["max_error_rad"])), f2(1e3 * max(c["max_error_rad"])))


KEY_NUMBERS: tuple[KeyNumber, ...] = (
    _paper_row("conventional SMC", "smc", "10 %"),
    _paper_row("SM-PIDFC, sign(s)", "sm_pidfc_sign", "2 %"),
    _paper_row(r"SM-PIDFC, exp(−α/\|s\|)·sign(s)", "sm_pidfc_exp", "0.8 %"),
    KeyNumber(
        "the paper's table, encoder path",
        "(With `--measurement encoder`, paper plant: sign {} % at {} N m/s, exp {} % at "
        "{} N m/s",
        lambda r: (f3(r.error("paper", "sm_pidfc_sign", "encoder")),
                   tv(r.tv("paper", "sm_pidfc_sign", "encoder")),
                   f3(r.error("paper", "sm_pidfc_exp", "encoder")),
                   tv(r.tv("paper", "sm_pidfc_exp", "encoder")))),
    KeyNumber(
        "the baseline below the bound (x 0.55)",
        "| conventional SMC, gain × 0.55 | {} % ({} N m/s) | {} % ({} N m/s) | 10 % |",
        lambda r: (f2(r.error("paper", "smc", scale=0.55)),
                   tv(r.tv("paper", "smc", scale=0.55)),
                   f2(r.error("paper", "smc", "encoder", scale=0.55)),
                   tv(r.tv("paper", "smc", "encoder", scale=0.55)))),
    KeyNumber(
        "the baseline's knife edge (10 s)",
        "(10 s runs: × 0.4 → {} %, × 0.6 → {} %, × 0.8 → {} %, × 1 → {} %; the 20 s table's "
        "{} % is the same gain over two circles)",
        lambda r: (sig2(r.error("paper", "smc", duration=10.0, scale=0.4)),
                   sig2(r.error("paper", "smc", duration=10.0, scale=0.6)),
                   sig2(r.error("paper", "smc", duration=10.0, scale=0.8)),
                   f3(r.error("paper", "smc", duration=10.0, scale=1.0)),
                   f3(r.error("paper", "smc"))),
        fast=True),
    KeyNumber(
        "the baseline x 0.55 on the cylinder plant",
        "On the cylinder plant (smaller model error) the same SMC gain gives {} %",
        lambda r: (f3(r.error("cylinder", "smc", scale=0.55)),)),
    KeyNumber(
        "sign against exp at equal gains",
        "at equal gains the sign variant tracks better than exp at × 1, by {} % (ideal) and "
        "{} % (encoder) on the paper plant and by {} % and {} % on the cylinder plant; at × 2 "
        "by {} % and {} % on the paper plant and {} % (ideal) on the cylinder, where with the "
        "encoder it is the other way round: sign's error is {} % larger than exp's (20 s runs)",
        lambda r: tuple(
            [percent_more(r.error(p, "sm_pidfc_exp", m, scale=s),
                          r.error(p, "sm_pidfc_sign", m, scale=s))
             for s, p, m in ((1.0, "paper", "ideal"), (1.0, "paper", "encoder"),
                             (1.0, "cylinder", "ideal"), (1.0, "cylinder", "encoder"),
                             (2.0, "paper", "ideal"), (2.0, "paper", "encoder"),
                             (2.0, "cylinder", "ideal"))]
            + [percent_more(r.error("cylinder", "sm_pidfc_sign", "encoder", scale=2.0),
                            r.error("cylinder", "sm_pidfc_exp", "encoder", scale=2.0))])),
    KeyNumber(
        "where exp beats sign (pareto, ideal, 10 s)",
        "on the paper plant only at × 8 with ideal sensing does exp track better than sign "
        "({} vs {} %, pareto sweep, 10 s) — and the sign variant then chatters at {} N m/s "
        "(at × 4 it tracks at {} % with {} N m/s); on the cylinder plant exp is already the "
        "better at × 4 ({} vs {} %)",
        _exp_beats_sign),
    KeyNumber(
        "the pareto fronts' headline points (ideal, 10 s)",
        "On the paper plant it reaches {} % at {} N·m/s (× 8); SMC needs {} N·m/s for {} % "
        "(× 1), and the sign variant {} N·m/s for {} % (× 4). On the cylinder plant exp "
        "reaches {} % at {} N·m/s (× 4); the sign variant matches that error only at "
        "{} N·m/s (× 2)",
        _pareto_headlines),
    KeyNumber(
        "the operating point (table row)",
        "| **the same, λ 15 (`configs/operating-point.toml`, HIL sensing path, 20 s)** | "
        "**{} % / {}** | **{} % / {}** |",
        _op_point),
    KeyNumber(
        "the operating point (text)",
        "with `configs/operating-point.toml`: paper plant {} % at {} N m/s, cylinder plant "
        "{} % at {} N m/s",
        _op_point),
    KeyNumber(
        "the operating point's steady state",
        "Start and steady state (steady: t ≥ {} s): the first second carries {} % (paper "
        "plant) and {} % (cylinder) of the whole-run TV; in the steady state the TV is {} and "
        "{} N m/s and the max |e| {} and {} mrad, against {} and {} mrad over the whole run",
        _op_steady),
)


def pattern(template: str) -> re.Pattern[str]:
    """The template as a regex: each "{}" a number, each run of whitespace any whitespace."""
    pieces = []
    for i, literal in enumerate(template.split("{}")):
        if i:
            pieces.append(NUMBER)
        pieces.extend(r"\s+" if part.isspace() else re.escape(part)
                      for part in re.split(r"(\s+)", literal) if part)
    return re.compile("".join(pieces))


@dataclass(frozen=True)
class Finding:
    name: str
    problem: str  # "" when the numbers are current


def _locate(text: str, entry: KeyNumber) -> re.Match[str] | str:
    matches = list(pattern(entry.template).finditer(text))
    if len(matches) != 1:
        return f"its text is found {len(matches)} times in RESULTS.md, expected once"
    return matches[0]


def findings_of(text: str, entries: tuple[Any, ...],
                locate: Callable[[str, Any], re.Match[str] | str],
                judge: Callable[[Any, re.Match[str]], str]) -> list[Finding]:
    """One finding per entry (of RESULTS.md's numbers or tables): why it is not found once,
    else ``judge``'s problem with what stands there ("" when current)."""
    findings = []
    for entry in entries:
        match = locate(text, entry)
        problem = match if isinstance(match, str) else judge(entry, match)
        findings.append(Finding(entry.name, problem))
    return findings


def check(text: str, runs: Runs, entries: tuple[KeyNumber, ...] = KEY_NUMBERS
          ) -> list[Finding]:
    """One finding per entry: empty ``problem`` when RESULTS.md prints what the runs give."""
    def judge(entry: KeyNumber, match: re.Match[str]) -> str:
        new = entry.values(runs)
        stale = [f"{o} -> {n}" for o, n in zip(match.groups(), new, strict=True) if o != n]
        return ("stale: " + ", ".join(stale)) if stale else ""

    return findings_of(text, entries, _locate, judge)


def rewritten(text: str, entries: tuple[Any, ...],
              locate: Callable[[str, Any], re.Match[str] | str],
              splice: Callable[[Any, re.Match[str]], tuple[int, int, str]]) -> str:
    """``text`` with each entry's place (``splice``: start, end, new text) rewritten; an
    entry not found once is a ValueError naming it."""
    for entry in entries:
        match = locate(text, entry)
        if isinstance(match, str):
            raise ValueError(f"{entry.name}: {match}")
        start, end, new = splice(entry, match)
        text = text[:start] + new + text[end:]
    return text


def rewrite(text: str, runs: Runs, entries: tuple[KeyNumber, ...] = KEY_NUMBERS) -> str:
    """RESULTS.md with every entry's numbers replaced by what the runs give."""
    def splice(entry: KeyNumber, match: re.Match[str]) -> tuple[int, int, str]:
        pieces, last = [], match.start()  # match.string: the text as rewritten so far
        for group, value in enumerate(entry.values(runs), start=1):
            pieces += [match.string[last:match.start(group)], value]
            last = match.end(group)
        return match.start(), last, "".join(pieces)

    return rewritten(text, entries, _locate, splice)
