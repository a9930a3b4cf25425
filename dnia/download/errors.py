"""The errors of a download: a failed transfer (exit 2) and a checksum mismatch (exit 1)."""

from __future__ import annotations

from dnia.errors import EXIT_FINDINGS, DniaError


class DownloadError(DniaError):
    """A transfer failed: no network, an HTTP error, an HTML page, a full disk (exit 2)."""


class ChecksumError(DownloadError):
    """A downloaded file's sha256 is not the expected one; the file was removed (exit 1)."""

    exit_code = EXIT_FINDINGS
