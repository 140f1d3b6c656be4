"""Render a case into a run directory: the LIGGGHTS deck, its STL meshes and case.json.

    python -m dem_cases.render dem_cases/cases/demo.toml runs/demo

Meshes (ASCII STL, metres):
- ``wall.stl``: the wall that carries the orifice (side: the plane X = 0 with a gap for
  0 <= Z <= b; bottom: the floor Z = 0 with a gap for |X| <= b/2, plus the side wall
  X = +L) and, for the side orifice, the floor.
- ``gate.stl``: the rectangle that closes the orifice while the silo fills.
- ``meter.stl``: the metering plane just outside the orifice (the harness's "scale").
- ``catch.stl``: a second metering plane that catches grains dropping along the outer
  face of the orifice wall, so that every grain leaving through the orifice is counted.
"""
from __future__ import annotations

import argparse
import math
import string
import sys
from pathlib import Path

from .atomic import atomic_write
from model.scales import G

from .case import DUMP_COLUMNS, Case, load_case, recirculation_zone

TEMPLATE = Path(__file__).with_name("template") / "in.silo.tmpl"


class _AtTemplate(string.Template):
    delimiter = "@"  # LIGGGHTS itself uses ${...}


class DeckError(ValueError):
    """A rendered deck that could run something it should not."""


# template keys whose value is several deck lines written by the harness itself
MULTILINE_KEYS = frozenset({"recirc_block", "template_fixes", "stress_setup", "wall_variables",
                            "precut_block", "chunk_run", "gentle_block"})

# deck expressions of the dump columns named in dem_cases.case.DUMP_COLUMNS/STRESS_COLUMNS
DUMP_NAMES = {c: c for c in DUMP_COLUMNS}
DUMP_NAMES.update({"sk_xx": "c_sk[1]", "sk_yy": "c_sk[2]", "sk_zz": "c_sk[3]", "sk_xz": "c_sk[5]",
                   "sc_xx": "c_sc[1]", "sc_yy": "c_sc[2]", "sc_zz": "c_sc[3]", "sc_xz": "c_sc[5]",
                   "wf_x": "v_wf_x", "wf_z": "v_wf_z", "wf_n": "v_wf_n"})
# the force of the front (y = 0) and back (y = B) walls on each grain (walls with
# store_force yes): along x and z, and normal, positive pushing into the gap
WALL_FORCE_VARIABLES = [
    "variable wf_x atom f_force_wall_front[1]+f_force_wall_back[1]",
    "variable wf_z atom f_force_wall_front[3]+f_force_wall_back[3]",
    "variable wf_n atom f_force_wall_front[2]-f_force_wall_back[2]",
]
STRESS_SETUP = ["compute sk all stress/atom ke", "compute sc all stress/atom pair", *WALL_FORCE_VARIABLES]


def comment_text(text: str) -> str:
    """Text safe inside a deck comment: printable ASCII only (LIGGGHTS ends a line only at
    a newline) and no '&', which would continue the comment onto the next line."""
    return "".join(ch if " " <= ch <= "~" and ch != "&" else "?" for ch in text)


def render_template(template: str, values: dict) -> str:
    """Substitute @{key} line by line. A value may span lines only for the keys in
    MULTILINE_KEYS; a value placed in a comment line is passed through comment_text; and
    no line of the result may be a `shell` command (LIGGGHTS executes it), whatever the
    values hold."""
    out = []
    for n, line in enumerate(template.splitlines(), 1):
        keys = {m.group("braced") or m.group("named")
                for m in _AtTemplate.pattern.finditer(line) if m.group("braced") or m.group("named")}
        vals = {}
        for k in keys:
            v = str(values[k])
            if line.lstrip().startswith("#"):
                v = comment_text(v)
            elif "\n" in v and k not in MULTILINE_KEYS:
                raise DeckError(f"template line {n}: value of @{{{k}}} spans lines: {v!r}")
            vals[k] = v
        out.append(_AtTemplate(line).substitute(vals) if keys else line)
    text = "\n".join(out) + "\n"
    check_deck(text)
    return text


