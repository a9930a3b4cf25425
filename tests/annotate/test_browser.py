"""The listening study in a real browser: headless Chromium against ``dnia annotate serve``.

With ``--no-confirm``, one listener goes through the instructions, hears two
clips to their end (muted, seeking near the end while playing), votes with a
click and with a key, goes back with Backspace to change a vote, comes back in
a fresh browser context and resumes at a clip without a vote; ``dnia annotate
export`` then holds exactly the votes cast.  With the default ``--confirm``
(the paper's page), a click or a key only selects an option, and no vote is
stored until the Confirm button or Enter casts it.  Another test shows a
transcript holding markup with ``--transcript`` and checks it is shown escaped.

Skipped where Chromium (``/usr/bin/chromium``, Debian's package) or
Playwright for Python (the dev extra) is missing; ``playwright install`` is
not needed.
"""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from dnia.annotate.store import VoteStore
from tests.annotate.study_roots import (
    CHROMIUM_ARGS,
    SAMPLE,
    Server,
    dnia,
    invite,
    listen_to_end,
    sample_root,
)

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright is not installed (pip install -e '.[dev]')"
)

CHROMIUM = shutil.which("chromium")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        CHROMIUM is None, reason="no chromium on PATH (Debian: apt install chromium)"
    ),
]

#: Milliseconds to wait for a page, a redirect or the audio's ``ended`` event.
WAIT_MS = 20_000

MARKUP = 'Turn left at the <b>bold</b> & "quotes" sign, then stop.'


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """A headless Chromium for the module's tests."""
    with sync_api.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


class Problems:
    """Uncaught JavaScript errors and console errors of every page of a context."""

    def __init__(self, context: Any) -> None:
        self.seen: list[str] = []
        context.on("page", self.watch)

    def watch(self, page: Any) -> None:
        page.on("pageerror", lambda error: self.seen.append(f"page error: {error}"))
        page.on("console", self.console)

    def console(self, msg: Any) -> None:
        if msg.type == "error" and not msg.location.get("url", "").endswith("/favicon.ico"):
            self.seen.append(f"console error: {msg.text} at {msg.location}")


def clip_of(url: str) -> str:
    """The clip id of a clip page's URL (``.../a/TOKEN/c/CLIP``)."""
    m = re.search(r"/c/([^/?#]+)$", url)
    assert m, f"not a clip page: {url}"
    return m.group(1)


def options(page: Any) -> list[dict[str, Any]]:
    """The option buttons in page order: their letter, disabled and chosen state."""
    return page.eval_on_selector_all(
        "button.option",
        "bs => bs.map(b => ({letter: b.dataset.choice, disabled: b.disabled,"
        " chosen: b.classList.contains('chosen')}))",
    )


def next_clip_page(page: Any, leaving: str) -> str:
    """Wait for a clip page other than ``leaving`` to load; return its clip id."""
    page.wait_for_url(lambda u: "/c/" in u and clip_of(u) != leaving, timeout=WAIT_MS)
    page.wait_for_load_state("load")
    return clip_of(page.url)


def check_fresh_clip(page: Any) -> list[str]:
    """A clip not yet judged: five locked options A-E (E last); return the letters shown."""
    shown = options(page)
    letters = [o["letter"] for o in shown]
    assert len(shown) == 5, shown
    assert sorted(letters) == list("ABCDE") and letters[-1] == "E", letters
    assert all(o["disabled"] for o in shown), f"options unlocked before the clip was heard: {shown}"
    assert not any(o["chosen"] for o in shown), shown
    return letters


def transcription(root: Path, clip_id: str) -> str:
    """The annotation's transcription of ``clip_id``."""
    with (root / "annotation.csv").open(encoding="utf-8", newline="") as f:
        for row in csv.DictReader(f):
            if Path(row["audio_name"]).stem == clip_id:
                return row["transcription"]
    raise AssertionError(f"{clip_id} is not in {root}/annotation.csv")


def exported(root: Path, out: Path) -> dict[str, dict[str, str]]:
    """``dnia annotate export``'s rows, by clip id."""
    dnia("annotate", "export", str(root), "--out", str(out))
    rows = list(csv.DictReader(io.StringIO(out.read_text(encoding="utf-8"))))
    by_clip = {r["clip_id"]: r for r in rows}
    assert len(by_clip) == len(rows), rows
    return by_clip


