"""Silo case files: schema, validation and every derived quantity, in one place.

A case is a small TOML file of primary parameters in SI units. ``load_case`` reads it,
checks every key against ``SCHEMA`` (type and allowed range) and returns a ``Case`` whose
``derived`` dictionary holds what the deck, the runner and the analysis need: the time
step from the Rayleigh time, the grain-size classes, the estimated grain count, the
expected outflow and descent rate, and the range of H^ = H B / L^2 the drain covers.

Coordinates follow the paper (Zhou et al.'s silo frame, section 2.1): Z up with Z = 0 at
the lower edge of the orifice. Side orifice: X in [-L, 0], orifice in the wall X = 0.
Centred bottom orifice: X in [-L, L], orifice centred on X = 0 in the floor Z = 0, and
L is the half-width as in figure 1(a).
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

G = 9.81
# Settled solid fraction used only to *estimate* grain counts before a run; the run
# measures the real one.
C_ESTIMATE = 0.56
# Beverloo-type estimate of the side-orifice discharge per unit gap, Q = C g^1/2 (b - k D)^3/2,
# fitted to runs 4-6 of Table 1 of the reference paper (B = 5 mm, D = 0.5 mm: b = 7, 9,
# 11 mm give Q = 395, 660, 900 mm^2/s). Used to plan durations, never as a result.
BEVERLOO_C = 0.37
BEVERLOO_K = 4.2


class CaseError(ValueError):
    """A case file that cannot be run; the message names the parameter."""


def _num(lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    return {"kind": "int" if integer else "float", "lo": lo, "hi": hi,
            "lo_open": lo_open, "hi_open": hi_open}


# section -> key -> (spec, default or REQUIRED)
REQUIRED = object()
SCHEMA: dict[str, dict[str, tuple[dict, object]]] = {
    "case": {
        "name": ({"kind": "str"}, REQUIRED),
        "description": ({"kind": "str"}, ""),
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
    },
    "drain": {
        "duration": (_num(0.0, 1e4, lo_open=True), None),               # s, or
        "final_height": (_num(0.0, 100.0), None),                       # m: stop when H falls below
        "transient_widths": (_num(0.0, 100.0), 1.0),                    # drawdown (in L) before the steady window
    },
}


def _check_value(section: str, key: str, value, spec: dict):
    name = f"{section}.{key}"
    kind = spec["kind"]
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise CaseError(f"{name} = {value!r}: expected a non-empty string")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{name} = {value!r}: expected true or false")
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
    return Case(params=params, derived=derive(params), source=text, path=path)


def load_case(path) -> Case:
    path = Path(path)
    if not path.is_file():
        raise CaseError(f"case file {path} does not exist")
    return parse_case(path.read_text(), path)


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
    if num["dump_interval"] > num["restart_interval"]:
        raise CaseError(f"numerics.restart_interval = {num['restart_interval']}: must be >= "
                        f"numerics.dump_interval = {num['dump_interval']}")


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
    v_mean = sum(math.pi / 6 * d ** 3 for d, _ in classes) / len(classes)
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
    if dr["duration"] is not None:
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
    return {
        "rayleigh_time": t_r,
        "timestep": dt,
        "size_classes": [{"diameter": d, "mass_fraction": w} for d, w in classes],
        "grain_volume_mean": v_mean,
        "grain_count_estimate": n_est,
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
        "particle_steps_estimate": n_est * (drain_steps + steps(0.5)),
    }
