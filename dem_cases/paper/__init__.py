"""Published data of the reference paper, as committed files (not numbers in code)."""
from __future__ import annotations

import csv
from pathlib import Path

HERE = Path(__file__).parent


def table1() -> list[dict]:
    """Table 1 (table1.csv): one dict per run, numbers as floats (run as int)."""
    with open(HERE / "table1.csv") as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        return [{k: (int(v) if k == "run" else float(v)) for k, v in r.items()} for r in rows]
