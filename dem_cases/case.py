"""Silo case files: schema, validation and every derived quantity, in one place.

A case is a small TOML file of primary parameters in SI units. ``load_case`` reads it,
checks every key against ``SCHEMA`` (type and allowed range) and returns a ``Case`` whose
``derived`` dictionary holds what the deck, the runner and the analysis need: the time
step from the Rayleigh time, the grain-size classes, the estimated grain count, the
expected outflow and descent rate, and the range of H^ = H B / L^2 the drain covers.

Coordinates follow the silo frame of the reference paper ("Granular surface avalanching induced by drainage from a narrow silo", section 2.1): Z up with Z = 0 at
the lower edge of the orifice. Side orifice: X in [-L, 0], orifice in the wall X = 0.
Centred bottom orifice: X in [-L, L], orifice centred on X = 0 in the floor Z = 0, and
L is the half-width as in figure 1(a).
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from model.calibrate import default_z_min
from model.scales import G, sphere_volume
# Settled solid fraction used only to *estimate* grain counts before a run; the run
# measures the real one.
C_ESTIMATE = 0.56
# Beverloo-type estimate of the side-orifice discharge per unit gap, Q = C g^1/2 (b - k D)^3/2,
# fitted to this harness's first campaign (eight DEM runs, B = 4-7 mm, b = 8-12 mm,
# D = 1-1.5 mm; the paper's glass, runs 4-6 of its Table 1, gives C = 0.37, k = 4.2).
# Used to plan durations and costs, never as a result.
BEVERLOO_C = 0.36
BEVERLOO_K = 1.6
# Measured DEM throughput on this project's 2-core machines: the reference runs
# (reference/*/run.json, 7,700-62,500 grains) reached 3.6-3.9e6 particle-steps/s on one
# rank alone (2.0e6 each when two one-rank runs share the machine) and 5.8-9.6e6 on two
# ranks; `make bench` gives 1.85-1.94x for two ranks over one on the demo case (9,216
# grains, 5.1-5.4e6 on one rank: small beds run faster per grain). Beyond two ranks a
# parallel efficiency of 0.8 per rank is assumed here, and `make estimate NP>2` adds the
# efficiency from the measured load balance (parallel_line).
THROUGHPUT_PER_RANK = 3.8e6
SPEEDUP_TWO_RANKS = 1.85
EFFICIENCY_MANY_RANKS = 0.8


class CaseError(ValueError):
    """A case file that cannot be run; the message names the parameter."""


def _num(lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    return {"kind": "int" if integer else "float", "lo": lo, "hi": hi,
            "lo_open": lo_open, "hi_open": hi_open}


# section -> key -> (spec, default or REQUIRED)
REQUIRED = object()
SCHEMA: dict[str, dict[str, tuple[dict, object]]] = {
    "case": {
        "name": ({"kind": "name"}, REQUIRED),
        "description": ({"kind": "text"}, ""),
        "campaign": ({"kind": "bool"}, False),
    },
    "geometry": {
        "width": (_num(1e-4, 10.0, lo_open=True), REQUIRED),            # L, m
        "gap": (_num(1e-4, 1.0, lo_open=True), REQUIRED),               # B, m
        "height": (_num(1e-4, 100.0, lo_open=True), REQUIRED),          # silo wall height above Z = 0, m
        "fill_height": (_num(1e-4, 100.0, lo_open=True), REQUIRED),     # H at the start of drainage, m
        "orifice_opening": (_num(1e-5, 10.0, lo_open=True), REQUIRED),  # b, m
        "orifice_height": (_num(0.0, 10.0), 0.0),                       # lower edge above floor, m
        "orifice": ({"kind": "choice", "choices": ("side", "bottom")}, "side"),
        # a pre-cut start (side orifice): the fill is made higher, cut along a plane at this
        # angle (deg) through fill_height at mid-width, falling towards the orifice, and
        # settled again before the orifice opens; 0 keeps the flat fill
        "precut_angle": (_num(0.0, 40.0), 0.0),
    },
    "grains": {
        "diameter": (_num(1e-5, 0.1, lo_open=True), REQUIRED),          # mean D, m
        "polydispersity": (_num(0.0, 0.3), 0.10),                       # half-width of the uniform size range / D
        "size_classes": (_num(1, 21, integer=True), 5),
        "density": (_num(1.0, 30000.0), 2450.0),                        # rho_s, kg/m^3
    },
    "contact": {
        "youngs_modulus": (_num(1e4, 1e12), 2.5e7),                      # Pa (softened)
        "poisson_ratio": (_num(0.0, 0.5, hi_open=True), 0.25),
        "restitution": (_num(0.05, 1.0), 0.6),
        "friction": (_num(0.0, 2.0), 0.5),                              # grain-grain
        "wall_friction": (_num(0.0, 2.0), math.tan(math.radians(13.1))),  # front/back walls
        "side_wall_friction": (_num(0.0, 2.0), 0.5),                    # side walls and floor
        "rolling_friction": (_num(0.0, 1.0), 0.0),                      # 0 disables (model cdt)
    },
    "numerics": {
        "timestep_fraction": (_num(0.0, 1.0, lo_open=True), 0.20),      # dt / Rayleigh time
        "dump_interval": (_num(0.0, 100.0, lo_open=True), 0.02),        # s
        "restart_interval": (_num(0.0, 1000.0, lo_open=True), 0.25),    # s
        "thermo_interval": (_num(0.0, 100.0, lo_open=True), 0.01),      # s
        "settle_ke": (_num(0.0, 1.0, lo_open=True), 1e-11),             # J per grain, end of settling
        "settle_max_time": (_num(0.0, 100.0, lo_open=True), 2.0),       # s
        "jam_window": (_num(0.0, 100.0, lo_open=True), 0.2),            # s without outflow = jam
        "seed": (_num(10001, 2**31 - 1, integer=True), 32452843),
        # how the drain's box is cut among the NP ranks: "auto" (X slabs up to 2 ranks,
        # else the X x Z grid of squarest cells), "x" (X slabs), or "<px>x<pz>"
        "grid": ({"kind": "grid"}, "auto"),
    },
    "drain": {
        "duration": (_num(0.0, 1e4, lo_open=True), None),               # s, or
        "final_height": (_num(0.0, 100.0), None),                       # m: stop when H falls below
        "transient_widths": (_num(0.0, 100.0), 1.0),                    # drawdown (in L) before the steady window
        # how the coarse-graining opens the steady window: once the surface angle is
        # stationary (never before transient_widths), or at transient_widths exactly
        "steady_start": ({"kind": "choice", "choices": ("stationary", "fixed")}, "stationary"),
        "windows": (_num(1, 50, integer=True), 4),                      # descent windows of the layer
        # a recirculating drain: the grains metered out are replaced by as many inserted
        # above the surface at recirculate_rate (kg/s, the expected discharge), so that H
        # stays at fill_height and every frame after the transient is steady. Serves the
        # deep flow only: the re-inserted grains change the avalanching layer
        "recirculate": ({"kind": "bool"}, False),
        "recirculate_rate": (_num(0.0, 1e3, lo_open=True), None),
        # how the grains are put back: "rain" inserts them at recirculate_rate into a slab
        # 0.3 L above the mean surface, falling at 0.5 m/s (fine for the deep flow, not for
        # the layer); "gentle" puts back, every reinsert_interval, the grains missing from
        # the fill's count (a count feedback that holds H), spread over columns of
        # reinsert_column D across the width, each into a slab whose lowest grain clears
        # the column's highest grain by reinsert_gap D, released at reinsert_speed (m/s,
        # downwards; 0 at rest)
        "reinsert": ({"kind": "choice", "choices": ("rain", "gentle")}, "rain"),
        "reinsert_gap": (_num(0.0, 20.0), 0.5),
        "reinsert_column": (_num(1.5, 20.0), 3.0),
        "reinsert_interval": (_num(0.0, 1.0, lo_open=True), 0.02),
        "reinsert_speed": (_num(0.0, 5.0), 0.0),
    },
    "output": {
        # per-grain stress (kinetic and contact parts) and front/back wall forces in the
        # drain dumps, for the stress and wall-traction fields; off keeps plain runs light
        "stresses": ({"kind": "bool"}, False),
    },
}

# Columns of the drain dumps (binary dumps carry no names): positions and velocities, and
# with output.stresses the per-grain stress times volume of LIGGGHTS's compute stress/atom
# (ke and pair parts; LAMMPS convention, the negative of the pressure tensor: tensile
# positive, Pa m^3) and the force of the front plus back walls on the grain (N): its x and
# z components and the normal component, pushing into the gap (positive).
DUMP_COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius")
STRESS_COLUMNS = ("sk_xx", "sk_yy", "sk_zz", "sk_xz", "sc_xx", "sc_yy", "sc_zz", "sc_xz",
                  "wf_x", "wf_z", "wf_n")


# Strings reach the LIGGGHTS deck (which executes `shell` lines): a case name is a file
# name of lower-case letters, digits and hyphens; a description is one line of printable
# ASCII, rendered into a comment.
NAME_RE = re.compile(r"[a-z0-9][a-z0-9-]{0,63}")
GRID_RE = re.compile(r"auto|x|[0-9]{1,4}x[0-9]{1,4}")
DESCRIPTION_MAX = 200


def _check_value(section: str, key: str, value, spec: dict):
    name = f"{section}.{key}"
    kind = spec["kind"]
    if kind == "name":
        if not isinstance(value, str) or not NAME_RE.fullmatch(value):
            raise CaseError(f"{name} = {value!r}: allowed are 1-64 characters of a-z, 0-9 and '-', "
                            "starting with a letter or digit")
        return value
    if kind == "text":
        if not isinstance(value, str):
            raise CaseError(f"{name} = {value!r}: expected a string")
        bad = [ch for ch in value if not (" " <= ch <= "~") or ch == "&"]
        if bad:
            raise CaseError(f"{name} = {value!r}: allowed is one line of printable ASCII without "
                            f"'&' (found {bad[0]!r} at position {value.index(bad[0])})")
        if len(value) > DESCRIPTION_MAX:
            raise CaseError(f"{name}: {len(value)} characters; allowed range is [0, {DESCRIPTION_MAX}]")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{name} = {value!r}: expected true or false")
        return value
    if kind == "grid":
        if not isinstance(value, str) or not GRID_RE.fullmatch(value):
            raise CaseError(f"{name} = {value!r}: allowed values are \"auto\", \"x\" or "
                            "\"<px>x<pz>\" with px, pz in [1, 4096] (e.g. \"2x4\")")
        if value not in ("auto", "x") and not all(1 <= int(n) <= 4096 for n in value.split("x")):
            raise CaseError(f"{name} = {value!r}: px and pz must lie in [1, 4096]")
        return value
    if kind == "choice":
        if value not in spec["choices"]:
            raise CaseError(f"{name} = {value!r}: allowed values are {', '.join(spec['choices'])}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CaseError(f"{name} = {value!r}: expected a number")
    if kind == "int" and not isinstance(value, int):
        raise CaseError(f"{name} = {value!r}: expected an integer")
    if not math.isfinite(value):
        raise CaseError(f"{name} = {value!r}: must be finite")
    lo, hi = spec["lo"], spec["hi"]
    bad_lo = lo is not None and (value <= lo if spec["lo_open"] else value < lo)
    bad_hi = hi is not None and (value >= hi if spec["hi_open"] else value > hi)
    if bad_lo or bad_hi:
        lb = "(" if spec["lo_open"] else "["
        rb = ")" if spec["hi_open"] else "]"
        raise CaseError(f"{name} = {value!r}: allowed range is {lb}{lo}, {hi}{rb}")
    return float(value) if kind == "float" else int(value)


@dataclass
class Case:
    params: dict
    derived: dict
    source: str = ""
    path: Path | None = None
    name: str = field(init=False)

    def __post_init__(self):
        self.name = self.params["case"]["name"]

    def to_json(self) -> str:
        return json.dumps({"params": self.params, "derived": self.derived,
                           "toml": self.source}, indent=2, sort_keys=True)


def parse_case(text: str, path: Path | None = None) -> Case:
    """Validate TOML text and return a Case with all derived values."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path or 'case'}: not valid TOML: {exc}") from None
    params: dict = {}
    for section in raw:
        if section not in SCHEMA:
            raise CaseError(f"unknown section [{section}]; allowed sections are {', '.join(SCHEMA)}")
        if not isinstance(raw[section], dict):
            raise CaseError(f"{section} = {raw[section]!r}: expected a table [{section}]")
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        for key in given:
            if key not in keys:
                raise CaseError(f"unknown key {section}.{key}; allowed keys are {', '.join(keys)}")
        out = {}
        for key, (spec, default) in keys.items():
            if key in given:
                out[key] = _check_value(section, key, given[key], spec)
            elif default is REQUIRED:
                raise CaseError(f"missing required key {section}.{key}")
            else:
                out[key] = default
        params[section] = out
    _check_consistency(params)
    derived = derive(params)
    _check_derived(params, derived)
    return Case(params=params, derived=derived, source=text, path=path)


