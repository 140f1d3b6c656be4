"""Mutation run: do the tests catch small bugs planted in the science?

    python scripts/mutants.py [--modules model/kinematic.py model/calibrate.py ...]
                              [--per-module 12] [--seed 1] [--timeout 300] [--jobs 2]

For each module, every arithmetic operator (+ - * / **), comparison (< <= > >=), unary
minus and numeric constant in its functions is a candidate site; ``--per-module`` of them
are drawn at random (seeded) and mutated one at a time: + <-> -, * <-> /, ** -> *, < <-> <=,
> <-> >=, -x -> x, a constant c -> c + 1 (c = 0) or 2 c. Each mutant is written into a copy
of the repository's packages and tests in a temporary folder (the working tree is never
touched) and the module's own tests (TESTS below) are run there with pytest, without the
LIGGGHTS runs. A mutant is killed when the tests fail, survives when they pass, and counts
as a timeout (killed: the mutant made the code hang) past ``--timeout`` seconds.
``--jobs`` mutants are tested at once, each in its own copy of the tree.

Prints each survivor (module, line, the change) and the kill rate with the wall time, and
writes them to bench/out/mutants.json. Equivalent mutants (a change that cannot alter any
result, e.g. in an error message's arithmetic) count as survivors here: read the list.
"""
from __future__ import annotations

import argparse
import ast
import concurrent.futures
import json
import os
import queue
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COPY = ("analysis", "model", "dem_cases", "scripts", "tests", "reference", "pytest.ini", "pyproject.toml")
# the tests that speak for each module (fast ones: no LIGGGHTS, no instrument sweep)
TESTS = {
    "model/kinematic.py": ["tests/model/test_kinematic.py", "tests/model/test_estimators.py"],
    "model/calibrate.py": ["tests/model/test_calibrate.py", "tests/model/test_estimators.py",
                           "tests/analysis/test_bootstrap_rows.py"],
    "model/avalanche.py": ["tests/model/test_avalanche.py"],
    "analysis/fields.py": ["tests/analysis/test_fields.py"],
    "analysis/grid.py": ["tests/analysis/test_coarse_grain.py", "tests/analysis/test_synthetic_flow.py"],
    "analysis/stationarity.py": ["tests/analysis/test_stationarity.py"],
    "model/scales.py": ["tests/model/test_scales.py", "tests/model/test_avalanche.py"],
    "analysis/deep_flow.py": ["tests/model/test_calibrate.py", "tests/test_regression.py"],
    "analysis/layer.py": ["tests/analysis/test_layer_closures.py", "tests/analysis/test_layer_momentum.py",
                          "tests/test_regression.py"],
}
SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.Pow: ast.Mult,
        ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt}


def sites(source: str) -> list[tuple]:
    """Mutable sites inside functions: (kind, line, col, description, end col); the end
    column tells an expression from the one nested at its start (x ** 2 / 4)."""
    tree = ast.parse(source)
    out = []
    for fn in ast.walk(tree):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if isinstance(node, ast.BinOp) and type(node.op) in SWAP:
                out.append(("binop", node.lineno, node.col_offset,
                            f"{type(node.op).__name__} -> {SWAP[type(node.op)].__name__}", node.end_col_offset))
            elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in SWAP:
                out.append(("compare", node.lineno, node.col_offset,
                            f"{type(node.ops[0]).__name__} -> {SWAP[type(node.ops[0])].__name__}", node.end_col_offset))
            elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
                out.append(("usub", node.lineno, node.col_offset, "-x -> x", node.end_col_offset))
            elif isinstance(node, ast.Constant) and type(node.value) in (int, float) \
                    and not isinstance(node.value, bool):
                out.append(("const", node.lineno, node.col_offset,
                            f"{node.value!r} -> {_const(node.value)!r}", node.end_col_offset))
    # one entry per site (ast.walk meets nested functions twice)
    return sorted(set(out), key=lambda s: (s[1], s[2], s[0]))


def _const(v):
    return v + 1 if v == 0 else 2 * v


class _Mutate(ast.NodeTransformer):
    def __init__(self, site):
        self.kind, self.line, self.col, self.end = site[0], site[1], site[2], site[4]
        self.done = False

    def _here(self, node):
        return (not self.done and node.lineno == self.line and node.col_offset == self.col
                and node.end_col_offset == self.end)

    def visit_BinOp(self, node):
        self.generic_visit(node)
        if self.kind == "binop" and self._here(node):
            node.op = SWAP[type(node.op)]()
            self.done = True
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        if self.kind == "compare" and self._here(node):
            node.ops = [SWAP[type(node.ops[0])]()]
            self.done = True
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if self.kind == "usub" and self._here(node):
            self.done = True
            return node.operand
        return node

    def visit_Constant(self, node):
        if self.kind == "const" and self._here(node):
            self.done = True
            return ast.copy_location(ast.Constant(_const(node.value)), node)
        return node