def check_deck(text: str):
    """Refuse a deck with a `shell` command: the harness's decks never need one."""
    for n, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if words and words[0].lower() == "shell":
            raise DeckError(f"rendered deck line {n} is a shell command: {line!r}")


def next_prime(n: int) -> int:
    """Smallest prime >= n: LIGGGHTS refuses random seeds that are not primes > 10000."""
    n = max(n, 10007)
    while any(n % k == 0 for k in range(2, int(n ** 0.5) + 1)):
        n += 1
    return n


def _rect(p0, p1, p2, p3):
    """Two triangles of the quadrilateral p0-p1-p2-p3 (counter-clockwise)."""
    return [(p0, p1, p2), (p0, p2, p3)]


def stl_text(name: str, triangles) -> str:
    lines = [f"solid {name}"]
    for a, b, c in triangles:
        u = [b[i] - a[i] for i in range(3)]
        v = [c[i] - a[i] for i in range(3)]
        n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
        norm = math.sqrt(sum(x * x for x in n)) or 1.0
        lines.append("  facet normal {:.6e} {:.6e} {:.6e}".format(*(x / norm for x in n)))
        lines.append("    outer loop")
        for p in (a, b, c):
            lines.append("      vertex {:.9e} {:.9e} {:.9e}".format(*p))
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {name}")
    return "\n".join(lines) + "\n"


def wall_triangles(case: Case, top: float) -> list:
    """The mesh of the side walls and the floor, up to height ``top`` (the far side wall
    and the front/back walls are LIGGGHTS primitives): the orifice wall above the orifice
    and the floor (side orifice), or the floor around the opening and the wall at x = L
    (bottom orifice)."""
    g = case.params["geometry"]
    L, B, b = g["width"], g["gap"], g["orifice_opening"]
    zf = -g["orifice_height"]
    if g["orifice"] == "side":
        wall = (_rect((0, 0, b), (0, B, b), (0, B, top), (0, 0, top))
                + _rect((-L, 0, zf), (0, 0, zf), (0, B, zf), (-L, B, zf)))
        if zf < 0:  # wall strip between the floor and the orifice's lower edge
            wall += _rect((0, 0, zf), (0, B, zf), (0, B, 0), (0, 0, 0))
        return wall
    h = b / 2
    return (_rect((-L, 0, 0), (-h, 0, 0), (-h, B, 0), (-L, B, 0))
            + _rect((h, 0, 0), (L, 0, 0), (L, B, 0), (h, B, 0))
            + _rect((L, 0, 0), (L, B, 0), (L, B, top), (L, 0, top)))


# The X x Z grid's pre-cut walls (the deck's "grid_z"): tops every GRID_DZ_L x L below the
# full wall, down to where the orifice, the meter and (recirculating) the re-insertion
# region still fit; the box top follows the highest grain plus GRID_MARGIN_L x L + 2 D (a
# grain rises little in a draining bed; the margin also covers the tilted surface's
# high end between two checks of the top), and lies GRID_PAD_D x D above the wall's top.
GRID_DZ_L = 0.1
GRID_MARGIN_L = 0.25
GRID_PAD_D = 1.0


def grid_walls(case: Case) -> dict:
    """Tops of the pre-cut walls and the deck's grid variables."""
    p = case.params
    g, D = p["geometry"], p["grains"]["diameter"]
    L, b, top = g["width"], g["orifice_opening"], g["height"]
    dz = GRID_DZ_L * L
    margin = GRID_MARGIN_L * L + 2 * D
    lowest = b + 3 * D + margin   # the meter plane reaches b + 3 D (side orifice)
    if p["drain"].get("recirculate"):
        lowest = max(lowest, recirculation_zone(g, D)[1] + D)
    k_max = max(int(math.floor((top - lowest) / dz)), 0)
    return {"wall_top": top, "grid_dz": dz, "grid_pad": GRID_PAD_D * D, "grid_margin": margin,
            "grid_k_max": k_max, "tops": [top - k * dz for k in range(k_max + 1)]}


