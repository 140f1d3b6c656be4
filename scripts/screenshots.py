"""Render report pages in headless Chromium and keep what a reader sees as PNG.

    python scripts/screenshots.py reference/ref-l60-b5/report/index.html reports/reference/index.html -o reports/screenshots

For each page: the first screen (what a reader sees on opening it: the verdicts) and the
whole page, both 1200 px wide. Before rendering, every image the page links must exist
beside it, and every page must open with a "Verdicts" heading; after rendering, a
screenshot that is blank (one colour) is an error. The browser is Debian's ``chromium``
(``make screenshots`` installs it when missing).
"""
from __future__ import annotations

import argparse
import html.parser
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from dem_cases.atomic import atomic_write

WIDTH = 1200        # px: the pages' max-width is 1100 px plus margins
FIRST_SCREEN = 900  # px: a laptop's browser window
# Chromium refuses window heights beyond its texture limit (16384 px); longer pages are cut there
MAX_HEIGHT = 16000


class PageError(ValueError):
    """A page a reader would stumble on (a missing image, no verdicts, a blank render)."""


class _Scan(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.images: list[str] = []
        self.headings: list[str] = []
        self._in_h = False

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs).get("src") or "")
        self._in_h = tag in ("h1", "h2")

    def handle_endtag(self, tag):
        if tag in ("h1", "h2"):
            self._in_h = False

    def handle_data(self, data):
        if self._in_h and data.strip():
            self.headings.append(data.strip())


def check_page(page: Path) -> _Scan:
    """The static checks: every linked image exists; the first section after the title is
    the verdicts."""
    scan = _Scan()
    scan.feed(page.read_text())
    missing = [s for s in scan.images if not (page.parent / s).is_file()]
    if missing:
        raise PageError(f"{page}: images linked but not beside the page: {', '.join(missing)}")
    if len(scan.headings) < 2 or scan.headings[1] != "Verdicts":
        raise PageError(f"{page}: the first section is {scan.headings[1:2] or 'missing'}, "
                        "expected 'Verdicts'")
    return scan


# a closed network: without these, Chromium's background connections are refused many at a
# time and slow every start; each start gets an empty profile (--user-data-dir)
QUIET = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _run(exe, args, timeout):
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run([exe, *QUIET, f"--user-data-dir={profile}", *args],
                              capture_output=True, text=True, timeout=timeout)


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if not exe:
        raise FileNotFoundError("chromium is not installed (Debian: apt-get install chromium; "
                                "make screenshots installs it)")
    return exe


def page_height(exe: str, page: Path) -> int:
    """The rendered document's height in px, from the DOM Chromium dumps after layout
    (a script writes it into the title)."""
    text = page.read_text()
    js = ("<script>window.addEventListener('load',function(){document.title="
          "'H='+document.documentElement.scrollHeight;});</script>")
    base = f'<base href="{page.resolve().parent.as_uri()}/">'
    text = text.replace("<head>", "<head>" + base, 1) if "<head>" in text else base + text
    text = text.replace("</body>", js + "</body>") if "</body>" in text else text + js
    # the probe page lives in a temporary directory: the report directory is never written
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.html"
        probe.write_text(text)
        out = _run(exe, [f"--window-size={WIDTH},{FIRST_SCREEN}", "--virtual-time-budget=5000",
                         "--dump-dom", probe.as_uri()], timeout=120).stdout
    i = out.find("<title>H=")
    if i < 0:
        return MAX_HEIGHT
    return min(MAX_HEIGHT, int(out[i + 9:out.index("<", i + 9)]) + 20)


def render(exe: str, page: Path, out_png: Path, height: int) -> None:
    out_png.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_png.parent) as tmp:
        tmp_png = Path(tmp) / "shot.png"
        r = _run(exe, ["--hide-scrollbars", f"--window-size={WIDTH},{height}", "--virtual-time-budget=5000",
                       f"--screenshot={tmp_png}", page.resolve().as_uri()], timeout=180)
        if not tmp_png.is_file():
            raise PageError(f"{page}: chromium wrote no screenshot (rc {r.returncode}): {r.stderr[-500:]}")
        img = _read_png(tmp_png)
        if img.std() == 0:
            raise PageError(f"{page}: the rendered page is blank")
        os.replace(tmp_png, out_png)


def _read_png(path: Path) -> np.ndarray:
    import matplotlib.image as mpimg
    return np.asarray(mpimg.imread(path))


def shot_name(page: Path) -> str:
    """reference/ref-l60-b5/report/index.html -> ref-l60-b5; reports/reference/index.html -> reference."""
    parts = page.resolve().parent.parts
    return parts[-2] if parts[-1] == "report" else parts[-1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pages", nargs="+", type=Path, help="report index.html files")
    ap.add_argument("-o", "--out", type=Path, default=Path("reports/screenshots"))
    a = ap.parse_args(argv)
    try:
        exe = chromium()
        for p in a.pages:
            if not p.is_file():
                raise FileNotFoundError(f"page {p} does not exist")
            check_page(p)
        listing = []
        for p in a.pages:
            name = shot_name(p)
            h = page_height(exe, p)
            render(exe, p, a.out / f"{name}-first-screen.png", FIRST_SCREEN)
            render(exe, p, a.out / f"{name}.png", h)
            listing.append(f"{name}: {p} ({h} px{' , cut' if h >= MAX_HEIGHT else ''})")
            print(f"screenshot: {a.out / (name + '.png')} ({WIDTH} x {h} px)")
        atomic_write(a.out / "index.txt", "\n".join(listing) + "\n")
    except (PageError, FileNotFoundError, subprocess.TimeoutExpired) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