def load_case(path) -> Case:
    path = Path(path)
    if not path.is_file():
        raise CaseError(f"case file {path} does not exist")
    case = parse_case(path.read_text(), path)
    if case.name != path.stem:
        raise CaseError(f"case.name = {case.name!r}: must match the file name {path.name!r} "
                        f"(allowed value: {path.stem!r})")
    return case


def _check_consistency(p: dict):
    g, gr, num, dr = p["geometry"], p["grains"], p["numerics"], p["drain"]
    D = gr["diameter"]
    if g["orifice_opening"] < 5 * D:
        raise CaseError(f"geometry.orifice_opening = {g['orifice_opening']}: must be >= 5 D = "
                        f"{5 * D:g} m (smaller openings jam)")
    if g["gap"] < 3 * D:
        raise CaseError(f"geometry.gap = {g['gap']}: must be >= 3 D = {3 * D:g} m")
    if g["width"] < 10 * D:
        raise CaseError(f"geometry.width = {g['width']}: must be >= 10 D = {10 * D:g} m")
    if num["timestep_fraction"] > 0.25:
        raise CaseError(f"numerics.timestep_fraction = {num['timestep_fraction']}: allowed range "
                        "is (0, 0.25] of the Rayleigh time")
    if g["orifice"] == "side" and g["orifice_opening"] >= g["fill_height"]:
        raise CaseError(f"geometry.fill_height = {g['fill_height']}: must exceed the orifice "
                        f"opening {g['orifice_opening']} m")
    if g["orifice"] == "bottom" and g["orifice_opening"] >= 2 * g["width"]:
        raise CaseError(f"geometry.orifice_opening = {g['orifice_opening']}: must be below the "
                        f"silo's full width 2 L = {2 * g['width']:g} m")
    if g["fill_height"] + 2 * D > g["height"]:
        raise CaseError(f"geometry.fill_height = {g['fill_height']}: the fill does not fit the box; "
                        f"allowed range is (0, height - 2 D] = (0, {g['height'] - 2 * D:g}] m")
    if g["orifice"] == "bottom" and g["orifice_height"] != 0.0:
        raise CaseError(f"geometry.orifice_height = {g['orifice_height']}: a bottom orifice sits in "
                        "the floor; allowed value is 0")
    if (dr["duration"] is None) == (dr["final_height"] is None):
        raise CaseError("drain: give exactly one of drain.duration (s) or drain.final_height (m)")
    if dr["final_height"] is not None and dr["final_height"] >= g["fill_height"]:
        raise CaseError(f"drain.final_height = {dr['final_height']}: allowed range is "
                        f"[0, fill_height) = [0, {g['fill_height']})")
    if dr["recirculate"]:
        if dr["duration"] is None:
            raise CaseError(f"drain.final_height = {dr['final_height']}: a recirculating drain keeps "
                            "H at fill_height; give drain.duration (s) instead")
        if dr["recirculate_rate"] is None and dr["reinsert"] == "rain":
            raise CaseError("drain.recirculate_rate: missing; a recirculating drain needs the mass "
                            "rate (kg/s) at which grains are re-inserted, the expected discharge; "
                            "allowed range is (0, 1000]")
        need = recirculation_zone(g, D)[1] + D
        if dr["reinsert"] == "gentle":
            # the slabs follow the surface: its high end at up to 35 deg, plus the slab
            need = g["fill_height"] + 0.5 * g["width"] * math.tan(math.radians(35.0)) + (
                dr["reinsert_gap"] + 6.0) * D
        if g["height"] < need:
            raise CaseError(f"geometry.height = {g['height']}: a recirculating drain inserts grains "
                            f"up to {need - D:.4g} m (above the tilted surface); allowed range is "
                            f">= {need:.4g} m")
    elif dr["reinsert"] != "rain":
        raise CaseError(f"drain.reinsert = {dr['reinsert']!r}: only used with drain.recirculate = true")
    elif dr["recirculate_rate"] is not None:
        raise CaseError(f"drain.recirculate_rate = {dr['recirculate_rate']}: only used with "
                        "drain.recirculate = true")
    if g["precut_angle"] > 0:
        if g["orifice"] != "side":
            raise CaseError(f"geometry.precut_angle = {g['precut_angle']}: a pre-cut surface needs a "
                            "side orifice (geometry.orifice = \"side\"); allowed value here is 0")
        top = precut_fill_height(g, D)
        if top + 2 * D > g["height"]:
            raise CaseError(f"geometry.precut_angle = {g['precut_angle']}: the fill before the cut "
                            f"reaches {top:.4g} m (fill_height + L/2 tan(angle) + 2 D), above "
                            f"height - 2 D = {g['height'] - 2 * D:.4g} m; allowed are angles with "
                            f"fill_height + L/2 tan(angle) + 4 D <= height")
        if g["fill_height"] - 0.5 * g["width"] * math.tan(math.radians(g["precut_angle"])) \
                <= g["orifice_opening"]:
            raise CaseError(f"geometry.precut_angle = {g['precut_angle']}: the cut's low end at the "
                            "orifice wall lies below the orifice's top; allowed are angles with "
                            "fill_height - L/2 tan(angle) > orifice_opening")
    if num["dump_interval"] > num["restart_interval"]:
        raise CaseError(f"numerics.restart_interval = {num['restart_interval']}: must be >= "
                        f"numerics.dump_interval = {num['dump_interval']}")