def geometry(case: Case) -> dict:
    """Box, walls, insertion region and meshes of a case (all in metres)."""
    p, d = case.params, case.derived
    g = p["geometry"]
    D = p["grains"]["diameter"]
    L, B, b = g["width"], g["gap"], g["orifice_opening"]
    side = g["orifice"] == "side"
    zf = -g["orifice_height"]
    top = g["height"]
    dmax = max(c["diameter"] for c in d["size_classes"])
    out_len = 3 * D  # the box reaches this far past the orifice wall (side)
    if side:
        xmin, xmax = -L, 0.0
        # centred on the silo's width: equal halves of the grains on 2 ranks
        box_x = (-L - out_len, out_len)
        box_z = (zf - 6 * D, None)
        meter_x = 1.5 * D
        wall = wall_triangles(case, top)
        gate = _rect((0, 0, 0), (0, B, 0), (0, B, b), (0, 0, b))
        meter = _rect((meter_x, 0, zf - 5 * D), (meter_x, B, zf - 5 * D),
                      (meter_x, B, b + 3 * D), (meter_x, 0, b + 3 * D))
        catch = _rect((0, 0, zf - 5 * D), (meter_x, 0, zf - 5 * D),
                      (meter_x, B, zf - 5 * D), (0, B, zf - 5 * D))
        meter_side, catch_side = "1.0 0.0 0.0", "0.0 0.0 -1.0"
    else:
        xmin, xmax = -L, L
        box_x = (-L - D, L + D)
        box_z = (-8 * D, None)
        h = b / 2
        wall = wall_triangles(case, top)
        gate = _rect((-h, 0, 0), (h, 0, 0), (h, B, 0), (-h, B, 0))
        meter = _rect((-L, 0, -3 * D), (L, 0, -3 * D), (L, B, -3 * D), (-L, B, -3 * D))
        # a second plane below the first, never reached in practice: keeps one deck for both
        catch = _rect((-L, 0, -6 * D), (L, 0, -6 * D), (L, B, -6 * D), (-L, B, -6 * D))
        meter_side, catch_side = "0.0 0.0 -1.0", "0.0 0.0 -1.0"
    # random sequential insertion reaches a volume fraction of ~0.25 in a narrow gap: size the region for 0.22
    n = d.get("fill_insert_count", d["grain_count_estimate"])
    span = xmax - xmin
    ins_h = n * d["grain_volume_mean"] / (0.22 * (span - 1.2 * dmax) * (B - 1.1 * dmax))
    ins_zlo = zf + dmax
    ins_zhi = ins_zlo + ins_h
    box_zhi = max(top, ins_zhi) + 2 * D
    return {
        "xmin": xmin, "xmax": xmax, "zfloor": zf, "height": top,
        "box_xlo": box_x[0], "box_xhi": box_x[1], "box_ylo": -0.1 * D, "box_yhi": B + 0.1 * D,
        "box_zlo": box_z[0], "box_zhi": box_zhi,
        "ins_xlo": xmin + 0.6 * dmax, "ins_xhi": xmax - 0.6 * dmax,
        "ins_ylo": 0.55 * dmax, "ins_yhi": B - 0.55 * dmax,
        "ins_zlo": ins_zlo, "ins_zhi": ins_zhi, "n_insert": n,
        "meshes": {"wall": wall, "gate": gate, "meter": meter, "catch": catch},
        "meter_side": meter_side, "catch_side": catch_side,
    }


