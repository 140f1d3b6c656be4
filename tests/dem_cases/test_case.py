"""Case validation, one error at a time, and the derived values."""
import math

import pytest

from dem_cases.case import CaseError, parse_case, rayleigh_time
from dem_cases.render import geometry, next_prime, render

BASE = """
[case]
name = "t"
[geometry]
width = 0.02
gap = 0.004
height = 0.05
fill_height = 0.04
orifice_opening = 0.007
orifice_height = 0.003
[grains]
diameter = 0.001
[drain]
duration = 0.5
transient_widths = 0.2
"""


def edit(section, key, value):
    lines = BASE.splitlines()
    out, sec = [], None
    done = False
    for ln in lines:
        if ln.startswith("["):
            if sec == section and not done:
                out.append(f"{key} = {value}")
                done = True
            sec = ln.strip("[]")
            out.append(ln)
            continue
        if sec == section and ln.split("=")[0].strip() == key:
            out.append(f"{key} = {value}")
            done = True
            continue
        out.append(ln)
    if not done:
        if sec != section:
            out.append(f"[{section}]")
        out.append(f"{key} = {value}")
    return "\n".join(out) + "\n"


def test_base_case_is_valid():
    c = parse_case(BASE)
    assert c.params["contact"]["wall_friction"] == pytest.approx(math.tan(math.radians(13.1)))
    assert c.derived["timestep"] == pytest.approx(0.2 * c.derived["rayleigh_time"])


@pytest.mark.parametrize("section,key,value,match", [
    ("geometry", "colour", '"red"', r"unknown key geometry\.colour"),
    ("geometry", "width", '"wide"', r"geometry\.width = 'wide': expected a number"),
    ("geometry", "width", "-0.02", r"geometry\.width = -0\.02: allowed range"),
    ("geometry", "orifice", '"top"', r"geometry\.orifice = 'top': allowed values are side, bottom"),
    ("geometry", "orifice_opening", "0.004", r"geometry\.orifice_opening = 0\.004: must be >= 5 D"),
    ("geometry", "gap", "0.0025", r"geometry\.gap = 0\.0025: must be >= 3 D"),
    ("numerics", "timestep_fraction", "0.3", r"numerics\.timestep_fraction = 0\.3: allowed range is \(0, 0\.25\]"),
    ("geometry", "fill_height", "0.0495", r"geometry\.fill_height = 0\.0495: the fill does not fit the box"),
    ("drain", "final_height", "0.01", r"give exactly one of drain\.duration"),
    ("grains", "size_classes", "2.5", r"grains\.size_classes = 2\.5: expected an integer"),
    ("contact", "restitution", "1.5", r"contact\.restitution = 1\.5: allowed range is \[0\.05, 1\.0\]"),
    ("numerics", "seed", "true", r"numerics\.seed = True: expected a number"),
    ("surprise", "x", "1", r"unknown section \[surprise\]"),
])
def test_validation_errors_name_parameter(section, key, value, match):
    with pytest.raises(CaseError, match=match):
        parse_case(edit(section, key, value))


def test_missing_key():
    with pytest.raises(CaseError, match=r"missing required key geometry\.gap"):
        parse_case(BASE.replace("gap = 0.004\n", ""))


def test_rayleigh_time_against_the_rayleigh_wave_equation():
    """Independent answer: the Rayleigh wave speed c_R solves
    (2 - x)^2 = 4 sqrt(1 - x) sqrt(1 - x k), x = (c_R/c_s)^2, k = (c_s/c_p)^2 = (1 - 2 nu)/(2 - 2 nu),
    and the Rayleigh time is the transit of that wave across a radius, pi r / c_R
    (Thornton's definition). The closed form 0.1631 nu + 0.8766 approximates c_R/c_s to
    better than 0.5 % for 0 <= nu <= 0.5."""
    from scipy.optimize import brentq
    r, rho, E = 5e-4, 2450.0, 2.5e7
    for nu in (0.0, 0.25, 0.3, 0.45):
        G = E / (2 * (1 + nu))
        k = (1 - 2 * nu) / (2 - 2 * nu)
        x = brentq(lambda x: (2 - x) ** 2 - 4 * math.sqrt(1 - x) * math.sqrt(1 - x * k), 0.3, 0.99)
        c_r = math.sqrt(x) * math.sqrt(G / rho)
        assert rayleigh_time(r, rho, E, nu) == pytest.approx(math.pi * r / c_r, rel=5e-3)


