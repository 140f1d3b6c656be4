"""The scoring interface for continuum theories (analysis.scoring, model.theories, silo-score)."""
from pathlib import Path

import numpy as np
import pytest

from analysis.scoring import RunData, load_theory, score
from model.theories import GrowingDiffusionLength, PaperKinematic, VirtualOrigin
from scripts import score as score_cli
from tests.model.test_estimators import jmax_cosine_series

ROOT = Path(__file__).resolve().parents[2]
L, K, Z0 = 0.03, 2e-3, 4.5e-3


def synthetic_run(zhat, rel=1e-3, seed=1):
    """Rows at Z = 18-80 mm whose J_max/Q is the independent cosine series at zhat(Z),
    with relative noise ``rel`` and that error quoted."""
    rng = np.random.default_rng(seed)
    Z = np.arange(0.018, 0.08, 0.003)
    j0 = jmax_cosine_series(zhat(Z))
    return RunData("synthetic", L, 0.005, 0.001, 0.009, 7e-4, Z, j0 * (1 + rel * rng.standard_normal(Z.size)), rel * j0)


class Constant:
    """A toy theory: J_max / Q = c everywhere, nothing fitted."""
    name = "constant"

    def __init__(self, c=0.4):
        self.c = c

    def fit(self, run):
        self.params_ = {}
        return self

    def jmax(self, Z):
        return np.full(np.shape(Z), self.c)


def test_a_toy_theory_is_scored_by_the_closed_forms():
    run = synthetic_run(lambda Z: Z * K / L ** 2)
    s = score(Constant(0.4), run)
    pulls = (run.j - 0.4) / run.j_se
    assert s.chi2_dof == pytest.approx(np.sum(pulls ** 2) / run.Z.size, rel=1e-12)
    assert s.nrms_J == pytest.approx(np.sqrt(np.mean((run.j - 0.4) ** 2) / np.mean(run.j ** 2)), rel=1e-12)
    assert s.nrms_W is None and s.params == {}


def test_the_estimator_that_made_the_rows_wins():
    """Rows with a virtual origin: the virtual-origin theory recovers K and Z0 (within 3
    standard errors) with chi^2/dof near 1 and no trend; the fit through the origin
    cannot, and its pulls trend with height."""
    run = synthetic_run(lambda Z: (Z - Z0) * K / L ** 2)
    vo, po = score(VirtualOrigin(), run), score(PaperKinematic(), run)
    assert abs(vo.params["K"] - K) < 3 * vo.params["K_se"]
    assert abs(vo.params["Z0"] - Z0) < 3 * vo.params["Z0_se"]
    # chi^2/dof of 18 rows: 1 +- 0.35 (one standard deviation); allowed up to 2
    assert vo.chi2_dof < 2
    assert abs(vo.pull_trend_per_10mm) < 3 * vo.pull_trend_per_10mm_se
    assert po.chi2_dof > 50 * vo.chi2_dof
    assert abs(po.pull_trend_per_10mm) > 5 * po.pull_trend_per_10mm_se


def test_growing_diffusion_length_recovers_its_parameters():
    """Rows made with K(Z) = K0 (1 + Z/Z1), Z^ = K0 (Z + Z^2 / (2 Z1)) / L^2 written here."""
    K0, Z1 = 1.6e-3, 0.12
    run = synthetic_run(lambda Z: K0 * (Z + Z ** 2 / (2 * Z1)) / L ** 2)
    t = GrowingDiffusionLength().fit(run)
    assert abs(t.params_["K0"] - K0) < 3 * t.params_["K0_se"]
    assert abs(t.params_["inv_Z1"] - 1 / Z1) < 3 * t.params_["inv_Z1_se"]
    # the 0.1 % noise determines both to a few per cent
    assert t.params_["K0_se"] / K0 < 0.02 and t.params_["inv_Z1_se"] * Z1 < 0.2


@pytest.mark.parametrize("spec", ["model.theories:PaperKinematic", "model.theories:VirtualOrigin",
                                  "model.theories:GrowingDiffusionLength"])
def test_silo_score_prints_the_metrics_of_each_shipped_theory(spec, capsys):
    score_cli.main([str(ROOT / "reference" / "ref-l60-b5"), "--model", spec])
    out = capsys.readouterr().out
    theory = load_theory(spec)
    line = next(l for l in out.splitlines() if l.startswith("ref-l60-b5"))
    assert theory.name[:40] in line
    # the printed rows, chi^2/dof, NRMS J and NRMS W are those of the library's score
    want = score(theory, RunData.from_run_dir(ROOT / "reference" / "ref-l60-b5"))
    rows, chi2, nj, nw = line[18 + 1 + 58:].split()[:4]
    assert int(rows) == want.rows
    assert float(chi2) == pytest.approx(want.chi2_dof, abs=0.005)
    assert float(nj) == pytest.approx(want.nrms_J, abs=5e-5)
    assert float(nw) == pytest.approx(want.nrms_W, abs=5e-4)


def test_silo_score_leaderboard_over_the_reference(capsys):
    score_cli.main(["--reference"])
    out = capsys.readouterr().out
    assert "median chi2/dof" in out
    cases = sorted(p.parent.name for p in (ROOT / "reference").glob("*/fit.json"))
    body = out.split("median chi2/dof")[0]
    for c in cases:
        assert sum(l.startswith(c + " ") for l in body.splitlines()) == 3


def test_a_bad_model_is_refused_by_name():
    with pytest.raises(SystemExit, match="model = 'nosuch.module:X': cannot import it"):
        score_cli.main(["--reference", "--model", "nosuch.module:X"])
    with pytest.raises(SystemExit, match="expected package.module:object"):
        score_cli.main(["--reference", "--model", "model.theories"])
