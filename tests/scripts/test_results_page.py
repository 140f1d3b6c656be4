"""The results page's seed-scatter section (scripts/results_page.seeds) on realisations
whose scatter and errors are set by hand, so that every ratio it prints is known."""
import re

import numpy as np

from scripts import results_page


def _fit(case, K, se_unfactored, factor=2.0):
    # the keys seeds() reads, with the error as the fit stores it (bootstrap x factor)
    return {"case": case, "K": K, "K_stderr": se_unfactored * factor, "K_stderr_factor": factor,
            "K_virtual_origin": K, "K_virtual_origin_stderr": se_unfactored * factor,
            "lambda": K / 5e-3, "lambda_stderr": se_unfactored * factor / 5e-3, "Q_meter": 3e-4}


def _factors(lines):
    return [float(m.group(1)) for m in (re.search(r"standard error = ([0-9.]+)", x) for x in lines) if m]


def test_the_measured_error_factor_is_the_scatter_over_the_unfactored_error():
    # K = 1.0, 1.1, 1.2 mm: sample standard deviation 0.1 mm exactly; unfactored error
    # 0.05 mm -> factor 2.00, the one applied: consistent
    lines = results_page.seeds([_fit("a", 1.0e-3, 5e-5), _fit("a-s2", 1.1e-3, 5e-5), _fit("a-s3", 1.2e-3, 5e-5)])
    assert _factors(lines) == [2.0, 2.0]
    assert sum("consistent." in x for x in lines) == 2
    # the 95 % interval of a standard deviation from 3 values (2 dof): chi^2 quantiles
    assert "0.52-6.3 times" in "\n".join(lines)


def test_an_applied_factor_far_below_the_scatter_is_called_too_small():
    # unfactored error 0.01 mm against a 0.1 mm scatter: measured 10, lower 95 % bound
    # 10 x sqrt(2 / chi2.ppf(0.975, 2)) = 5.2 > 2
    lines = results_page.seeds([_fit("a", 1.0e-3, 1e-5), _fit("a-s2", 1.1e-3, 1e-5), _fit("a-s3", 1.2e-3, 1e-5)])
    f = _factors(lines)
    assert np.allclose(f, 10.0)
    assert sum("too small." in x for x in lines) == 2


def test_runs_without_a_realisation_give_no_table():
    lines = results_page.seeds([_fit("a", 1.0e-3, 5e-5), _fit("b", 1.1e-3, 5e-5)])
    assert lines[0].startswith("No committed realisations")


def test_the_material_share_of_the_gap_to_the_papers_lambda():
    """1 - (lambda_matched - 0.26) / (lambda_shipped - 0.26) with the two runs' independent
    errors: 0.36 +- 0.01 against 0.31 +- 0.01 closes half the gap 0.10, with the error
    hypot(0.01 / 0.10, 0.5 x 0.01 / 0.10) = 0.1118 by first-order propagation; a shipped
    run within two errors of 0.26 has no gap to share."""
    from scripts.results_page import _material_share
    share, se = _material_share((0.36, 0.01), (0.31, 0.01))
    assert abs(share - 0.5) < 1e-12 and abs(se - 0.111803398874989) < 1e-12
    assert _material_share((0.27, 0.01), (0.25, 0.01)) is None
    # a matched material further from 0.26 than the shipped one gives a negative share
    assert _material_share((0.36, 0.01), (0.41, 0.01))[0] < 0