def recirculation_block(case: Case, geo: dict, seeds: list, tmpl_fixes: list, pdd: list) -> str:
    """The drain stage's re-insertion (drain.recirculate): the particle templates of the
    fill again (fixes are not in a restart file) and grains inserted at the metered rate
    into a slab above the tilted surface (dem_cases.case.recirculation_zone)."""
    p = case.params
    D = p["grains"]["diameter"]
    dmax = max(c["diameter"] for c in case.derived["size_classes"])
    zlo, zhi = recirculation_zone(p["geometry"], D)
    seed = next_prime(seeds[-1] + 1)
    # insert every thermo interval: the meter and the inserted totals share the thermo rows
    lines = [
        "# Recirculation: the grains metered out are replaced by as many inserted above the",
        "# surface at the expected discharge, so that H stays at the fill height (the ratio",
        "# of the inserted to the metered mass is checked by the runner)",
        *tmpl_fixes,
        f"fix pdd all particledistribution/discrete {seeds[1]} {len(pdd)} {' '.join(pdd)}",
        f"region reins block {geo['xmin'] + 0.6 * dmax:.8g} {geo['xmax'] - 0.6 * dmax:.8g} "
        f"{0.55 * dmax:.8g} {p['geometry']['gap'] - 0.55 * dmax:.8g} {zlo:.8g} {zhi:.8g} units box",
        f"fix reins all insert/rate/region seed {seed} distributiontemplate pdd nparticles INF "
        f"massrate {p['drain']['recirculate_rate']:.8g} insert_every {case.derived['thermo_every']} "
        "overlapcheck yes all_in yes vel constant 0.0 0.0 -0.5 region reins",
    ]
    return "\n".join(lines)


def gentle_columns(case: Case, geo: dict) -> list[tuple[float, float]]:
    """The x ranges (m) of the gentle re-insertion's columns: the silo's span cut into
    equal columns of about drain.reinsert_column D."""
    D = case.params["grains"]["diameter"]
    span = geo["xmax"] - geo["xmin"]
    n = max(int(round(span / (case.params["drain"]["reinsert_column"] * D))), 2)
    w = span / n
    return [(geo["xmin"] + k * w, geo["xmin"] + (k + 1) * w) for k in range(n)]