@pytest.mark.parametrize("section,key,value,match", [
    ("drain", "transient_widths", "2.0", r"drain\.transient_widths = 2\.0: no steady window is left"),
    ("numerics", "dump_interval", "1e-5", r"numerics\.dump_interval = 1e-05: allowed range is >= 100 time steps"),
])
def test_cases_that_cannot_work_are_refused_before_running(section, key, value, match):
    with pytest.raises(CaseError, match=match):
        parse_case(edit(section, key, value))


def test_a_silo_too_large_to_run_is_refused():
    # 10 m wide, 0.5 m gap: about 2e8 grains
    text = edit("geometry", "width", "10.0").replace("gap = 0.004", "gap = 0.5")
    with pytest.raises(CaseError, match=r"about [0-9,]+ grains; allowed range is \[1, 10,000,000\]"):
        parse_case(text)


def test_orifice_as_high_as_the_fill_is_refused():
    # b = 34 mm in a fill of 40 mm with L = 20 mm: b + L/4 = 39 mm lies below the fill,
    # but by less than the case's transient of 0.2 L: the transient is what is in the
    # way, and its range is [0, (40 - 39) / 20) = [0, 0.05)
    text = edit("geometry", "orifice_opening", "0.034")
    with pytest.raises(CaseError, match=r"drain\.transient_widths = .*: no steady window is left.*"
                                        r"allowed range is \[0, 0\.05\)"):
        parse_case(text)


def test_an_orifice_above_the_fill_names_the_fill_not_the_transient():
    # b = 38 mm: b + L/4 = 43 mm is above the fill of 40 mm: no transient can open a
    # window (the range of transient_widths would be empty), so the message names the fill
    # and the orifice
    text = edit("geometry", "orifice_opening", "0.038")
    with pytest.raises(CaseError, match=r"geometry\.fill_height = 0\.04 m: no steady window can exist; "
                                        r"the steady drain needs the surface above 0\.043 m \(b \+ L/4"):
        parse_case(text)


def test_derived_values():
    c = parse_case(BASE)
    d = c.derived
    # number-uniform classes spanning +-10 %: mean diameter D, mass fractions sum to 1
    ds = [k["diameter"] for k in d["size_classes"]]
    assert sum(ds) / len(ds) == pytest.approx(0.001)
    assert min(ds) > 0.9e-3 and max(ds) < 1.1e-3
    assert sum(k["mass_fraction"] for k in d["size_classes"]) == pytest.approx(1.0)
    assert d["Hhat_start"] == pytest.approx(0.04 * 0.004 / 0.02 ** 2)
    assert d["restart_every"] % d["dump_every"] == 0
    assert d["dump_every"] % d["thermo_every"] == 0
    assert d["drain_steps"] % d["dump_every"] == 0


def test_render_deck_and_meshes(tmp_path):
    c = parse_case(BASE)
    render(c, tmp_path)
    deck = (tmp_path / "in.silo").read_text()
    # every number of the physics is a named variable at the top
    for name in ("L", "B", "b", "E", "mu_w", "dt", "dump_every"):
        assert f"variable {name} " in deck
    assert "@{" not in deck
    for mesh in ("wall", "gate", "meter", "catch"):
        stl = (tmp_path / "meshes" / f"{mesh}.stl").read_text()
        assert stl.startswith(f"solid {mesh}") and stl.count("facet normal") >= 2
    # the gate closes exactly the orifice: 0 <= Z <= b on the plane X = 0
    geo = geometry(c)
    zs = sorted({v[2] for tri in geo["meshes"]["gate"] for v in tri})
    assert zs == [0.0, 0.007]
    assert (tmp_path / "case.json").is_file()
    # the box is centred on the silo's width, so 2 ranks split the grains evenly
    assert (geo["box_xlo"] + geo["box_xhi"]) / 2 == pytest.approx(-0.01)


def test_next_prime():
    assert next_prime(10000) == 10007
    assert next_prime(32452843) == 32452843
