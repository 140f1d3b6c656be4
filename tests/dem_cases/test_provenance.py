"""A finished run is never lost, and dumps prove which run wrote them."""
import json
import os
import stat

import numpy as np
import pytest

from analysis.coarse_grain import FrameBounds, check_grain_counts, check_provenance
from analysis.dumps import Frame
from dem_cases import provenance as pv
from dem_cases.case import load_case
from dem_cases.render import render
from dem_cases.run import Runner, RunError
from tests.dem_cases.test_liggghts import CASE

OUTPUT_FILES = ("fill.json", "run.json", "outflow.txt", "thermo.txt", "dumps.done", "fields.h5",
                "fit.json", "log.fill", "dumps/dump.100.bin", "dumps/dump.200.bin",
                "restart/filled.restart", "restart/drain.200.restart", "report/index.html")


def edited_case(tmp_path, **changes):
    """ci-tiny's TOML with some lines replaced, under its own name in a folder of its own."""
    text = CASE.read_text()
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    d = tmp_path / f"case{len(list(tmp_path.glob('case*')))}"
    d.mkdir()
    path = d / CASE.name
    path.write_text(text)
    return load_case(path)


def finished_run(run_dir):
    """A run directory as a complete drain leaves it (the files' contents are stand-ins;
    what is checked is that every byte of them survives)."""
    render(load_case(CASE), run_dir)
    for name in OUTPUT_FILES:
        p = run_dir / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(os.urandom(64))
    t = np.linspace(0.2, 1.0, 20)
    atoms = np.linspace(1000, 600, 20)
    np.savetxt(run_dir / "outflow.txt", np.column_stack([t, t - 0.2, (1000 - atoms) * 1e-6,
                                                         1000 - atoms, atoms]))
    (run_dir / "fill.json").write_text(json.dumps({"atoms": 1000, "solid_fraction": 0.58,
                                                   "fill_height": 0.05, "time": 0.2, "step": 0}))
    (run_dir / "run.json").write_text(json.dumps({"np": 1}))
    # thermo rows at the restarts' steps (step time atoms ke rke meter_mass meter_count
    # catch_mass catch_count zmax cpu), so that a resume finds its meter totals
    np.savetxt(run_dir / "thermo.txt", [[100, 0.3, 900, 0, 0, 1e-4, 100, 0, 0, 0.05, 1],
                                        [200, 0.4, 800, 0, 0, 2e-4, 200, 0, 0, 0.05, 2]])
    pv.write_manifest(run_dir, (run_dir / "dumps").glob("dump.*.bin"))
    (run_dir / pv.PHYSICS_STAMP).write_text(pv.physics_hash(run_dir) + "\n")
    return {name: (run_dir / name).read_bytes() for name in OUTPUT_FILES}


def failing_liggghts(tmp_path, monkeypatch):
    """A liggghts on PATH that fails at once: a run that starts afresh stops there."""
    fake = tmp_path / "bin" / "liggghts"
    fake.parent.mkdir(exist_ok=True)
    fake.write_text("#!/bin/sh\necho 'ERROR: stand-in liggghts'\nexit 1\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{fake.parent}:{os.environ['PATH']}")
    monkeypatch.delenv("SILO_MPIRUN", raising=False)


def test_a_new_description_keeps_every_output(tmp_path, monkeypatch):
    run = tmp_path / "run"
    before = finished_run(run)
    failing_liggghts(tmp_path, monkeypatch)   # any attempt to rerun would fail loudly
    render(edited_case(tmp_path, **{'description = "': 'description = "edited: '}), run)
    assert "edited: " in (run / "in.silo").read_text()
    Runner(run, np_=1, quiet=True).run()       # complete for this physics: nothing to do
    assert {n: (run / n).read_bytes() for n in OUTPUT_FILES if n != "run.json"} == \
        {n: b for n, b in before.items() if n != "run.json"}
    assert not list(run.glob("superseded-*"))


def test_comments_and_layout_do_not_change_the_physics_hash(tmp_path):
    render(load_case(CASE), tmp_path)
    h = pv.physics_hash(tmp_path)
    deck = (tmp_path / "in.silo").read_text()
    (tmp_path / "in.silo").write_text("# a new first line\n" + deck.replace(" equal ", "   equal "))
    assert pv.physics_hash(tmp_path) == h
    (tmp_path / "in.silo").write_text(deck.replace("neigh_modify   delay 0", "neigh_modify   delay 1"))
    assert pv.physics_hash(tmp_path) != h