def mutate(source: str, site) -> str:
    """The module's source with one site mutated (unparsed from the tree: comments and
    formatting are lost, which changes no behaviour)."""
    tree = ast.parse(source)
    m = _Mutate(site)
    tree = ast.fix_missing_locations(m.visit(tree))
    if not m.done:
        raise ValueError(f"site {site} not found")
    return ast.unparse(tree)


def _run_tests(work: Path, tests: list[str], timeout: float) -> str:
    env = dict(os.environ, PYTHONPATH=str(work), SILO_SKIP_DEM="1", PYTHONDONTWRITEBYTECODE="1")
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                            "-m", "not dem and not slurm", *tests], cwd=work, env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout"
    return "survived" if r.returncode == 0 else "killed"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modules", nargs="+", default=list(TESTS))
    ap.add_argument("--per-module", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--site", action="append", default=[], metavar="MODULE:LINE:COL:CHANGE",
                    help="test only this mutant of the current tree (e.g. 'analysis/fields.py:174:14:Gt -> GtE'; "
                         "repeatable), as a survivor listed in docs/testing.md is re-checked")
    a = ap.parse_args(argv)
    for m in a.modules:
        if m not in TESTS:
            sys.exit(f"error: module {m!r}: allowed are {', '.join(TESTS)}")
    if not 1 <= a.per_module <= 1000:
        sys.exit(f"error: per-module = {a.per_module}: allowed range is [1, 1000]")
    if not 1 <= a.jobs <= 64:
        sys.exit(f"error: jobs = {a.jobs}: allowed range is [1, 64]")
    rng = random.Random(a.seed)
    t0 = time.time()
    tasks = []
    if a.site:
        for spec in a.site:
            try:
                m, line, col, change = spec.split(":", 3)
                line, col = int(line), int(col)
            except ValueError:
                sys.exit(f"error: site = {spec!r}: expected MODULE:LINE:COL:CHANGE")
            if m not in TESTS:
                sys.exit(f"error: site module {m!r}: allowed are {', '.join(TESTS)}")
            found = [s for s in sites((ROOT / m).read_text()) if (s[1], s[2], s[3]) == (line, col, change)]
            if not found:
                sys.exit(f"error: site = {spec!r}: no such mutable site in the current {m}")
            tasks.append((m, found[0]))
        a.modules = sorted({m for m, _ in tasks})
    else:
        # the mutants, drawn per module in order (the same seed draws the same ones)
        for m in a.modules:
            cands = sites((ROOT / m).read_text())
            tasks += [(m, s) for s in sorted(rng.sample(cands, min(a.per_module, len(cands))), key=lambda s: s[1])]
    results = [None] * len(tasks)
    with tempfile.TemporaryDirectory() as tmp:
        works = queue.Queue()
        for k in range(a.jobs):
            work = Path(tmp) / f"w{k}"
            for name in COPY:
                src = ROOT / name
                (shutil.copytree if src.is_dir() else shutil.copy2)(src, work / name)
            works.put(work)
        # the unmutated tests must pass first, else a failure says nothing of a mutant
        work = works.get()
        for m in a.modules:
            if _run_tests(work, TESTS[m], a.timeout) != "survived":
                sys.exit(f"error: the tests of {m} fail without a mutant: fix them first")
        works.put(work)

        def one(i):
            m, site = tasks[i]
            work = works.get()
            try:
                path = work / m
                original = path.read_text()
                path.write_text(mutate(original, site))
                t = time.time()
                outcome = _run_tests(work, TESTS[m], a.timeout)
                path.write_text(original)
            finally:
                works.put(work)
            results[i] = {"module": m, "line": site[1], "col": site[2], "change": site[3], "outcome": outcome,
                          "seconds": round(time.time() - t, 1)}
            print(f"[{sum(r is not None for r in results)}/{len(tasks)}] {m}:{site[1]}:{site[2]} {site[3]}: "
                  f"{outcome} ({results[i]['seconds']} s)", flush=True)

        with concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
            list(pool.map(one, range(len(tasks))))
    killed = sum(r["outcome"] in ("killed", "timeout") for r in results)
    wall = time.time() - t0
    summary = {"mutants": len(results), "killed": killed,
               "kill_rate": killed / len(results) if results else float("nan"),
               "wall_time_s": wall, "seed": a.seed, "per_module": a.per_module, "jobs": a.jobs,
               "results": results}
    print(f"{killed} of {len(results)} mutants killed ({100 * summary['kill_rate']:.0f} %) in {wall / 60:.1f} min")
    for r in results:
        if r["outcome"] == "survived":
            print(f"  survived: {r['module']}:{r['line']}:{r['col']} {r['change']}")
    out = ROOT / "bench" / "out" / ("mutants-sites.json" if a.site else "mutants.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(summary, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
