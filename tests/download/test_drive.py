"""Google Drive's large-file flow against a server on 127.0.0.1 that answers as Drive does:
the older confirm-token link (with its download_warning cookie), the current form with
hidden inputs (id, export, confirm, uuid) on drive.usercontent.google.com, and its
refusal pages."""

from __future__ import annotations

import pytest

from dnia.download import DownloadError, audio_url, fetch
from tests.download.server import (
    TOKEN,
    UUID,
    Served,
    drive_form_flow,
    drive_quota_page,
    drive_token_flow,
    send_file,
    send_html,
)

FILE_ID = "1s34hZIs_Pl6VYbfGHF0QAknF96dTO_zy"
DISPOSITION = "attachment; filename=\"DNIA_audio.zip\"; filename*=UTF-8''DNIA_audio.zip"
FAST = dict(backoff=0.0, show_progress=False)


def _archive(payload: bytes) -> Served:
    return Served(payload, content_type="application/x-zip-compressed", disposition=DISPOSITION)


def test_audio_url_is_drive_download_url(monkeypatch):
    assert audio_url() == f"https://drive.google.com/uc?export=download&id={FILE_ID}"
    monkeypatch.setenv("DNIA_DRIVE_BASE", "http://127.0.0.1:9/")
    assert audio_url() == f"http://127.0.0.1:9/uc?export=download&id={FILE_ID}"


def test_token_in_link_flow(server, tmp_path, payload, payload_sha):
    drive_token_flow(server, FILE_ID, _archive(payload))
    got = fetch(audio_url(server.url()), tmp_path / "a", sha256=payload_sha, drive=True, **FAST)
    assert (tmp_path / "a").read_bytes() == payload and got.filename == "DNIA_audio.zip"
    first, second = server.seen
    assert "confirm" not in first.query and first.status == 200
    assert second.query == {"export": "download", "confirm": TOKEN, "id": FILE_ID}
    assert "download_warning_" in second.headers.get("Cookie", "")  # the cookie went back
    assert second.status == 200


def test_form_flow_on_usercontent_host(server, tmp_path, payload, payload_sha):
    drive_form_flow(server, FILE_ID, _archive(payload))
    got = fetch(audio_url(server.url()), tmp_path / "a", sha256=payload_sha, drive=True, **FAST)
    assert (tmp_path / "a").read_bytes() == payload and got.sha256 == payload_sha
    assert [s.path for s in server.seen] == ["/uc", "/download", "/download"]
    assert server.seen[-1].query == {
        "id": FILE_ID,
        "export": "download",
        "confirm": "t",
        "uuid": UUID,
    }
    assert got.url.startswith(server.url("/download?"))


def test_form_flow_resumes_after_a_drop(server, tmp_path, payload, payload_sha):
    archive = _archive(payload)
    archive.drops, archive.drop_after = 1, 400_000
    drive_form_flow(server, FILE_ID, archive)
    got = fetch(
        audio_url(server.url()), tmp_path / "a", sha256=payload_sha, drive=True, retries=1, **FAST
    )
    assert (tmp_path / "a").read_bytes() == payload
    assert len(got.resumed_from) == 1 and 0 < got.resumed_from[0] <= 400_000
    resumed = [s for s in server.seen if s.headers.get("Range")]
    assert resumed and resumed[-1].query.get("uuid") == UUID and resumed[-1].status == 206


def test_cookie_only_confirmation(server, tmp_path, payload):
    served = _archive(payload)

    def uc(h, seen):
        if seen.query.get("confirm") == TOKEN:
            return send_file(h, seen, served)
        cookie = f"download_warning_0_{FILE_ID}={TOKEN}; Path=/"
        send_html(
            h,
            seen,
            "<html><title>Google Drive</title><body>wait</body></html>",
            headers={"Set-Cookie": cookie},
        )

    server.routes["/uc"] = uc
    fetch(audio_url(server.url()), tmp_path / "a", drive=True, **FAST)
    assert (tmp_path / "a").read_bytes() == payload


def test_quota_page_is_reported_in_drives_words(server, tmp_path):
    drive_quota_page(server)
    with pytest.raises(DownloadError) as err:
        fetch(audio_url(server.url()), tmp_path / "a", drive=True, **FAST)
    assert "Google Drive answered" in str(err.value)
    assert "Too many users have viewed or downloaded this file recently" in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_page_without_a_way_on(server, tmp_path):
    page = "<!DOCTYPE html><html><head><title>Google Drive - Page Not Found</title></head></html>"
    server.routes["/uc"] = lambda h, seen: send_html(h, seen, page)
    with pytest.raises(DownloadError) as err:
        fetch(audio_url(server.url()), tmp_path / "a", drive=True, **FAST)
    assert "HTML page ('Google Drive - Page Not Found')" in str(err.value)
    assert "offers no download link; nothing was saved" in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_endless_confirmation_pages_stop(server, tmp_path, payload):
    drive_form_flow(server, FILE_ID, _archive(payload))
    # A Drive that never accepts the confirmation: the form answer is the page again.
    download = server.routes["/download"]

    def never(h, seen):
        seen.query.pop("confirm", None)
        return download(h, seen)

    server.routes["/download"] = never
    with pytest.raises(DownloadError, match=r"kept answering .* with HTML pages \(5 in a row"):
        fetch(audio_url(server.url()), tmp_path / "a", drive=True, **FAST)
    assert list(tmp_path.iterdir()) == []


def test_without_drive_mode_a_confirmation_page_is_an_error(server, tmp_path, payload):
    drive_token_flow(server, FILE_ID, _archive(payload))
    with pytest.raises(DownloadError, match=r"HTML page \('Google Drive - Virus scan warning'\)"):
        fetch(audio_url(server.url()), tmp_path / "a", **FAST)