def test_a_quoted_hash_sign_is_not_a_comment():
    assert pv.deck_physics_text("print 'a # b'  # note\n") == "print 'a # b'\n"


def test_a_physics_change_moves_the_old_outputs_aside(tmp_path, monkeypatch):
    run = tmp_path / "run"
    before = finished_run(run)
    failing_liggghts(tmp_path, monkeypatch)
    # grain friction 0.2 instead of the default 0.5: a physics change
    render(edited_case(tmp_path, **{"[grains]": "[contact]\nfriction = 0.2\n\n[grains]"}), run)
    with pytest.raises(RunError, match="stand-in liggghts"):
        Runner(run, np_=1, quiet=True).run()   # the fresh fill starts (and fails here)
    moved = list(run.glob("superseded-*"))
    assert len(moved) == 1
    # every byte of the finished run is in the folder it was moved to
    assert {n: (moved[0] / n).read_bytes() for n in OUTPUT_FILES} == before
    for n in OUTPUT_FILES:
        assert not (run / n).exists(), n
    assert (run / pv.PHYSICS_STAMP).read_text().strip() == pv.physics_hash(run)


def test_a_second_physics_change_keeps_both_earlier_runs(tmp_path, monkeypatch):
    run = tmp_path / "run"
    finished_run(run)
    failing_liggghts(tmp_path, monkeypatch)
    for seed in ("10007", "10009"):
        render(edited_case(tmp_path, **{"[numerics]": f"[numerics]\nseed = {seed}"}), run)
        (run / "fill.json").write_text("{}")     # an output of the run in between
        with pytest.raises(RunError):
            Runner(run, np_=1, quiet=True).run()
    assert len(list(run.glob("superseded-*"))) == 2


def test_manifest_accepts_the_runs_own_dumps(tmp_path):
    finished_run(tmp_path)
    dumps = sorted((tmp_path / "dumps").glob("dump.*.bin"))
    assert pv.verify_dumps(tmp_path, dumps)["physics_hash"] == pv.physics_hash(tmp_path)


def test_a_replaced_dump_is_refused(tmp_path):
    finished_run(tmp_path)
    (tmp_path / "dumps" / "dump.200.bin").write_bytes(os.urandom(64))
    with pytest.raises(pv.ProvenanceError, match="dump.200.bin: its checksum differs"):
        pv.verify_dumps(tmp_path, sorted((tmp_path / "dumps").glob("dump.*.bin")))


def test_an_added_or_missing_dump_is_refused(tmp_path):
    finished_run(tmp_path)
    extra = tmp_path / "dumps" / "dump.300.bin"
    extra.write_bytes(b"x")
    with pytest.raises(pv.ProvenanceError, match="dump.300.bin is not in"):
        pv.verify_dumps(tmp_path, sorted((tmp_path / "dumps").glob("dump.*.bin")))
    extra.unlink()
    (tmp_path / "dumps" / "dump.100.bin").unlink()
    with pytest.raises(pv.ProvenanceError, match="dump.100.bin listed in .* is missing"):
        pv.verify_dumps(tmp_path, sorted((tmp_path / "dumps").glob("dump.*.bin")))


def test_dumps_with_their_manifest_from_another_material_are_refused(tmp_path):
    """The friction-swap reproduction: another material's dumps and manifest copied into
    a run directory of the same geometry."""
    other = tmp_path / "other"
    finished_run(other)
    render(edited_case(tmp_path, **{"[numerics]": "[numerics]\nseed = 10007"}), other)
    pv.write_manifest(other, (other / "dumps").glob("dump.*.bin"))
    run = tmp_path / "run"
    finished_run(run)
    for f in (other / "dumps").iterdir():
        (run / "dumps" / f.name).write_bytes(f.read_bytes())
    with pytest.raises(pv.ProvenanceError, match="written by physics .* but the deck"):
        pv.verify_dumps(run, sorted((run / "dumps").glob("dump.*.bin")))