def test_listener_votes_goes_back_and_resumes(browser: Any, tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    token = invite(root, "listener-1")
    with Server(root, "--time-limit-s", "0", "--no-confirm") as server:
        link = f"{server.base}/a/{token}"
        context = browser.new_context()
        problems = Problems(context)
        page = context.new_page()

        # 1. The instructions, then the first clip.
        page.goto(link)
        assert "Listen carefully" in page.inner_text("main")
        page.click("#start")
        first = next_clip_page(page, leaving="")

        # 2. Five locked options, no Confirm button; no transcript by default.
        shown_first = check_fresh_clip(page)
        assert page.locator("#confirm").count() == 0
        assert page.locator("#transcript").count() == 0
        assert transcription(root, first) not in page.inner_text("body")
        assert page.inner_text("#progress") == "0 of 10"

        # 3. Heard to the end, one option clicked.
        listen_to_end(page)
        letter_first = shown_first[0]
        page.click(f"button.option[data-choice='{letter_first}']")
        second = next_clip_page(page, leaving=first)
        assert page.inner_text("#progress") == "1 of 10"

        # 4. The second clip: heard, then key 2.
        shown_second = check_fresh_clip(page)
        listen_to_end(page)
        letter_second = shown_second[1]
        page.keyboard.press("2")
        third = next_clip_page(page, leaving=second)
        assert third not in (first, second)
        assert page.inner_text("#progress") == "2 of 10"

        # 5. Backspace: the second clip again, open without listening, its vote marked; changed.
        page.keyboard.press("Backspace")
        assert next_clip_page(page, leaving=third) == second
        again = options(page)
        assert [o["letter"] for o in again] == shown_second
        assert not any(o["disabled"] for o in again), again
        assert [o["letter"] for o in again if o["chosen"]] == [letter_second]
        assert page.get_attribute("#back", "href").endswith(f"/c/{first}")
        changed = next(x for x in shown_second if x != letter_second)
        page.click(f"button.option[data-choice='{changed}']")
        assert next_clip_page(page, leaving=second) == third
        assert problems.seen == []
        context.close()

        # 6. A fresh browser resumes at the clip without a vote.
        context = browser.new_context()
        problems = Problems(context)
        page = context.new_page()
        page.goto(link)
        page.wait_for_url(lambda u: "/c/" in u, timeout=WAIT_MS)
        assert clip_of(page.url) == third
        assert page.inner_text("#progress") == "2 of 10"
        check_fresh_clip(page)
        assert problems.seen == []
        context.close()

        # 7. The export holds the two votes, the second one changed.
        votes = exported(root, tmp_path / "votes.csv")
    assert sorted(votes) == sorted([first, second])
    assert votes[first]["choice"] == letter_first
    assert votes[second]["choice"] == changed
    for clip, shown in ((first, shown_first), (second, shown_second)):
        row = votes[clip]
        assert row["annotator"] == "listener-1"
        assert json.loads(row["settings"])["confirm"] is False, row
        assert row["shown_order"] == "".join(shown), row
        assert float(row["seconds_to_vote"]) > 0, row
        assert float(row["listened_s"]) > 0, row  # the changed vote keeps the first visit's


def stored_choices(root: Path) -> dict[str, str | None]:
    """The votes in ``root``'s store now (the server running): each clip's choice."""
    store = VoteStore.for_root(root, read_only=True)  # the server keeps writing
    try:
        return {r["clip_id"]: r["choice"] for r in store.rows()}
    finally:
        store.close()


def selected(page: Any) -> list[str]:
    """The letters of the option buttons highlighted as selected (not yet a vote)."""
    return [
        o["letter"]
        for o in page.eval_on_selector_all(
            "button.option",
            "bs => bs.map(b => ({letter: b.dataset.choice,"
            " on: b.classList.contains('selected') && b.getAttribute('aria-pressed') === 'true'}))",
        )
        if o["on"]
    ]


def confirm_locked(page: Any) -> bool:
    return bool(page.eval_on_selector("#confirm", "b => b.disabled"))


def stays(page: Any, clip: str, ms: int = 600) -> None:
    """Wait ``ms``; the page is still the clip page of ``clip`` (no vote moved it on)."""
    page.wait_for_timeout(ms)
    assert clip_of(page.url) == clip


def test_a_choice_waits_for_confirm_by_click_or_enter(browser: Any, tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    token = invite(root, "listener-1")
    with Server(root, "--time-limit-s", "0") as server:  # --confirm is the default
        context = browser.new_context()
        problems = Problems(context)
        page = context.new_page()
        page.goto(f"{server.base}/a/{token}")
        assert "1 to 5 select an option, Enter confirms it" in page.inner_text("main")
        page.click("#start")
        first = next_clip_page(page, leaving="")
        shown_first = check_fresh_clip(page)
        assert confirm_locked(page)  # nothing to confirm before a choice
        listen_to_end(page)
        assert confirm_locked(page) and selected(page) == []
        page.keyboard.press("Enter")  # Enter with nothing selected casts nothing
        stays(page, first)

        # A click selects (highlighted, Confirm unlocked), a key moves the selection: no vote.
        page.click(f"button.option[data-choice='{shown_first[0]}']")
        assert selected(page) == [shown_first[0]] and not confirm_locked(page)
        stays(page, first)
        page.keyboard.press("2")
        assert selected(page) == [shown_first[1]]
        stays(page, first)
        assert stored_choices(root) == {}
        page.click("#confirm")
        second = next_clip_page(page, leaving=first)
        assert stored_choices(root) == {first: shown_first[1]}

        # The second clip: a key selects, Enter confirms (focus on an option does not matter).
        shown_second = check_fresh_clip(page)
        listen_to_end(page)
        page.click(f"button.option[data-choice='{shown_second[3]}']")
        page.keyboard.press("3")
        assert selected(page) == [shown_second[2]]
        stays(page, second)
        assert stored_choices(root) == {first: shown_first[1]}
        page.keyboard.press("Enter")
        third = next_clip_page(page, leaving=second)
        assert third not in (first, second)
        assert stored_choices(root) == {first: shown_first[1], second: shown_second[2]}

        # Back to the first clip: its vote marked, changed only on Confirm.
        page.keyboard.press("Backspace")
        assert next_clip_page(page, leaving=third) == second
        page.keyboard.press("Backspace")
        assert next_clip_page(page, leaving=second) == first
        assert [o["letter"] for o in options(page) if o["chosen"]] == [shown_first[1]]
        assert confirm_locked(page)
        page.keyboard.press("1")
        stays(page, first)
        assert stored_choices(root)[first] == shown_first[1]
        page.keyboard.press("Enter")
        next_clip_page(page, leaving=first)
        assert problems.seen == []
        context.close()
        votes = exported(root, tmp_path / "votes.csv")
    assert sorted(votes) == sorted([first, second])
    assert votes[first]["choice"] == shown_first[0] and votes[second]["choice"] == shown_second[2]
    for row in votes.values():
        assert json.loads(row["settings"])["confirm"] is True, row


def test_changed_vote_keeps_the_listening(browser: Any, tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    token = invite(root, "listener-1")
    with Server(root, "--time-limit-s", "0", "--no-confirm") as server:
        context = browser.new_context()
        page = context.new_page()
        page.goto(f"{server.base}/a/{token}")
        page.click("#start")
        first = next_clip_page(page, leaving="")
        listen_to_end(page)
        page.keyboard.press("1")
        second = next_clip_page(page, leaving=first)
        page.keyboard.press("Backspace")
        assert next_clip_page(page, leaving=second) == first
        page.keyboard.press("2")
        next_clip_page(page, leaving=first)
        context.close()
        votes = exported(root, tmp_path / "votes.csv")
    assert list(votes) == [first]
    assert float(votes[first]["listened_s"]) > 0, votes[first]  # the first visit's, kept


def markup_root(base: Path) -> tuple[Path, str]:
    """A one-clip root whose transcription holds markup; the root and the clip id."""
    with (SAMPLE / "annotation.csv").open(encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        fields = list(reader.fieldnames or [])
        row = next(reader)
    row["transcription"] = MARKUP
    (base / "audio").mkdir(parents=True)
    shutil.copy2(SAMPLE / "audio" / row["audio_name"], base / "audio" / row["audio_name"])
    with (base / "annotation.csv").open("w", encoding="utf-8", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
        writer.writeheader()
        writer.writerow(row)
    return base, Path(row["audio_name"]).stem


def test_transcript_is_shown_escaped(browser: Any, tmp_path: Path) -> None:
    root, clip = markup_root(tmp_path / "root")
    token = invite(root, "listener-1")
    with Server(root, "--time-limit-s", "0", "--transcript") as server:
        context = browser.new_context()
        problems = Problems(context)
        page = context.new_page()
        page.goto(f"{server.base}/a/{token}")
        page.click("#start")
        assert next_clip_page(page, leaving="") == clip
        assert page.inner_text("#transcript") == MARKUP
        assert page.locator("#transcript b").count() == 0
        assert page.locator("#transcript *").count() == 0
        assert "&lt;b&gt;bold&lt;/b&gt; &amp;" in page.inner_html("#transcript")
        check_fresh_clip(page)
        assert problems.seen == []
        context.close()


def test_a_clip_not_voted_in_time_times_out_and_the_next_loads(
    browser: Any, tmp_path: Path
) -> None:
    root = sample_root(tmp_path / "root")
    token = invite(root, "listener-1")
    with Server(root, "--time-limit-s", "2") as server:
        context = browser.new_context()
        problems = Problems(context)
        page = context.new_page()
        page.goto(f"{server.base}/a/{token}")
        page.click("#start")
        first = next_clip_page(page, leaving="")
        page.wait_for_function(
            "() => /\\d+ s left/.test(document.getElementById('timer').textContent)",
            timeout=WAIT_MS,
        )
        second = next_clip_page(page, leaving=first)  # nobody voted: the timer moved on
        assert second != first
        assert problems.seen == []
        context.close()
        stats = dnia(
            "annotate", "stats", str(root), "--json", str(tmp_path / "s.json"), check=False
        )
    assert stats.returncode == 1 and "no votes yet" in stats.stderr + stats.stdout
    export = dnia("annotate", "export", str(root), "--out", str(tmp_path / "v.csv"), check=False)
    assert export.returncode == 1 and not (tmp_path / "v.csv").exists()
    store = VoteStore.for_root(root, create=False)  # the timeouts are recorded, not as votes
    assert first in store.timeouts() and store.votes() == []
    store.close()