def gentle_block(case: Case, geo: dict, seeds: list, tmpl_fixes: list, pdd: list) -> tuple[str, str]:
    """The gentle re-insertion (drain.reinsert = "gentle"): its set-up, run once per drain
    process where the rain's fix would be, and its loop, which replaces the drain chunk's
    `run`. Every reinsert_interval the grains missing from the fill's count (n_target,
    passed by the runner) are inserted at once into the union of thin slabs, one per
    column, each lying reinsert_gap D above its column's highest landed grain (the grains land
    from about that height, not from 0.3 L), spread over the columns by their volumes, so
    by their widths. Each insertion draws a new seed from a rendered list of primes. The
    insertion runs one step on its own, so that the inserted totals (gins_n, gins_m, in
    the thermo rows) are counted before the next thermo row."""
    p, d = case.params, case.derived
    D = p["grains"]["diameter"]
    dr = p["drain"]
    dmax = max(c["diameter"] for c in d["size_classes"])
    B = p["geometry"]["gap"]
    cols = gentle_columns(case, geo)
    every = max(int(round(dr["reinsert_interval"] / d["timestep"])), 1)
    n_seeds = d["drain_steps"] // every + 10
    pool = [next_prime(seeds[-1] + 1)]
    while len(pool) < n_seeds:
        pool.append(next_prime(pool[-1] + 1))
    wall = 0.05 * D
    setup = [
        "# Gentle re-insertion: the grains metered out are put back every reins_every steps,",
        "# as many as are missing from the fill's count n_target (a count feedback that holds",
        "# H), into thin slabs just above the surface of each column (see gentle_chunk below)",
        *tmpl_fixes,
        f"fix pdd all particledistribution/discrete {seeds[1]} {len(pdd)} {' '.join(pdd)}",
        f"variable reins_every equal {every}",
        f"variable g_lift equal {dr['reinsert_gap'] * D:.8g}   # gap between the highest grain's top and the slab",
        f"variable g_rtop equal {0.5 * dmax:.8g}",
        f"variable g_slab equal {2.5 * dmax:.8g}     # slab thickness: a grain fits with 1.5 D of play",
        f"variable g_speed equal {dr['reinsert_speed']:.8g}",
        # a grain still falling from the last insertion is not the surface: the columns'
        # highest grains are taken among those slower downwards than half the speed a grain
        # released at reinsert_speed gains over one interval
        f"variable g_landed atom vz>-{0.5 * (G * dr['reinsert_interval'] + dr['reinsert_speed']):.6g}",
        "group gland variable g_landed",
        "variable gins_n equal 0",
        "variable gins_m equal 0",
    ]
    for k, (x0, x1) in enumerate(cols, 1):
        lo = x0 + (wall if k == 1 else 0.0)
        hi = x1 - (wall if k == len(cols) else 0.0)
        setup.append(f"region gcol{k} block {x0:.8g} {x1:.8g} -1.0 1.0 -1.0 1.0 units box")
        setup.append(f"variable gx{k}a equal {lo:.8g}")
        setup.append(f"variable gx{k}b equal {hi:.8g}")
        setup.append(f"region gslab{k} block {lo:.8g} {hi:.8g} {wall:.8g} {B - wall:.8g} 1.0 1.001 units box")
    names = " ".join(f"gslab{k}" for k in range(1, len(cols) + 1))
    setup.append(f"region gunion union {len(cols)} {names} units box")
    for i in range(0, len(pool), 16):
        head = "variable gseed index " if i == 0 else "    "
        tail = " &" if i + 16 < len(pool) else ""
        setup.append(head + " ".join(str(q) for q in pool[i:i + 16]) + tail)
    loop = [
        "# Gentle re-insertion's loop (drain.reinsert = \"gentle\"): sub-chunks of reins_every",
        "# steps up to the chunk's end s_next; before each, the missing grains are inserted",
        "label gentle_chunk",
        "variable g_now equal $(step)",
        "if \"${g_now} >= ${s_next}\" then \"jump SELF gentle_chunk_back\"",
        "variable g_sub equal $(v_g_now+v_reins_every)",
        "if \"${g_sub} > ${s_next}\" then \"variable g_sub equal ${s_next}\"",
        "variable g_miss equal $(v_n_target-atoms)",
        "if \"${g_miss} > 0\" then \"jump SELF gentle_insert\"",
        "run            ${g_sub} upto",
        "jump SELF gentle_chunk",
        "label gentle_insert",
        "region gunion delete",
        "group gland delete",
        "group gland variable g_landed",
    ]
    for k in range(1, len(cols) + 1):
        loop += [
            f"variable gz{k} equal $(bound(gland,zmax,gcol{k}))",
            f"variable gz{k} equal $((v_gz{k}>v_Zfloor)*v_gz{k}+(v_gz{k}<=v_Zfloor)*v_Zfloor)",
            f"region gslab{k} delete",
            f"region gslab{k} block ${{gx{k}a}} ${{gx{k}b}} {wall:.8g} {B - wall:.8g} "
            f"$(v_gz{k}+v_g_rtop+v_g_lift) $(v_gz{k}+v_g_rtop+v_g_lift+v_g_slab) units box",
        ]
    loop += [
        f"region gunion union {len(cols)} {names} units box",
        "next gseed",
        "fix gins all insert/pack seed ${gseed} distributiontemplate pdd vel constant 0.0 0.0 -${g_speed} &",
        "    insert_every once overlapcheck yes all_in yes particles_in_region ${g_miss} region gunion ntry_mc 10000",
        "run            1",
        "variable gins_n equal $(v_gins_n+f_gins[1])",
        "variable gins_m equal $(v_gins_m+f_gins[2])",
        "unfix gins",
        "if \"${g_sub} > $(step)\" then \"run ${g_sub} upto\"",
        "jump SELF gentle_chunk",
    ]
    return "\n".join(setup), "\n".join(loop)


