"""Each make stage lists, as prerequisites, every project module its command imports
(followed through analysis/, model/ and scripts/), so that a change to the science reruns
the stages it can change, and only those."""
import ast
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("analysis", "model", "scripts")


def _imports(path: Path) -> set[Path]:
    """The project modules (files under PACKAGES) that ``path`` imports, at any depth of
    the file (lazy imports inside functions count: they run in the stage too)."""
    tree = ast.parse(path.read_text())
    pkg = path.parent.name
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:                       # from . import x / from .x import y
                base = pkg + ("." + base if base else "")
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for n in names:
            parts = n.split(".")
            if parts[0] in PACKAGES and len(parts) >= 2:
                f = ROOT / parts[0] / f"{parts[1]}.py"
                if f.is_file():
                    out.add(f)
    return out


def closure(start: Path) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        todo += list(_imports(p))
    return {str(p.relative_to(ROOT)) for p in seen}


def make_variable(name: str) -> set[str]:
    r = subprocess.run(["make", "-s", "--no-print-directory", "-f", "Makefile", "-f", "-", f"print-{name}"],
                       input="print-%: ; @echo $($*)\n", cwd=ROOT, capture_output=True, text=True, check=True)
    return set(r.stdout.split())


@pytest.mark.parametrize("var, entry", [("CG_SRC", "analysis/coarse_grain.py"), ("FIT_SRC", "scripts/fit.py"),
                                        ("REPORT_SRC", "scripts/report.py"),
                                        ("CAMPAIGN_SRC", "scripts/campaign.py")])
def test_each_stage_lists_the_modules_it_imports(var, entry):
    listed = make_variable(var)
    needed = {m for m in closure(ROOT / entry) if not m.endswith("__init__.py")}
    assert needed - listed == set(), f"{var} misses {sorted(needed - listed)}"
