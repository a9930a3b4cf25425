"""The web app in process (Starlette's test client over the real app and a real SQLite store).

The flow a listener follows, the order clips are served in, and every
security rule: own clips only, tokens, revoked links, the admin page, the
audio route, forged and malformed POSTs, escaping.  The real-browser and
real-server tests are in test_browser.py and test_load.py.
"""

from __future__ import annotations

import csv
import io
import json
import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from dnia.annotate.app import create_app
from dnia.annotate.store import VoteStore
from dnia.annotate.study import Study, StudySettings
from dnia.annotate.tables import AUDIO_SERVED
from tests.annotate.study_roots import sample_root

BASE = "http://127.0.0.1:8080"


class Site:
    """A study on a copy of the sample, its store, an app client and helpers."""

    def __init__(self, root: Path, settings: StudySettings) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # starlette warns that it prefers httpx2
            from starlette.testclient import TestClient
        self.root = root
        self.store = VoteStore.for_root(root)
        self.admin = self.store.rotate_admin_token()
        self.study = Study.of_root(root, settings)
        self.client = TestClient(create_app(self.study, self.store), base_url=BASE)

    def invite(self, name: str) -> str:
        return self.store.invite(name)

    def current(self, token: str) -> tuple[str, dict[str, Any], str]:
        """Follow ``next`` to the clip page: (clip id, its clip-data, the page's HTML)."""
        r = self.client.get(f"/a/{token}/next")
        assert r.status_code == 200, r.text
        return clip_data(r.text)["clip_id"], clip_data(r.text), r.text

    def listen(self, token: str, clip: str) -> None:
        """Fetch the clip's audio, then move its first sending an hour back (as if heard)."""
        assert self.client.get(f"/a/{token}/audio/{clip}").status_code == 200
        s = AUDIO_SERVED.c
        with self.store.engine.begin() as con:
            con.execute(
                AUDIO_SERVED.update()
                .where(s.clip_id == clip)
                .values(first_served_at=s.first_served_at - 3600.0)
            )

    def vote(self, token: str, choice: str = "B", *, heard: bool = True, **extra: Any) -> Any:
        clip, data, _ = self.current(token)
        if heard:
            self.listen(token, clip)
        body = {"clip_id": clip, "choice": choice, "listened_s": 5.0, "seconds_to_vote": 7.0}
        return self.client.post(
            data["vote_url"], json={**body, **extra}, headers={"X-DNIA-Form": data["form_token"]}
        )


def clip_data(html: str) -> dict[str, Any]:
    m = re.search(r'<script type="application/json" id="clip-data">(.*?)</script>', html, re.S)
    assert m, html[:500]
    return json.loads(m.group(1))


def letters_shown(html: str) -> str:
    return "".join(re.findall(r'data-choice="(.)"', html))


def option_locked(html: str) -> list[bool]:
    """Whether each option button of a clip page is rendered disabled, in page order."""
    return [
        " disabled" in b for b in re.findall(r'<button type="button" class="option[^>]*>', html)
    ]


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    s = Site(sample_root(tmp_path / "root"), StudySettings(votes_per_clip=2))
    yield s
    s.store.close()


def test_a_listener_reads_the_instructions_votes_and_resumes(site: Site) -> None:
    token = site.invite("alice")
    first = site.client.get(f"/a/{token}")
    assert first.status_code == 200 and "Listen carefully" in first.text
    assert "60 seconds per clip" in first.text
    clip, data, html = site.current(token)
    assert data["heard"] is False and data["time_limit_s"] == 60.0
    assert option_locked(html) == [True] * 5
    shown = letters_shown(html)
    assert sorted(shown) == list("ABCDE") and shown[-1] == "E"
    assert site.client.get(f"/a/{token}/next").url.path == f"/a/{token}/c/{clip}"  # stable
    r = site.client.post(
        data["vote_url"],
        json={"clip_id": clip, "choice": "C", "listened_s": 9.5, "seconds_to_vote": 11.0},
        headers={"X-DNIA-Form": data["form_token"]},
    )
    assert r.status_code == 200 and r.json() == {"ok": True, "next": f"/a/{token}/next"}
    second, data2, html2 = site.current(token)
    assert second != clip and data2["back_url"] == f"/a/{token}/c/{clip}"
    assert '<span id="progress">1 of 10</span>' in html2
    # Opening the link again skips the instructions and resumes at the unvoted clip.
    again = site.client.get(f"/a/{token}")
    assert again.url.path == f"/a/{token}/c/{second}"
    # The judged clip can be revisited: heard, its choice marked, buttons enabled.
    back = site.client.get(f"/a/{token}/c/{clip}")
    assert clip_data(back.text)["heard"] is True and option_locked(back.text) == [False] * 5
    assert 'class="option chosen" data-choice="C"' in back.text
    row = next(site.store.rows())
    assert row["shown_order"] == shown and row["listened_s"] == 9.5
    assert json.loads(row["settings"])["votes_per_clip"] == 2
    assert json.loads(row["settings"])["confirm"] is True  # the default: the paper's Confirm