def steady_rows(params, H, H0, drawdown=None):
    """The steady drain, given the mean surface height H (m, array) and its height H0 at
    the opening: the surface has drawn down by drain.transient_widths x L (the paper's
    transient, section 3) and H is at least b + L/4, so that the tilted surface (about
    27 deg) stays clear of the orifice; below that the outflow slows. The one rule used by
    the runner's outflow checks and by analysis.coarse_grain. ``drawdown`` (m, array):
    the drawdown to test instead of H0 - H; a recirculating drain passes the metered
    volume over the silo's cross-section (recirculated_drawdown), the drawdown the same
    outflow would have made without re-insertion."""
    import numpy as np
    g = params["geometry"]
    H = np.asarray(H, float)
    clear = H >= g["orifice_opening"] + 0.25 * g["width"]
    drawn = (H0 - H) if drawdown is None else np.asarray(drawdown, float)
    drawn = drawn >= params["drain"].get("transient_widths", 1.0) * g["width"]
    return clear & drawn


def recirculated_drawdown(metered_count, grain_volume, span, gap, c0):
    """The drawdown (m) the metered grains would have made without re-insertion: their
    volume at the bulk packing c0 over the silo's cross-section span x B: the height those
    grains would fill above a floor at 0 (surface_height_from_count)."""
    return surface_height_from_count(metered_count, grain_volume, span, gap, c0, 0.0)


