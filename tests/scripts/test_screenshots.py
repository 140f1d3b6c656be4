"""The report pages rendered in headless Chromium (scripts/screenshots.py): the checks a
page must pass before rendering, and a real render of a committed reference report."""
import shutil
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from scripts import screenshots

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "reference" / "ref-l60-b5" / "report" / "index.html"


def _page(tmp_path, body, images=()):
    for name in images:
        # a 4 x 4 two-colour PNG: a real image file for the page to link
        mpimg.imsave(tmp_path / name, np.eye(4))
    p = tmp_path / "index.html"
    p.write_text(f"<html><head><title>t</title></head><body>{body}</body></html>")
    return p


def test_a_page_with_a_missing_image_is_refused(tmp_path):
    p = _page(tmp_path, "<h1>Case</h1><h2>Verdicts</h2><img src='a.png'><img src='b.png'>", images=["a.png"])
    with pytest.raises(screenshots.PageError, match="b.png"):
        screenshots.check_page(p)


def test_a_page_that_does_not_open_with_its_verdicts_is_refused(tmp_path):
    p = _page(tmp_path, "<h1>Case</h1><h2>All numbers</h2><h2>Verdicts</h2>")
    with pytest.raises(screenshots.PageError, match="All numbers"):
        screenshots.check_page(p)


def test_a_page_that_opens_with_its_verdicts_and_has_its_images_passes(tmp_path):
    p = _page(tmp_path, "<h1>Case</h1><h2>Verdicts</h2><p>K</p><img src='a.png'>", images=["a.png"])
    scan = screenshots.check_page(p)
    assert scan.images == ["a.png"]
    assert scan.headings[:2] == ["Case", "Verdicts"]


def test_every_committed_report_opens_with_its_verdicts_and_links_only_existing_figures():
    pages = sorted((ROOT / "reference").glob("*/report/index.html"))
    assert pages, "no committed reference report"
    for p in pages:
        screenshots.check_page(p)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (make screenshots installs it)")
def test_a_committed_report_renders_in_headless_chromium(tmp_path):
    assert screenshots.main([str(PAGE), "-o", str(tmp_path)]) == 0
    first = mpimg.imread(tmp_path / "ref-l60-b5-first-screen.png")
    full = mpimg.imread(tmp_path / "ref-l60-b5.png")
    # the first screen is the window asked for; the whole page is taller (the report holds
    # a dozen figures) and as wide
    assert first.shape[:2] == (screenshots.FIRST_SCREEN, screenshots.WIDTH)
    assert full.shape[1] == screenshots.WIDTH and full.shape[0] > 3 * screenshots.FIRST_SCREEN
    # the page is not blank: text and figures put dark pixels on the white page, and the
    # top of the whole-page render is the first screen (same layout, same pixels)
    assert (first[..., :3].mean(axis=-1) < 0.5).mean() > 0.005
    assert np.allclose(full[:200], first[:200], atol=0.02)
    assert "ref-l60-b5" in (tmp_path / "index.txt").read_text()
