"""One formatter for the numbers in the studies' Markdown tables."""
from __future__ import annotations

import math


def cell(value: float | None, digits: int = 2, scale: float = 1.0) -> str:
    """``value * scale`` with ``digits`` decimals, or "-" when there is no value (None or not finite).

    scale 100 writes a fraction as a percentage: cell(0.4567, 1, 100) == "45.7".
    """
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value * scale:.{digits}f}"
