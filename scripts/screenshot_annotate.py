"""The README's screenshot of ``dnia annotate``'s clip page (``docs/annotate.png``).

Makes a temporary copy of the embedded sample (10 clips), invites
``listener-1``, starts ``dnia annotate serve`` on a free port of 127.0.0.1,
opens the first clip page in headless Chromium at 1000x760 CSS pixels, plays
the clip to its end (muted) so the options are unlocked, selects the second
option with key 2 (highlighted, the Confirm button unlocked; nothing voted), and
saves a PNG.

Run it from the repository root::

    .venv/bin/python scripts/screenshot_annotate.py [--out docs/annotate.png]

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

from tests.annotate.study_roots import (  # noqa: E402
    CHROMIUM_ARGS,
    Server,
    invite,
    listen_to_end,
    sample_root,
)

#: The page's size, CSS pixels (width, height).
VIEWPORT = (1000, 760)

#: Milliseconds to wait for a page or the audio's ``ended`` event.
WAIT_MS = 30_000


def chromium_path() -> str:
    """Chromium's executable; exits with a one-line message where there is none."""
    path = shutil.which("chromium")
    if path is None:
        sys.exit("screenshot_annotate: no chromium on PATH (Debian: apt install chromium)")
    return path


def screenshot(out: Path) -> Path:
    """Serve a temporary sample root and save its first clip page, heard, to ``out`` (PNG)."""
    from playwright.sync_api import sync_playwright  # deferred: only this script needs it

    executable = chromium_path()
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="dnia-screenshot-") as tmp:
        root = sample_root(Path(tmp) / "root")
        token = invite(root, "listener-1")
        with Server(root) as server, sync_playwright() as p:
            browser = p.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
            width, height = VIEWPORT
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(f"{server.base}/a/{token}/next")
            page.wait_for_url(lambda u: "/c/" in u, timeout=WAIT_MS)
            listen_to_end(page, WAIT_MS)
            # The controls show where playback stopped and the mute: rewind, unmute (it is paused).
            page.evaluate(
                "() => new Promise(done => { const p = document.getElementById('player');"
                " p.muted = false; p.addEventListener('seeked', done, {once: true});"
                " p.currentTime = 0; })"
            )
            page.keyboard.press("2")  # selected, not yet confirmed: no vote is cast
            page.mouse.move(0, 0)
            page.screenshot(path=str(out))
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=REPO / "docs" / "annotate.png", help="the PNG to write"
    )
    args = parser.parse_args(argv)
    print(screenshot(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
