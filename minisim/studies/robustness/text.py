"""How the study's figures are printed in its report and tables: a number, a CI, a cell's
settings, a Markdown table (shared by the report, the command's headline and the analyses)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any


def num(x: float | None, digits: int = 1) -> str:
    """A figure as the report prints it ("–" for none)."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    text = f"{x:.{digits}f}"
    return "0.0" if text in ("-0.0", "-0") else text.replace("-", "−")


def ci(pair: Sequence[float | None] | None) -> str:
    if not pair or pair[0] is None or pair[1] is None:
        return ""
    return f"[{num(pair[0])}, {num(pair[1])}]"


def cell_label(cell: Mapping[str, Any]) -> str:
    """A cell's settings by their last key part (``miss_rate=0.1, false_rate=0``)."""
    parts = [f"{k.rpartition('.')[2]}={setting_text(v)}" for k, v in cell["settings"].items()]
    return ", ".join(parts) or "(no grid)"


def setting_text(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