# Where a recirculating drain re-inserts grains, in heights above fill_height: above the
# high end of the tilted surface (0.3 L above the mean covers angles up to 31 deg), 4 D
# deep, so that they rain onto the surface from at most about 0.6 L + 6 D.
RECIRC_ZONE_L = 0.3
RECIRC_ZONE_D = (2.0, 6.0)


def precut_fill_height(geometry: dict, D: float) -> float:
    """How high a pre-cut case is filled before the cut (m): the cut plane's high end at
    the far wall, fill_height + L/2 tan(precut_angle), plus 2 D."""
    a = math.radians(geometry.get("precut_angle", 0.0))
    return geometry["fill_height"] + 0.5 * geometry["width"] * math.tan(a) + 2 * D


def recirculation_zone(geometry: dict, D: float) -> tuple[float, float]:
    """Lower and upper height (m, silo frame) of the re-insertion region."""
    base = geometry["fill_height"] + RECIRC_ZONE_L * geometry["width"]
    return base + RECIRC_ZONE_D[0] * D, base + RECIRC_ZONE_D[1] * D


def surface_height(x, z, r, xmin, xmax, D):
    """Mean free-surface height of a bed: the top of the highest grain in each column of
    width 2 D, averaged over the columns."""
    import numpy as np
    edges = np.arange(xmin, xmax + 1e-12, 2 * D)
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    top = np.full(len(edges) - 1, -np.inf)
    np.maximum.at(top, idx, z + r)
    return float(np.mean(top[np.isfinite(top)]))


