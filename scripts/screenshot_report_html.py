"""The README's screenshot of ``report.html`` (``docs/report-html.png``).

Makes a temporary copy of the embedded sample (10 clips), evaluates
``baseline:keyword`` and ``baseline:prior`` on it in the modes transcript and
cues-noreason (no model to download, seconds), writes the report, opens
``report.html`` from ``file://`` in headless Chromium at 1100x900 CSS pixels,
filters the clips to ``baseline:prior``, mode transcript, "model disagrees
with the listeners", scrolls to the clip list and saves a PNG (palette
quantised by Pillow where it is installed, to stay small).

Run it from the repository root::

    .venv/bin/python scripts/screenshot_report_html.py [--out docs/report-html.png]

It needs Debian's ``chromium`` on PATH and Playwright for Python (the dev
extra; ``playwright install`` is not needed).  Not a test.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from click.testing import CliRunner  # noqa: E402

from dnia.cli import main  # noqa: E402
from dnia.paths import sample_root  # noqa: E402
from tests.annotate.study_roots import CHROMIUM_ARGS  # noqa: E402

#: The page's size, CSS pixels (width, height).
VIEWPORT = (1100, 900)
MODELS = ("baseline:keyword", "baseline:prior")


def _evaluate(root: Path, out: Path) -> Path:
    """Both baselines into ``out``; the path of its report.html."""
    for model in MODELS:
        args = ["eval", str(root), "-m", model, "--modes", "transcript,cues-noreason"]
        result = CliRunner().invoke(main, [*args, "-o", str(out)])
        if result.exit_code != 0:
            sys.exit(f"screenshot_report_html: dnia eval failed: {result.output}")
    return out / "report" / "report.html"


def _shrink(path: Path) -> None:
    """Quantise the PNG to 128 colours where Pillow is installed (the page is flat colour)."""
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=128)
    small.save(path, optimize=True)


def shoot(page_path: Path, out: Path) -> None:
    """Open ``page_path``, filter it and save the screenshot to ``out``."""
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    if chromium is None:
        sys.exit("screenshot_report_html: no chromium on PATH (Debian: apt install chromium)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": VIEWPORT[0], "height": VIEWPORT[1]})
        page.goto(page_path.as_uri())
        page.select_option("#f-model", "baseline:prior")
        page.select_option("#f-mode", "transcript")
        page.check("#f-disagree")
        page.locator("#clips").scroll_into_view_if_needed()
        page.evaluate("() => document.getElementById('clips').scrollIntoView()")
        page.screenshot(path=str(out))
        browser.close()
    _shrink(out)


def main_(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "report-html.png")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "sample"
        shutil.copytree(sample_root(), root)
        shoot(_evaluate(root, Path(tmp) / "out"), args.out)
    print(f"{args.out} ({args.out.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main_()