def precut_block(case: Case) -> tuple[str, str]:
    """The fill's pre-cut (geometry.precut_angle > 0): once settled, the grains above the
    plane through (-L/2, fill_height) falling at the angle towards the orifice wall are
    deleted, and the bed settles again."""
    g = case.params["geometry"]
    a = math.radians(g["precut_angle"])
    if g["precut_angle"] == 0:
        return ("# (flat fill: geometry.precut_angle = 0)",) * 2
    init = "variable cut_done equal 0"
    block = "\n".join([
        f"# Pre-cut surface at {g['precut_angle']:g} deg through fill_height at mid-width, then settle again",
        "if \"${cut_done} == 0\" then \"variable cut_done equal 1\" &",
        f"   \"region precut plane {-0.5 * g['width']:.8g} 0.0 {g['fill_height']:.8g} "
        f"{math.sin(a):.8g} 0.0 {math.cos(a):.8g} units box\" &",
        "   \"delete_atoms region precut\" \"print 'SILO-PRECUT atoms $(atoms)'\" \"jump SELF settle_loop\"",
    ])
    return init, block


def deck_text(case: Case) -> str:
    p, d = case.params, case.derived
    geo = geometry(case)
    c, num = p["contact"], p["numerics"]
    rolling = c["rolling_friction"] > 0
    stresses = p["output"]["stresses"]
    seeds = [next_prime(num["seed"])]
    for _ in range(len(d["size_classes"]) + 2):
        seeds.append(next_prime(seeds[-1] + 1))
    classes = d["size_classes"]
    tmpl_fixes = []
    pdd = []
    for i, cl in enumerate(classes):
        tmpl_fixes.append(f"fix pts{i + 1} all particletemplate/sphere {seeds[3 + i]} atom_type 1 "
                          f"density constant ${{rho}} radius constant {cl['diameter'] / 2:.9e}")
        pdd.append(f"pts{i + 1} {cl['mass_fraction']:.9f}")
    recirc = p["drain"].get("recirculate", False)
    gentle = recirc and p["drain"].get("reinsert", "rain") == "gentle"
    if gentle:
        recirc_text, gentle_text = gentle_block(case, geo, seeds, tmpl_fixes, pdd)
        chunk_run = "jump SELF gentle_chunk\nlabel gentle_chunk_back"
        thermo_extra = " v_gins_n v_gins_m"
    else:
        recirc_text = (recirculation_block(case, geo, seeds, tmpl_fixes, pdd) if recirc
                       else "# (no recirculation: drain.recirculate = false)")
        gentle_text = "# (no gentle re-insertion: drain.reinsert = \"rain\" or no recirculation)"
        chunk_run = "run            ${s_next} upto"
        thermo_extra = " f_reins[1] f_reins[2]" if recirc else ""
    precut_init, precut_text = precut_block(case)
    values = dict(
        recirc_block=recirc_text, gentle_block=gentle_text, chunk_run=chunk_run,
        precut_init=precut_init, precut_block=precut_text,
        thermo_extra=thermo_extra,
        name=case.name, description=p["case"]["description"] or "(no description)",
        width=p["geometry"]["width"], gap=p["geometry"]["gap"],
        orifice_opening=p["geometry"]["orifice_opening"],
        density=p["grains"]["density"], youngs_modulus=c["youngs_modulus"],
        poisson_ratio=c["poisson_ratio"], restitution=c["restitution"], friction=c["friction"],
        wall_friction=c["wall_friction"], side_wall_friction=c["side_wall_friction"],
        rolling_friction=c["rolling_friction"],
        timestep=d["timestep"], timestep_fraction=num["timestep_fraction"],
        rayleigh_time=f"{d['rayleigh_time']:.4e}",
        skin=0.4 * p["grains"]["diameter"],
        dump_every=d["dump_every"], restart_every=d["restart_every"],
        thermo_every=d["thermo_every"], settle_chunk=d["thermo_every"] * 5,
        settle_steps_max=d["settle_steps_max"],
        settle_ke_total=num["settle_ke"] * d["grain_count_estimate"],
        seed=seeds[0], seed2=seeds[1], seed3=seeds[2],
        rolling_comment=" and rolling friction (cdt)" if rolling else "",
        rolling_model=" rolling_friction cdt" if rolling else "",
        rolling_property=("fix m5 all property/global coefficientRollingFriction peratomtypepair 3 "
                          + " ".join(["${mu_roll}"] * 9)) if rolling else "# (no rolling friction)",
        template_fixes="\n".join(tmpl_fixes), n_classes=len(classes), pdd_list=" ".join(pdd),
        wall_store=" store_force yes" if stresses else "",
        stress_setup="\n".join(STRESS_SETUP) if stresses else "# (no stress output: output.stresses = false)",
        dump_columns=" ".join(DUMP_NAMES[c] for c in d["dump_columns"]),
        grain_columns=" ".join(DUMP_COLUMNS),
        **{k: v for k, v in geo.items() if k != "meshes"},
    )
    grid = grid_walls(case)
    values.update({k: v for k, v in grid.items() if k != "tops"})
    values = {k: (f"{v:.8g}" if isinstance(v, float) else v) for k, v in values.items()}
    return render_template(TEMPLATE.read_text(), values)