def bulk_solid_fraction(x, z, r, xmin, xmax, zfloor, H, B, D):
    """Solid fraction of the interior of a settled bed of surface height H: 3 D above the
    floor, 3 D below the surface and 1 D from the side walls (the walls' layering
    excluded). One definition for the runner's fill.json and the coarse-graining's c0."""
    import numpy as np
    lo, hi = zfloor + 3 * D, H - 3 * D
    inside = (z > lo) & (z < hi) & (x > xmin + D) & (x < xmax - D)
    return float(np.sum(sphere_volume(r[inside])) / ((hi - lo) * (xmax - xmin - 2 * D) * B))


def surface_height_from_count(atoms, grain_volume, span, gap, c0, zfloor):
    """Mean surface height (m) of a bed of ``atoms`` grains of mean volume
    ``grain_volume`` at the bulk packing c0: zfloor + N v / (span B c0). The one rule of
    the runner's steady window and of the coarse-graining's H(t)."""
    import numpy as np
    return zfloor + np.asarray(atoms, float) * grain_volume / (span * gap * c0)


GRAINS_MAX = 10_000_000
DEEP_TOP_BELOW_SURFACE = 0.6   # in L: see derive()


def deep_rows_top(h_open, h_end, L):
    """The planning rule for the highest usable deep row of a steady window from h_open
    down to h_end (see derive()): DEEP_TOP_BELOW_SURFACE x L below the surface height a
    quarter into the window."""
    return h_open - 0.25 * (h_open - h_end) - DEEP_TOP_BELOW_SURFACE * L


def deep_rows_top_needed(b, D):
    """The lowest top of the deep rows that keeps 4 rows of cell D above the fit's default
    z_min, clear of the orifice's near field."""
    return default_z_min(b, D) + 4 * D
DUMP_STEPS_MIN = 100