@pytest.mark.parametrize("confirm", [True, False])
def test_the_clip_page_and_the_vote_say_whether_a_confirm_step_is_taken(
    tmp_path: Path, confirm: bool
) -> None:
    s = Site(sample_root(tmp_path / "root"), StudySettings(confirm=confirm))
    try:
        token = s.invite("l1")
        first = s.client.get(f"/a/{token}")
        assert ("Enter confirms it" in first.text) is confirm
        assert ("it is saved at once" in first.text) is not confirm
        clip, data, html = s.current(token)
        assert data["confirm"] is confirm
        assert ('id="confirm"' in html) is confirm  # the Confirm button, locked until a choice
        if confirm:
            assert re.search(r'<button type="button" id="confirm"[^>]* disabled>Confirm<', html)
        assert s.vote(token).status_code == 200
        (row,) = list(s.store.rows())
        assert json.loads(row["settings"])["confirm"] is confirm
        revisit = s.client.get(f"/a/{token}/c/{clip}").text
        assert ("choose again and confirm" in revisit) is confirm
    finally:
        s.store.close()


def test_least_voted_clips_come_first_and_a_full_clip_is_served_no_more(site: Site) -> None:
    tokens = [site.invite(f"l{i}") for i in range(3)]
    seen: dict[str, list[str]] = {t: [] for t in tokens}
    for _ in range(10):
        for t in tokens[:2]:
            clip, _, _ = site.current(t)
            seen[t].append(clip)
            assert site.vote(t).status_code == 200
    # Two listeners, cap 2: the first ten votes of each cover all ten clips, each clip once
    # before any clip gets its second vote (least-voted first), in different orders.
    assert sorted(seen[tokens[0]]) == sorted(site.study.clip_ids)
    assert seen[tokens[0]] != seen[tokens[1]]
    assert site.store.counts() == {c: 2 for c in site.study.clip_ids}
    late = site.client.get(f"/a/{tokens[2]}/next")
    assert late.url.path == f"/a/{tokens[2]}/done"
    assert "nothing more for you to hear" in late.text


def test_options_keep_release_order_without_shuffling(tmp_path: Path) -> None:
    s = Site(sample_root(tmp_path / "root"), StudySettings(shuffle_options=False))
    token = s.invite("a")
    _, _, html = s.current(token)
    assert letters_shown(html) == "ABCDE"
    assert s.vote(token, "A").status_code == 200
    assert next(s.store.rows())["shown_order"] == "ABCDE"


def test_a_listener_cannot_see_hear_or_vote_on_anothers_clip(site: Site) -> None:
    alice, bob = site.invite("alice"), site.invite("bob")
    _, bob_data, _ = site.current(bob)
    # A clip alice was served and voted on, and bob was not served.
    while True:
        clip, _, _ = site.current(alice)
        assert site.vote(alice, "E").status_code == 200
        if clip != bob_data["clip_id"]:
            break
    other = site.client.get(f"/a/{bob}/c/{clip}")
    assert other.url.path != f"/a/{bob}/c/{clip}"  # sent to bob's own clip instead
    assert site.client.get(f"/a/{bob}/audio/{clip}").status_code == 403
    r = site.client.post(
        f"/a/{bob}/vote",
        json={"clip_id": clip, "choice": "A"},
        headers={"X-DNIA-Form": bob_data["form_token"]},
    )
    assert r.status_code == 409
    assert site.client.get(f"/a/{bob}/c/{clip}").url.path == f"/a/{bob}/c/{bob_data['clip_id']}"
    # Alice's page token does not work for bob's link, nor bob's for alice's.
    _, alice_data, _ = site.current(alice)
    r = site.client.post(
        f"/a/{bob}/vote",
        json={"clip_id": bob_data["clip_id"], "choice": "A"},
        headers={"X-DNIA-Form": alice_data["form_token"]},
    )
    assert r.status_code == 403
    assert all(who == "alice" for _, who, _ in site.store.votes())


