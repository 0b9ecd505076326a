"""Numbers for people: three significant figures, thousands separated, no exponent."""

from __future__ import annotations

import math


def sig3(value: float) -> str:
    """12.04 -> '12.0', 0.1223 -> '0.122', 37120 -> '37,100', 0 -> '0', NaN -> '-'."""
    v = float(value)
    if not math.isfinite(v):
        return "-"
    if v == 0.0:
        return "0"
    exponent = math.floor(math.log10(abs(v)))
    if exponent >= 2:
        return f"{round(v, 2 - exponent):,.0f}"
    return f"{v:.{2 - exponent}f}"