def _check_derived(p: dict, d: dict):
    """What can be known to fail before the DEM runs: no steady window, absurd sizes."""
    g, dr, num = p["geometry"], p["drain"], p["numerics"]
    L = g["width"]
    if d["grain_count_estimate"] > GRAINS_MAX:
        raise CaseError(f"geometry: about {d['grain_count_estimate']:,} grains; allowed range is "
                        f"[1, {GRAINS_MAX:,}] (width {L} m, gap {g['gap']} m, fill {g['fill_height']} m)")
    if num["dump_interval"] < DUMP_STEPS_MIN * d["timestep"]:
        raise CaseError(f"numerics.dump_interval = {num['dump_interval']}: allowed range is "
                        f">= {DUMP_STEPS_MIN} time steps = {DUMP_STEPS_MIN * d['timestep']:.3g} s")
    # the steady window (steady_rows): the surface has drawn down by
    # transient_widths x L and stays above b + L/4, and above the final height
    h_clear = g["orifice_opening"] + 0.25 * L
    if dr["recirculate"]:
        # H stays put: the steady window opens after the transient's outflow, planned at
        # the expected rate (allowed to be 50 % slow), and needs 3 dump frames after it
        t_open = 1.5 * d["transient_time_estimate"] + 3 * num["dump_interval"]
        if dr["duration"] < t_open:
            raise CaseError(
                f"drain.duration = {dr['duration']}: a recirculating drain's steady window opens "
                f"after drain.transient_widths x L = {dr['transient_widths'] * L:g} m of metered "
                f"outflow, about {d['transient_time_estimate']:.3g} s (planned 50 % slow) plus 3 "
                f"frames; allowed range is >= {t_open:.3g} s")
        if g["fill_height"] <= h_clear:
            raise CaseError(f"geometry.fill_height = {g['fill_height']} m: must exceed b + L/4 = "
                            f"{h_clear:g} m for a steady window")
        return
    h_open = g["fill_height"] - dr["transient_widths"] * L
    h_end = d["H_end_estimate"]
    if dr["duration"] is not None:
        # the drawdown of a fixed duration is a planning estimate: allow it to be 50 % low
        h_end = g["fill_height"] - 1.5 * (g["fill_height"] - h_end)
    h_low = max(h_clear, h_end)
    if g["fill_height"] <= h_low:
        # no transient can help: the fill itself is not above the lowest steady height
        which = ("b + L/4 = orifice_opening + width / 4" if h_clear >= h_end
                 else "the final height (drain.final_height, or where drain.duration ends)")
        raise CaseError(
            f"geometry.fill_height = {g['fill_height']} m: no steady window can exist; the steady "
            f"drain needs the surface above {h_low:g} m ({which}), so fill_height must exceed "
            f"{h_low:g} m (or the orifice be smaller than {g['fill_height'] - 0.25 * L:g} m)")
    if h_open <= h_low:
        raise CaseError(
            f"drain.transient_widths = {dr['transient_widths']}: no steady window is left; the "
            f"surface must draw down {dr['transient_widths'] * L:g} m from fill_height "
            f"{g['fill_height']} m and still stay above {h_low:g} m (b + L/4 or the final "
            f"height); allowed range is [0, {(g['fill_height'] - h_low) / L:.3g})")


def rayleigh_time(radius: float, density: float, youngs: float, poisson: float) -> float:
    """Rayleigh wave transit time across a sphere, pi r (rho/G)^1/2 / (0.1631 nu + 0.8766)."""
    shear = youngs / (2.0 * (1.0 + poisson))
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson + 0.8766)


def size_classes(D: float, poly: float, n: int) -> list[tuple[float, float]]:
    """Diameters and mass fractions of n classes discretising a number-uniform size range
    [D (1 - poly), D (1 + poly)]; LIGGGHTS weighs templates by mass."""
    if n == 1 or poly == 0.0:
        return [(D, 1.0)]
    d = [D * (1 - poly + 2 * poly * (i + 0.5) / n) for i in range(n)]
    m = [x ** 3 for x in d]
    s = sum(m)
    return [(x, w / s) for x, w in zip(d, m)]