def test_coarse_graining_needs_the_manifest_in_a_run_directory(tmp_path):
    finished_run(tmp_path)
    (tmp_path / pv.MANIFEST).unlink()
    info = json.loads((tmp_path / "case.json").read_text())
    with pytest.raises(pv.ProvenanceError, match="manifest.json is missing"):
        check_provenance(info, sorted((tmp_path / "dumps").glob("dump.*.bin")))


def test_a_rising_grain_count_is_refused():
    heads = np.array([[100, 1000], [200, 990], [300, 995]], float)
    with pytest.raises(ValueError, match="grain count rises between drain frames, from 990 at step 200"):
        check_grain_counts(heads)
    check_grain_counts(heads[:2])


def _frame(**cols):
    n = 4
    base = {"id": np.arange(1, n + 1, dtype=float), "type": np.ones(n),
            "x": np.full(n, -0.01), "y": np.full(n, 0.002), "z": np.full(n, 0.01),
            "vx": np.zeros(n), "vy": np.zeros(n), "vz": np.zeros(n), "radius": np.full(n, 5e-4)}
    base.update(cols)
    names = tuple(base)
    return Frame(step=100, box=np.zeros((3, 2)), columns=names,
                 data=np.column_stack([base[k] for k in names]), source="dump.100.bin")


@pytest.mark.parametrize("cols, match", [
    ({"id": np.array([1, 2, 3.5, 4])}, "non-integer id"),
    ({"type": np.array([1, 1, 1 + 2 ** -40, 1])}, "non-integer type"),
    ({"type": np.array([1, 2, 1, 1.0])}, "type outside"),
    ({"id": np.array([1, 2, 2, 4.0])}, "repeated grain ids"),
])
def test_corrupt_ids_and_types_are_refused(cols, match):
    info = json.loads(json.dumps({"params": load_case(CASE).params, "derived": load_case(CASE).derived}))
    g = info["params"]["geometry"]
    bounds = FrameBounds(info["params"], info["derived"], -g["width"], 0.0)
    bounds.check(_frame())            # the clean frame passes
    with pytest.raises(ValueError, match=match):
        bounds.check(_frame(**cols))


def test_a_drain_asked_to_stop_earlier_is_refused_and_kept(tmp_path, monkeypatch):
    run = tmp_path / "run"
    before = finished_run(run)
    info = json.loads((run / "case.json").read_text())
    done = pv.run_controls(info["params"], info["derived"])
    done["drain_steps"] *= 2            # the finished run drained twice as long
    (run / "run.json").write_text(json.dumps({"np": 1, "controls": done}))
    failing_liggghts(tmp_path, monkeypatch)
    with pytest.raises(RunError, match="which stops earlier. The finished run is kept; .* mv "):
        Runner(run, np_=1, quiet=True).run()
    assert {n: (run / n).read_bytes() for n in OUTPUT_FILES if n != "run.json"} == \
        {n: b for n, b in before.items() if n != "run.json"}


def test_a_drain_asked_to_go_further_resumes_the_finished_run(tmp_path, monkeypatch):
    run = tmp_path / "run"
    finished_run(run)
    info = json.loads((run / "case.json").read_text())
    done = pv.run_controls(info["params"], info["derived"])
    done["drain_steps"] //= 2           # the finished run drained half as long
    (run / "run.json").write_text(json.dumps({"np": 1, "controls": done}))
    failing_liggghts(tmp_path, monkeypatch)
    with pytest.raises(RunError, match="stand-in liggghts"):
        Runner(run, np_=1, quiet=True).run()   # the drain is resumed (and fails here)
    assert not (run / "dumps.done").exists()
    assert (run / "dumps" / "dump.100.bin").exists() and (run / "fill.json").exists()
    assert not list(run.glob("superseded-*"))


def test_extends():
    a = {"final_height": 0.05, "drain_steps": 10}
    assert pv.extends(a, {"final_height": 0.04, "drain_steps": 10})
    assert not pv.extends(a, {"final_height": 0.06, "drain_steps": 10})
    assert pv.extends({"final_height": None, "drain_steps": 10}, {"final_height": None, "drain_steps": 20})
    assert not pv.extends(a, {"final_height": None, "drain_steps": 20})
