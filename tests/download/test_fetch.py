"""fetch(): streaming, Range resume, checksums, HTML detection and one-line errors,
against a real HTTP server on 127.0.0.1."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dnia.download import ChecksumError, DownloadError, fetch
from dnia.errors import EXIT_FINDINGS, EXIT_USAGE
from tests.download.server import Served, send_file, send_html, send_status, serve

FAST = dict(backoff=0.0, show_progress=False)


def _left(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_normal_download(server, tmp_path, payload, payload_sha):
    url = serve(server, "/f.bin", Served(payload))
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, **FAST)
    assert (tmp_path / "f.bin").read_bytes() == payload
    assert (got.sha256, got.bytes, got.resumed_from) == (payload_sha, len(payload), ())
    assert _left(tmp_path) == ["f.bin"]  # no partial, no probe file
    assert server.seen[0].headers.get("Accept-Encoding") == "identity"


def test_dropped_connection_resumes_to_the_right_bytes(server, tmp_path, payload, payload_sha):
    url = serve(server, "/f.bin", Served(payload, drops=1, drop_after=300_000))
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, retries=1, **FAST)
    assert (tmp_path / "f.bin").read_bytes() == payload
    ranges = server.ranges_asked("/f.bin")
    assert ranges[0] == "" and len(ranges) == 2
    start = int(ranges[1].removeprefix("bytes=").rstrip("-"))
    assert 0 < start <= 300_000 and got.resumed_from == (start,)
    assert server.seen[1].status == 206


def test_resumes_a_partial_file_left_by_an_earlier_run(server, tmp_path, payload, payload_sha):
    (tmp_path / "f.bin.partial").write_bytes(payload[:250_000])
    url = serve(server, "/f.bin", Served(payload))
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, **FAST)
    assert server.ranges_asked("/f.bin") == ["bytes=250000-"]
    assert (tmp_path / "f.bin").read_bytes() == payload and got.sha256 == payload_sha
    assert _left(tmp_path) == ["f.bin"]


def test_server_ignoring_range_restarts_cleanly(server, tmp_path, payload, payload_sha):
    (tmp_path / "f.bin.partial").write_bytes(b"stale bytes that must not survive")
    url = serve(server, "/f.bin", Served(payload, ranges=False))
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, **FAST)
    assert server.ranges_asked("/f.bin") == ["bytes=33-"] and server.seen[0].status == 200
    assert (tmp_path / "f.bin").read_bytes() == payload and got.resumed_from == ()


def test_wrong_content_range_discards_the_partial(server, tmp_path, payload, payload_sha):
    (tmp_path / "f.bin.partial").write_bytes(payload[:1000])
    served = Served(payload, range_shift=10)
    url = serve(server, "/f.bin", served)
    fetch(url, tmp_path / "f.bin", sha256=payload_sha, retries=1, **FAST)
    assert server.ranges_asked("/f.bin") == ["bytes=1000-", ""]
    assert (tmp_path / "f.bin").read_bytes() == payload


def test_a_partial_of_an_older_version_is_not_resumed(server, tmp_path, payload, payload_sha):
    # The first run saw version "v1" and stopped; the server now has "v2".
    old = Served(b"v1" * 200_000, etag='"v1"', drops=1, drop_after=150_000)
    url = serve(server, "/f.bin", old)
    with pytest.raises(DownloadError):
        fetch(url, tmp_path / "f.bin", retries=0, **FAST)
    assert (tmp_path / "f.bin.partial").stat().st_size > 0
    serve(server, "/f.bin", Served(payload, etag='"v2"'))
    fetch(url, tmp_path / "f.bin", sha256=payload_sha, **FAST)
    assert server.seen[-1].headers["If-Range"] == '"v1"' and server.seen[-1].status == 200
    assert (tmp_path / "f.bin").read_bytes() == payload
    assert _left(tmp_path) == ["f.bin"]


def test_a_partial_of_another_size_is_started_over(server, tmp_path, payload, payload_sha):
    url = serve(server, "/f.bin", Served(b"x" * 400_000, drops=1, drop_after=150_000))
    with pytest.raises(DownloadError):
        fetch(url, tmp_path / "f.bin", retries=0, **FAST)
    serve(server, "/f.bin", Served(payload))  # no validators: only the size tells
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, retries=1, **FAST)
    asked = server.ranges_asked("/f.bin")
    assert asked[-2].startswith("bytes=") and asked[-1] == ""  # tried, saw the size, restarted
    assert (tmp_path / "f.bin").read_bytes() == payload and got.resumed_from == ()


def test_a_complete_partial_is_finished_without_downloading(server, tmp_path, payload, payload_sha):
    (tmp_path / "f.bin.partial").write_bytes(payload)  # a run stopped before its rename
    url = serve(server, "/f.bin", Served(payload))
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, **FAST)
    assert server.seen[0].status == 416 and len(server.seen) == 1
    assert got.sha256 == payload_sha and (tmp_path / "f.bin").read_bytes() == payload


def test_progress_between_drops_resets_the_retry_count(server, tmp_path, payload, payload_sha):
    # Seven drops with retries=1: each one made progress, so the transfer completes.
    url = serve(server, "/f.bin", Served(payload, drops=7, drop_after=90_000))
    got = fetch(url, tmp_path / "f.bin", sha256=payload_sha, retries=1, **FAST)
    assert (tmp_path / "f.bin").read_bytes() == payload and len(got.resumed_from) >= 6


def test_drops_without_progress_give_up_and_keep_the_partial(server, tmp_path, payload):
    (tmp_path / "f.bin.partial").write_bytes(payload[:5000])
    url = serve(server, "/f.bin", Served(payload, drops=99, drop_after=0))
    with pytest.raises(DownloadError) as err:
        fetch(url, tmp_path / "f.bin", retries=2, **FAST)
    msg = str(err.value)
    assert "failed after 3 tries" in msg and "connection dropped" in msg
    assert "5000 bytes kept" in msg and "run again to resume" in msg
    assert "\n" not in msg and err.value.exit_code == EXIT_USAGE
    assert _left(tmp_path) == ["f.bin.partial"]


def test_wrong_checksum_removes_the_bad_file(server, tmp_path, payload):
    url = serve(server, "/f.bin", Served(payload))
    with pytest.raises(ChecksumError) as err:
        fetch(url, tmp_path / "f.bin", sha256="0" * 64, what="annotation.csv", **FAST)
    msg = str(err.value)
    assert msg.startswith("annotation.csv from http://127.0.0.1:") and "expected " + "0" * 64 in msg
    assert "bad file was removed" in msg and err.value.exit_code == EXIT_FINDINGS
    assert _left(tmp_path) == []


def test_html_page_instead_of_the_file_is_not_saved(server, tmp_path):
    page = "<!DOCTYPE html><html><head><title>Sign in - Example</title></head><body>x</body></html>"
    server.routes["/f.csv"] = lambda h, seen: send_html(h, seen, page)
    with pytest.raises(DownloadError) as err:
        fetch(server.url("/f.csv"), tmp_path / "f.csv", what="annotation.csv", **FAST)
    assert "got an HTML page ('Sign in - Example')" in str(err.value)
    assert "where annotation.csv was expected; nothing was saved" in str(err.value)
    assert _left(tmp_path) == []


def test_html_is_recognised_by_its_bytes_too(server, tmp_path):
    body = b"\n  <html><head><title>Moved</title></head></html>"
    url = serve(server, "/f.bin", Served(body, content_type="application/octet-stream"))
    with pytest.raises(DownloadError, match=r"HTML page \('Moved'\)"):
        fetch(url, tmp_path / "f.bin", **FAST)
    assert _left(tmp_path) == []


def test_404_fails_at_once(server, tmp_path):
    with pytest.raises(DownloadError) as err:
        fetch(server.url("/missing.csv"), tmp_path / "x.csv", what="annotation.csv", **FAST)
    assert str(err.value) == (
        f"HTTP 404 Not Found from {server.url('/missing.csv')}; expected annotation.csv"
    )
    assert len(server.seen) == 1 and _left(tmp_path) == []


def test_500_is_retried_then_reported(server, tmp_path):
    server.routes["/f.bin"] = lambda h, seen: send_status(h, seen, 500)
    with pytest.raises(DownloadError) as err:
        fetch(server.url("/f.bin"), tmp_path / "f.bin", retries=2, **FAST)
    assert "failed after 3 tries: HTTP 500 Internal Server Error" in str(err.value)
    assert len(server.seen) == 3 and _left(tmp_path) == []


def test_a_passing_500_is_survived(server, tmp_path, payload, payload_sha):
    served = Served(payload)
    answers = iter([500, 503])

    def flaky(h, seen):
        code = next(answers, None)
        return send_status(h, seen, code) if code else send_file(h, seen, served)

    server.routes["/f.bin"] = flaky
    fetch(server.url("/f.bin"), tmp_path / "f.bin", sha256=payload_sha, retries=2, **FAST)
    assert (tmp_path / "f.bin").read_bytes() == payload


def test_connection_refused(tmp_path, closed_port, monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    url = f"http://127.0.0.1:{closed_port}/f.bin"
    with pytest.raises(DownloadError) as err:
        fetch(url, tmp_path / "f.bin", retries=1, **FAST)
    assert f"cannot reach 127.0.0.1:{closed_port} (connection refused)" in str(err.value)
    assert "failed after 2 tries" in str(err.value) and _left(tmp_path) == []


def test_dns_failure(tmp_path):
    with pytest.raises(
        DownloadError, match=r"cannot reach dnia-test\.invalid \(DNS lookup failed\)"
    ):
        fetch("http://dnia-test.invalid/f.bin", tmp_path / "f.bin", retries=0, **FAST)


def test_declared_size_beyond_free_space(server, tmp_path, payload):
    url = serve(server, "/f.bin", Served(payload, declared_length=10**16))
    with pytest.raises(DownloadError, match=r"not enough free space in .*: 10000000000\.0 MB more"):
        fetch(url, tmp_path / "f.bin", retries=0, **FAST)
    assert not (tmp_path / "f.bin").exists()


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux)")
def test_disk_full_while_writing(server, tmp_path, payload):
    # /dev/full answers every write with ENOSPC, as a full disk does.
    (tmp_path / "f.bin.partial").symlink_to("/dev/full")
    url = serve(server, "/f.bin", Served(payload))
    with pytest.raises(DownloadError) as err:
        fetch(url, tmp_path / "f.bin", **FAST)
    assert str(err.value).startswith(
        f"no space left on the device writing {tmp_path}/f.bin.partial"
    )
    assert not (tmp_path / "f.bin").exists()


def test_target_under_a_file_is_not_writable(server, tmp_path, payload):
    (tmp_path / "file").write_text("x")
    url = serve(server, "/f.bin", Served(payload))
    with pytest.raises(
        DownloadError, match=r"file/sub: cannot create the folder \(Not a directory\)"
    ):
        fetch(url, tmp_path / "file" / "sub" / "f.bin", **FAST)
    assert server.seen == []  # checked before any request


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders anyway")
def test_read_only_target(server, tmp_path, payload):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    url = serve(server, "/f.bin", Served(payload))
    try:
        with pytest.raises(DownloadError, match=r"ro: not writable \(Permission denied\)"):
            fetch(url, ro / "f.bin", **FAST)
    finally:
        ro.chmod(0o755)
