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


# the paper's glass beads (section 3, from Jop et al. 2005, 2007): grain density, and the
# estimated granular volume fraction c0 it uses with the rheology
GLASS_DENSITY = 2450.0      # rho_S, kg/m^3
SOLID_FRACTION = 0.6        # c0

# the mu(I) law (3.1) of the paper's beads, from Jop et al. (2005) as the paper quotes it
# (section 3): the target of the glass-matched material's calibration
JOP_MU_I = {"mu_s": 0.38, "mu_2": 0.64, "I0": 0.279}