def test_unknown_and_revoked_links_are_refused(site: Site) -> None:
    token = site.invite("carol")
    _, data, _ = site.current(token)
    assert site.client.get("/a/" + "A" * 32).status_code == 404
    assert site.client.get("/a/short").status_code == 404
    site.store.revoke("carol")
    for path in (
        "",
        "/next",
        "/instructions",
        f"/c/{data['clip_id']}",
        f"/audio/{data['clip_id']}",
    ):
        assert site.client.get(f"/a/{token}{path}").status_code == 403, path
    r = site.client.post(
        data["vote_url"],
        json={"clip_id": data["clip_id"], "choice": "A"},
        headers={"X-DNIA-Form": data["form_token"]},
    )
    assert r.status_code == 403 and site.store.votes() == []


def test_the_admin_page_and_export_need_the_admin_token(site: Site) -> None:
    token = site.invite("dave")
    assert site.vote(token, "D").status_code == 200
    for path in ("", "/votes.csv", "/stats.json"):
        assert site.client.get(f"/admin/{'B' * 32}{path}").status_code == 404
        assert site.client.get(f"/admin/{token}{path}").status_code == 404  # a listener's token
    page = site.client.get(f"/admin/{site.admin}")
    assert page.status_code == 200 and "dave" in page.text
    rows = list(csv.DictReader(io.StringIO(site.client.get(f"/admin/{site.admin}/votes.csv").text)))
    assert [(r["annotator"], r["choice"]) for r in rows] == [("dave", "D")]
    stats = site.client.get(f"/admin/{site.admin}/stats.json").json()
    assert stats["n_votes"] == 1 and stats["annotators"]["dave"]["votes"] == 1


def test_the_audio_route_answers_ranges_and_serves_only_the_roots_clips(site: Site) -> None:
    token = site.invite("eve")
    clip, _, _ = site.current(token)
    wav = (site.root / "audio" / f"{clip}.wav").read_bytes()
    whole = site.client.get(f"/a/{token}/audio/{clip}")
    assert whole.status_code == 200 and whole.content == wav
    assert whole.headers["content-type"] == "audio/wav"
    part = site.client.get(f"/a/{token}/audio/{clip}", headers={"Range": "bytes=100-199"})
    assert part.status_code == 206 and part.content == wav[100:200]
    assert part.headers["content-range"] == f"bytes 100-199/{len(wav)}"
    for bad in (
        "..%2Fannotation.csv",
        "%2E%2E%2F%2E%2E%2Fetc%2Fpasswd",
        "LU_999",
        "annotation.csv",
    ):
        assert site.client.get(f"/a/{token}/audio/{bad}").status_code == 404, bad
    assert site.client.get(f"/a/{token}/audio/../../annotation.csv").status_code == 404


def _post(site: Site, url: str, body: Any, **headers: str) -> Any:
    content = body if isinstance(body, bytes) else json.dumps(body).encode()
    return site.client.post(
        url, content=content, headers={"content-type": "application/json", **headers}
    )