def derive(p: dict) -> dict:
    g, gr, c, num, dr = p["geometry"], p["grains"], p["contact"], p["numerics"], p["drain"]
    D = gr["diameter"]
    classes = size_classes(D, gr["polydispersity"], gr["size_classes"])
    dmin = min(d for d, _ in classes)
    t_r = rayleigh_time(dmin / 2, gr["density"], c["youngs_modulus"], c["poisson_ratio"])
    dt = num["timestep_fraction"] * t_r
    # mean grain volume by number (classes are number-uniform)
    v_mean = sum(sphere_volume(d / 2) for d, _ in classes) / len(classes)
    L, B = g["width"], g["gap"]
    span = 2 * L if g["orifice"] == "bottom" else L
    fill_depth = g["fill_height"] + g["orifice_height"]
    n_est = int(C_ESTIMATE * span * B * fill_depth / v_mean)
    b = g["orifice_opening"]
    q_side = BEVERLOO_C * math.sqrt(G) * max(b - BEVERLOO_K * D, 0.0) ** 1.5
    # bottom orifice: total outflow per gap ~ twice the side estimate; Q (per half) = q_side
    q_est = q_side
    hdot = -q_est / L
    h_final = dr["final_height"]
    if dr["recirculate"]:
        # H stays at fill_height; the transient is the time of transient_widths x L of
        # drawdown at the expected rate (recirculated_drawdown)
        duration = dr["duration"]
        h_end = g["fill_height"]
    elif dr["duration"] is not None:
        duration = dr["duration"]
        h_end = max(g["fill_height"] + hdot * duration, 0.0)
    else:
        duration = (g["fill_height"] - h_final) / max(-hdot, 1e-12)
        h_end = h_final
    steps = lambda t: max(int(round(t / dt)), 1)
    # thermo | dump | restart intervals (in steps): every restart step has a thermo row,
    # from which a resumed run continues the meter's totals
    thermo_every = steps(min(num["thermo_interval"], num["dump_interval"]))
    dump_every = thermo_every * max(int(round(num["dump_interval"] / (thermo_every * dt))), 1)
    restart_every = dump_every * max(int(round(num["restart_interval"] / num["dump_interval"])), 1)
    drain_steps = dump_every * max(int(math.ceil(duration / (dump_every * dt))), 1)
    d = {
        "rayleigh_time": t_r,
        "timestep": dt,
        "size_classes": [{"diameter": d, "mass_fraction": w} for d, w in classes],
        "grain_volume_mean": v_mean,
        "grain_count_estimate": n_est,
        # grains inserted by the fill: more than stay for a pre-cut start
        "fill_insert_count": n_est if g.get("precut_angle", 0.0) == 0 else int(
            C_ESTIMATE * span * B * (precut_fill_height(g, D) + g["orifice_height"]) / v_mean),
        "span": span,
        "discharge_estimate": q_est,
        "hdot_estimate": hdot,
        "drain_duration_estimate": duration,
        "drain_steps": drain_steps,
        "dump_every": dump_every,
        "restart_every": restart_every,
        "thermo_every": thermo_every,
        "settle_steps_max": steps(num["settle_max_time"]),
        "H_start": g["fill_height"],
        "H_end_estimate": h_end,
        "Hhat_start": g["fill_height"] * B / L ** 2,
        "Hhat_end_estimate": h_end * B / L ** 2,
        # the fill settles for about 0.4 s; the drain's grain count falls linearly with H
        # (and stays at the fill's in a recirculating drain, h_end = fill_height)
        "particle_steps_estimate": int(n_est * (steps(0.4) + drain_steps * 0.5 * (
            1 + (h_end + g["orifice_height"]) / fill_depth))),
        "transient_time_estimate": dr["transient_widths"] * L / max(-hdot, 1e-12),
        "dump_columns": list(DUMP_COLUMNS + (STRESS_COLUMNS if p["output"]["stresses"] else ())),
    }
    # the deep rows the fit can use: a row enters when it lies below the avalanching layer
    # in at least a quarter of the steady frames (model.calibrate), and in the runs of this
    # harness (L = 30-45 D, surface angle 22-27 deg) the deep region ends about 0.6 L below
    # the mean surface height (the tilted surface's low end near the orifice wall plus the
    # layer). So the highest usable row sits about 0.6 L below the height reached a quarter
    # into the steady window.
    h_open = g["fill_height"] - (0.0 if dr["recirculate"] else dr["transient_widths"] * L)
    d["deep_rows_top_estimate"] = deep_rows_top(h_open, h_end, L)
    d["z_min_default"] = default_z_min(b, D)
    d["deep_rows_top_needed"] = deep_rows_top_needed(b, D)
    # binary dumps: 8 bytes per column per grain, the grain count falling linearly with H
    n_mean = n_est * 0.5 * (1 + (h_end + g["orifice_height"]) / fill_depth)
    d["dump_frames"] = drain_steps // dump_every
    d["dump_bytes_estimate"] = int(d["dump_frames"] * n_mean * 8 * len(d["dump_columns"]))
    return d


def processor_grid(params: dict, np_: int) -> tuple[int, int]:
    """(px, pz) of the drain's box for np_ ranks, from numerics.grid: "x" gives np_ x 1;
    "auto" gives np_ x 1 up to 2 ranks (the measured X slabs, balanced by the deck's
    recentring) and beyond that the X x Z grid of squarest cells over the silo's span
    and fill depth (analysis.decomposition.grid_shape); "<px>x<pz>" must multiply to np_."""
    choice = params["numerics"].get("grid", "auto")
    if choice == "x" or (choice == "auto" and np_ <= 2):
        return np_, 1
    if choice == "auto":
        from analysis.decomposition import grid_shape
        g = params["geometry"]
        span = g["width"] * (2 if g["orifice"] == "bottom" else 1)
        return grid_shape(np_, span, g["fill_height"] + g["orifice_height"])
    px, pz = (int(n) for n in choice.split("x"))
    if px * pz != np_:
        raise CaseError(f"numerics.grid = {choice!r}: {px} x {pz} = {px * pz} ranks, but NP = {np_}; "
                        f"allowed are grids of exactly NP ranks, \"auto\" or \"x\"")
    return px, pz


def speedup(np_: int) -> float:
    if np_ <= 1:
        return 1.0
    if np_ == 2:
        return SPEEDUP_TWO_RANKS
    return EFFICIENCY_MANY_RANKS * np_


