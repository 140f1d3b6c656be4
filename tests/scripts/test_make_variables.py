"""make's own variables (CASE, NP, RUNS, MATERIAL) are checked at parse time, before any
recipe runs: a hostile or mistyped value stops make with one line naming the variable and
the value, and nothing outside a fresh temporary RUNS changes (the committed reference/
and a sentinel run are hashed before and after)."""
import hashlib
import os
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

HOSTILE_NAMES = ["", "..", ".", "../reference", "../../x", "/", "/tmp", "runs",
                 "demo; touch PWNED", "demo$(shell touch PWNED)", "$(shell touch PWNED)",
                 "`touch PWNED`", "demo`touch PWNED`", "$$(touch PWNED)", "demo x", "demo ",
                 "demo\ntouch PWNED", "Demo", "-demo", "demo/..", "%", "de*", "typo"]
HOSTILE_NP = ["", "0", "02x", "-1", "2; touch PWNED", "$(shell touch PWNED)", "`touch PWNED`",
              "2 3", "2\ntouch PWNED", "1.5", "two"]
HOSTILE_RUNS = ["", "/", "/tmp/runs-elsewhere", ".", "./", "..", "../runs", "reference",
                "reference/", "reference/x", "runs/../reference", ".git", "runs;touch PWNED",
                "$(shell touch PWNED)", "`touch PWNED`", "run s", "runs\ntouch PWNED"]


def _tree_hash(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        h.update(str(p.relative_to(path)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def sandbox():
    """A fresh RUNS inside the repository's ignored runs/ folder, with a sentinel run."""
    runs = Path("runs") / f".make-vars-{uuid.uuid4().hex[:8]}"
    sentinel = ROOT / runs / "sentinel"
    sentinel.mkdir(parents=True)
    (sentinel / "case.json").write_text('{"name": "sentinel"}\n')
    (sentinel / "fit.json").write_text("{}\n")
    yield runs
    shutil.rmtree(ROOT / runs, ignore_errors=True)


def _make(target, runs, **variables):
    before = (_tree_hash(ROOT / "reference"), _tree_hash(ROOT / runs / "sentinel"))
    args = ["make", "--no-print-directory", target]
    variables.setdefault("RUNS", str(runs))
    args += [f"{k}={v}" for k, v in variables.items()]
    env = {k: v for k, v in os.environ.items() if k not in ("CASE", "NP", "RUNS", "MATERIAL")}
    r = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, env=env, timeout=120)
    after = (_tree_hash(ROOT / "reference"), _tree_hash(ROOT / runs / "sentinel"))
    return r, before, after


def _assert_refused(r, before, after, name):
    out = (r.stdout + r.stderr).strip()
    assert r.returncode != 0, out
    assert len(out.splitlines()) == 1, out           # one line, before any recipe ran
    assert f"{name}=" in out and "not valid" in out, out
    assert "Traceback" not in out
    assert before == after                            # reference/ and the sentinel run untouched
    assert not list(ROOT.glob("PWNED")) and not Path("/tmp/PWNED").exists()


@pytest.mark.parametrize("value", HOSTILE_NAMES)
@pytest.mark.parametrize("target", ["clean-case", "render", "run", "estimate", "publish"])
def test_case_is_checked(sandbox, target, value):
    _assert_refused(*_make(target, sandbox, CASE=value), "CASE")


@pytest.mark.parametrize("value", HOSTILE_NP)
@pytest.mark.parametrize("target", ["run", "estimate"])
def test_np_is_checked(sandbox, target, value):
    _assert_refused(*_make(target, sandbox, NP=value), "NP")


@pytest.mark.parametrize("value", HOSTILE_RUNS)
@pytest.mark.parametrize("target", ["clean-case", "render", "report"])
def test_runs_is_checked(sandbox, target, value):
    _assert_refused(*_make(target, sandbox, RUNS=value, CASE="demo"), "RUNS")


@pytest.mark.parametrize("value", ["", "../glass", "foo", "glass;touch PWNED"])
def test_material_is_checked(sandbox, value):
    _assert_refused(*_make("calibrate", sandbox, MATERIAL=value), "MATERIAL")


def test_typo_names_the_nearest_case(sandbox):
    r, _, _ = _make("estimate", sandbox, CASE="ref-l30-b5-recirk")
    assert "nearest: ref-l30-b5-recirc" in r.stderr + r.stdout


def test_clean_case_removes_only_a_run_directory(sandbox):
    """A valid case name whose directory is no run (no case.json) is refused, and a real
    run directory is removed and nothing else: the check can come out both ways."""
    bare = ROOT / sandbox / "demo"
    bare.mkdir()
    (bare / "keep.txt").write_text("not a run")
    r, before, after = _make("clean-case", sandbox, CASE="demo")
    assert r.returncode != 0 and "holds no case.json" in r.stderr and (bare / "keep.txt").exists()
    victim = ROOT / sandbox / "victim"
    victim.mkdir()
    (victim / "case.json").write_text("{}")
    r, before, after = _make("clean-case", sandbox, CASE="victim")
    assert r.returncode == 0, r.stderr
    assert not victim.exists() and (ROOT / sandbox / "sentinel" / "case.json").exists()
    assert before == after


def test_valid_values_pass(sandbox):
    """The checks refuse no valid value (else every test above would pass trivially)."""
    r = subprocess.run(["make", "-n", "estimate", "CASE=demo", "NP=4", f"RUNS={sandbox}"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "silo-estimate 'dem_cases/cases/demo.toml' --np '4'" in r.stdout
    r = subprocess.run(["make", "-n", "render", "RUNS=/tmp/elsewhere", "RUNS_ANYWHERE=1"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and "'/tmp/elsewhere/demo'" in r.stdout