def test_forged_and_malformed_posts_get_4xx_and_change_nothing(site: Site) -> None:
    token = site.invite("frank")
    clip, data, _ = site.current(token)
    url, form = data["vote_url"], data["form_token"]
    good = {"clip_id": clip, "choice": "A"}
    cases = [
        (_post(site, url, good), 403),  # no form token
        (_post(site, url, good, **{"X-DNIA-Form": "0" * 64}), 403),
        (_post(site, url, good, **{"X-DNIA-Form": form, "Origin": "http://evil.example"}), 403),
        (_post(site, url, good, **{"X-DNIA-Form": form, "Sec-Fetch-Site": "cross-site"}), 403),
        (
            site.client.post(
                url,
                content=b"choice=A",
                headers={"X-DNIA-Form": form, "content-type": "text/plain"},
            ),
            415,
        ),
        (_post(site, url, b"{not json", **{"X-DNIA-Form": form}), 400),
        (_post(site, url, b"\xff\xfe", **{"X-DNIA-Form": form}), 400),
        (_post(site, url, [good], **{"X-DNIA-Form": form}), 400),
        (_post(site, url, {**good, "choice": "F"}, **{"X-DNIA-Form": form}), 422),
        (_post(site, url, {**good, "choice": 1}, **{"X-DNIA-Form": form}), 422),
        (_post(site, url, {**good, "clip_id": ["x"]}, **{"X-DNIA-Form": form}), 404),
        (_post(site, url, {**good, "clip_id": "../annotation"}, **{"X-DNIA-Form": form}), 404),
        (_post(site, url, {**good, "listened_s": -1}, **{"X-DNIA-Form": form}), 422),
        (_post(site, url, {**good, "listened_s": "5"}, **{"X-DNIA-Form": form}), 422),
        (_post(site, url, {**good, "seconds_to_vote": True}, **{"X-DNIA-Form": form}), 422),
        (_post(site, url, b'{"clip_id": "x", "listened_s": NaN}', **{"X-DNIA-Form": form}), 404),
        (_post(site, url, {**good, "pad": "x" * 10000}, **{"X-DNIA-Form": form}), 413),
        (site.client.get(url), 405),
        (site.client.put(url, json=good), 405),
    ]
    for i, (response, status) in enumerate(cases):
        assert response.status_code == status, (i, response.status_code, response.text)
        assert response.status_code == 405 or "error" in response.json()
    assert site.store.votes() == []
    same_origin = _post(
        site, url, good, **{"X-DNIA-Form": form, "Origin": BASE, "Sec-Fetch-Site": "same-origin"}
    )
    assert same_origin.status_code == 200 and site.store.votes() == [(clip, "frank", "A")]


def test_no_request_gets_a_500(site: Site) -> None:
    token = site.invite("gina")
    paths = [
        "/a/",
        "/a/%00",
        f"/a/{token}/c/",
        f"/a/{token}/c/%00",
        f"/a/{token}/c/{'x' * 5000}",
        f"/a/{token}/audio/%ff",
        f"/admin/{'%' * 3}",
        "/static/../annotation.csv",
        "/static/%2e%2e/%2e%2e/annotation.csv",
        f"/a/{token}/timeout",
        "/" + "a/" * 200,
    ]
    for path in paths:
        r = site.client.get(path)
        assert r.status_code < 500, (path, r.status_code)
        assert "annotation" not in r.text or r.status_code == 404
    r = site.client.post(
        f"/a/{token}/timeout", content=b"{}", headers={"content-type": "application/json"}
    )
    assert r.status_code == 403


def test_pages_escape_transcripts_and_options_and_send_security_headers(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    text = (root / "annotation.csv").read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(text)))
    for r in rows:
        r["transcription"] = 'Go <script>alert(1)</script> & turn "left"'
        r["choices"] = r["choices"].replace("A: ", 'A: <img src=x onerror="alert(1)"> ', 1)
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    (root / "annotation.csv").write_text(out.getvalue(), encoding="utf-8")
    s = Site(root, StudySettings(transcript=True))
    token = s.invite('"><b>x</b>')
    _, _, html = s.current(token)
    assert "<script>alert" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<img" not in html and "&lt;img src=x" in html
    assert "&amp; turn &#34;left&#34;" in html or "&amp; turn &quot;left&quot;" in html
    intro = s.client.get(f"/a/{token}/instructions")
    assert "<b>x</b>" not in intro.text
    for path in (f"/a/{token}/instructions", "/static/annotate.js", "/nowhere"):
        headers = s.client.get(path).headers
        assert "script-src 'self'" in headers["content-security-policy"], path
        assert headers["referrer-policy"] == "no-referrer"
        assert headers["x-content-type-options"] == "nosniff"


def test_a_timed_out_clip_is_recorded_and_the_next_one_served(site: Site) -> None:
    token = site.invite("hal")
    clip, data, _ = site.current(token)
    r = _post(
        site,
        data["timeout_url"],
        {"clip_id": clip, "listened_s": 2.0},
        **{"X-DNIA-Form": data["form_token"]},
    )
    assert r.status_code == 200
    assert site.store.timeouts() == {clip: 1} and site.store.votes() == []
    nxt, _, _ = site.current(token)
    assert nxt != clip