def deep_rows_warning(derived: dict) -> str | None:
    """A warning when the steady window's deep region will not reach clear of the orifice's
    near field: fewer than 4 rows of cell D above the fit's z_min."""
    top, need = derived.get("deep_rows_top_estimate"), derived.get("deep_rows_top_needed")
    if top is None or need is None or top >= need:   # None: rendered before this estimate
        return None
    return (f"warning: the deep rows seen in a quarter of the steady window reach about "
            f"Z = {top * 1e3:.0f} mm, below z_min + 4 D = {need * 1e3:.0f} mm: the fit "
            f"will fall back to rows in the orifice's near field; fill higher or stop the "
            f"drain higher (drain.final_height)")


def cost_estimate(derived: dict, np_: int) -> dict:
    """Expected cost of a case from its derived values: particle-steps over the measured
    throughput of this project's machines (THROUGHPUT_PER_RANK, SPEEDUP_TWO_RANKS)."""
    ps = derived["particle_steps_estimate"]
    wall = ps / (THROUGHPUT_PER_RANK * speedup(np_))
    return {"grains": derived["grain_count_estimate"], "drain_steps": derived["drain_steps"],
            "particle_steps": ps, "np": np_, "wall_time_s": wall, "core_hours": wall * np_ / 3600,
            "dump_frames": derived.get("dump_frames", 0), "dump_bytes": derived.get("dump_bytes_estimate", 0)}


def cost_line(name: str, derived: dict, np_: int) -> str:
    c = cost_estimate(derived, np_)
    h, m = divmod(int(c["wall_time_s"] // 60), 60)
    return (f"[estimate] {name}: ~{c['grains']:,} grains, {c['drain_steps']:,} drain steps, "
            f"{c['particle_steps']:.2e} particle-steps; expected wall time {h:d} h {m:02d} min "
            f"on {np_} rank(s)" + (f" at an assumed efficiency of {EFFICIENCY_MANY_RANKS:g} (the line below "
                                   "gives the measured one)" if np_ > 2 else "")
            + f" ({c['core_hours']:.2f} core-hours); {c['dump_frames']:,} dumps, "
            f"{_size(c['dump_bytes'])}")


def parallel_line(case, np_: int) -> str:
    """The expected efficiency at np_ ranks from the committed decomposition measurement
    (analysis.decomposition), for the decks' X slabs and for an X x Z grid; the line above
    assumes EFFICIENCY_MANY_RANKS."""
    from pathlib import Path

    from analysis import decomposition as dc
    meas = dc.measured(Path(__file__).resolve().parent.parent)
    if meas is None:
        return (f"[estimate] {case.name}: no committed decomposition measurement "
                "(scripts/decomposition.py on a run's dumps): the efficiency above is assumed")
    p, d = case.params, case.derived
    g, D = p["geometry"], p["grains"]["diameter"]
    span = g["width"] * (2 if g["orifice"] == "bottom" else 1)
    h_mean = 0.5 * (g["fill_height"] + d["H_end_estimate"]) + g["orifice_height"]
    est = dc.parallel_estimate(meas, np_, span, h_mean, D, d["grain_count_estimate"], 1.5 * D)
    parts = []
    for lay, name in (("x-slabs", "X slabs (numerics.grid = \"x\")"),
                      ("grid", "X x Z grid (the decks' layout beyond 2 ranks, numerics.grid = \"auto\")")):
        e = est[lay]
        wall = d["particle_steps_estimate"] / (THROUGHPUT_PER_RANK * np_ * e["efficiency"])
        h, m = divmod(int(wall // 60), 60)
        parts.append(f"{name}: efficiency {e['efficiency']:.2f} (imbalance {e['imbalance']:.2f}, "
                     f"{e['ghosts_per_grain']:.2f} ghosts per grain), {h:d} h {m:02d} min")
    return (f"[estimate] {case.name} on {np_} ranks, from the load balance measured on "
            f"{meas['case']}: " + "; ".join(parts) + ". Not measured: communication between "
            "nodes (the ghost cost is calibrated on one node's two-rank speed-up)")


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000


def main(argv=None):
    import argparse
    import sys
    ap = argparse.ArgumentParser(description="Cost of a case before running it")
    ap.add_argument("case", nargs="+", help="case TOML file(s)")
    ap.add_argument("--np", type=int, default=2)
    a = ap.parse_args(argv)
    if not 1 <= a.np <= 100000:
        sys.exit(f"error: np = {a.np}: allowed range is [1, 100000]")
    for path in a.case:
        try:
            case = load_case(path)
        except CaseError as exc:
            sys.exit(f"error: {exc}")
        print(cost_line(case.name, case.derived, a.np))
        if a.np > 2:
            print(parallel_line(case, a.np))
        warning = deep_rows_warning(case.derived)
        if warning:
            print(f"[estimate] {case.name}: {warning}")


if __name__ == "__main__":
    main()
