"""The spread campaign's tables, from its summary (``campaign.summarise``)."""

from __future__ import annotations

from typing import Any

from uwarm_hil.experiments.spread import draws as D
from uwarm_hil.experiments.spread.campaign import TARGET_ERROR, TARGET_TV


def _p(g: dict[str, Any], metric: str, fmt: str) -> str:
    q = g[metric]
    return " / ".join(format(q[k], fmt) for k in ("p50", "p95", "max"))


def law_row(law: str, g: dict[str, Any]) -> str:
    return (f"| {law} | {g['n']:,} | {_p(g, 'error', '.3f')} | {_p(g, 'tv_steady', '.1f')} | "
            f"{_p(g, 'tv', '.1f')} | {_p(g, 'max_error_mrad', '.2f')} | "
            f"{100.0 * g['within_target'] / g['n']:.1f} % | {g['diverged']} |")


HEADER = ("| law | runs | error p50 / p95 / max [%] | steady TV p50 / p95 / max [N m/s] | "
          "whole-run TV p50 / p95 / max | max \\|e\\| p50 / p95 / max [mrad] | "
          f"within {TARGET_ERROR:g} % and {TARGET_TV:g} N m/s | diverged |")
RULE = "|---|---|---|---|---|---|---|---|"


def render(summary: dict[str, Any], by_reference: bool = True) -> str:
    laws = summary["laws"]
    how = (f"draw k ran with law k mod {len(laws)}" if summary.get("cycle")
           else "a law run on fewer draws ran on the first ones")
    lines = [f"### All draws ({summary['n']:,} drawn, {summary['duration_s']:g} s runs, seed "
             f"{summary['seed']}; {how})", "", HEADER, RULE]
    lines += [law_row(law, r["all"]) for law, r in laws.items()]
    for ref in D.REFERENCES if by_reference else ():
        lines += ["", f"### Reference: {ref}", "", HEADER, RULE]
        lines += [law_row(law, r[ref]) for law, r in laws.items() if ref in r]
    pair = summary.get("paired")
    if pair:
        base = pair["against"]
        lines += ["", f"Draw by draw against {base} (the same draws):", "",
                  f"| law | draws on which it tracks better than {base} | error ratio to "
                  f"{base}, p5 / p50 / p95 |", "|---|---|---|"]
        lines += [f"| {law} | {100 * q['better']:.0f} % | "
                  + " / ".join(f"{v:.3f}" for v in q["ratio"]) + " |"
                  for law, q in pair["laws"].items()]
    lines += ["", "Steady state: after 2 s. Within target: error <= "
              f"{TARGET_ERROR:g} % and steady TV <= {TARGET_TV:g} N m/s.", "",
              "### The same runs: Eq. 27, torque spectrum, saturation, the worst draw", "",
              "| law | Eq. 27 violation rate p50 / p95 | torque power above 50 Hz p50 / p95 | "
              "draws that saturated | worst draw (error) |", "|---|---|---|---|---|"]
    for law, r in laws.items():
        g = r["all"]
        lines.append(f"| {law} | {100 * g['eq27_rate']['p50']:.0f} / "
                     f"{100 * g['eq27_rate']['p95']:.0f} % | {100 * g['hf']['p50']:.2f} / "
                     f"{100 * g['hf']['p95']:.2f} % | {g['saturated']} | #{g['worst_draw']} |")
    lines.append("")
    return "\n".join(lines)