def _refuse_if_live(run_dir: Path):
    """A live run's LIGGGHTS re-reads its deck at every `jump SELF` of the drain loop, so
    the deck is never rewritten under it: refused while run.lock is held (dem_cases.run)."""
    import fcntl
    lock = run_dir / "run.lock"
    if not lock.exists():
        return
    with open(lock) as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DeckError(f"run directory {run_dir}: a run is live (run.lock is held); its deck "
                            "is not rewritten while LIGGGHTS reads it: wait for the run to end "
                            "or stop it") from None
        fcntl.flock(f, fcntl.LOCK_UN)


def render(case: Case, run_dir) -> Path:
    run_dir = Path(run_dir)
    _refuse_if_live(run_dir)
    for sub in ("meshes", "dumps", "restart", "post"):
        (run_dir / sub).mkdir(parents=True, exist_ok=True)
    geo = geometry(case)
    for name, tris in geo["meshes"].items():
        atomic_write(run_dir / "meshes" / f"{name}.stl", stl_text(name, tris))
    # the X x Z grid's pre-cut side walls (wall.0 is the full wall): not in the physics
    # hash, which covers meshes/*.stl only, because they are the same wall cut lower
    (run_dir / "meshes" / "grid").mkdir(exist_ok=True)
    for k, top in enumerate(grid_walls(case)["tops"]):
        atomic_write(run_dir / "meshes" / "grid" / f"wall.{k}.stl", stl_text("wall", wall_triangles(case, top)))
    atomic_write(run_dir / "case.json", case.to_json())
    atomic_write(run_dir / "in.silo", deck_text(case))
    return run_dir / "in.silo"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", help="case TOML file")
    ap.add_argument("run_dir", help="run directory to (re)write")
    a = ap.parse_args(argv)
    try:
        case = load_case(a.case)
        deck = render(case, a.run_dir)
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    d = case.derived
    print(f"rendered {deck}: ~{d['grain_count_estimate']} grains, dt = {d['timestep']:.3e} s, "
          f"{d['drain_steps']} drain steps, H^ {d['Hhat_start']:.3f} -> {d['Hhat_end_estimate']:.3f}")


if __name__ == "__main__":
    main()
