"""Download the DNIA release over HTTP: verified, resumable, never half-written.

The release is two files (``../shared/dnia/README.md`` of the project):

* the annotation CSV, pinned to one commit of the GitHub repository
  ``beyond-text/DNIA-dataset`` (:data:`ANNOTATION_COMMIT`, file
  :data:`ANNOTATION_PATH`) and checked against :data:`ANNOTATION_SHA256`;
* one audio archive on Google Drive (file id :data:`AUDIO_DRIVE_ID`) whose
  sha256 nobody has published: the first download records it in the root's
  ``download.json`` (:data:`RECORD_NAME`) and every later download is
  checked against that record.

:func:`fetch` (:mod:`dnia.download.transfer`) is the transfer itself: it streams with a progress bar (on a
terminal), hashes while streaming, keeps the bytes received so far in
``<dest>.partial`` and resumes from there with an HTTP ``Range`` request
(checking the ``206`` answer's ``Content-Range``; a server that ignores the
range and answers ``200`` restarts the file cleanly), retries dropped
connections and 5xx answers, and renames the partial file onto ``dest`` only
once it is complete and its checksum matches.  ``<dest>.partial.json``
remembers the size and validators (``ETag``, ``Last-Modified``) of the file
the partial belongs to: a later run sends them as ``If-Range`` and starts
over, rather than splice two versions, when the size differs.  An HTML page where a file was
expected is an error and is never saved.  With ``drive=True`` it follows
Google Drive's large-file flow: ``/uc?export=download&id=...`` answers with a
"virus scan warning" page, either a link carrying a ``confirm`` token (older
pages, with a ``download_warning_*`` cookie) or a form ``download-form``
whose hidden inputs (``id``, ``export``, ``confirm``, ``uuid``) go to
``drive.usercontent.google.com/download``; the next request is built from
that page, as gdown does.

:func:`download_release` (:mod:`dnia.download.release`) puts the pieces together for ``dnia download``.
Base URLs default to the real hosts and can be pointed elsewhere (a mirror,
or a test server on 127.0.0.1) with ``github_base``/``drive_base`` or the
environment variables :data:`ENV_GITHUB_BASE` and :data:`ENV_DRIVE_BASE`.
"""

from __future__ import annotations

from dnia.download.errors import ChecksumError, DownloadError
from dnia.download.pages import drive_confirmation_url, page_title
from dnia.download.release import DownloadResult, download_release, read_record, write_record
from dnia.download.settings import (
    ANNOTATION_COMMIT,
    ANNOTATION_PATH,
    ANNOTATION_REPO,
    ANNOTATION_SHA256,
    ARCHIVE_NAME,
    AUDIO_ARCHIVE_SHA256,
    AUDIO_DRIVE_ID,
    CHUNK_BYTES,
    DEFAULT_BACKOFF_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT,
    DRIVE_BASE,
    ENV_DRIVE_BASE,
    ENV_GITHUB_BASE,
    GITHUB_RAW_BASE,
    MAX_DRIVE_HOPS,
    MAX_PAGE_BYTES,
    PARTIAL_SUFFIX,
    RECORD_NAME,
    STAGING_DIR,
    USER_AGENT,
    annotation_url,
    audio_url,
    default_target,
)
from dnia.download.transfer import Fetched, ensure_writable, fetch, make_session

__all__ = [
    "ANNOTATION_COMMIT",
    "ANNOTATION_PATH",
    "ANNOTATION_REPO",
    "ANNOTATION_SHA256",
    "ARCHIVE_NAME",
    "AUDIO_ARCHIVE_SHA256",
    "AUDIO_DRIVE_ID",
    "CHUNK_BYTES",
    "DEFAULT_BACKOFF_S",
    "DEFAULT_RETRIES",
    "DEFAULT_TIMEOUT",
    "DRIVE_BASE",
    "ENV_DRIVE_BASE",
    "ENV_GITHUB_BASE",
    "GITHUB_RAW_BASE",
    "MAX_DRIVE_HOPS",
    "MAX_PAGE_BYTES",
    "PARTIAL_SUFFIX",
    "RECORD_NAME",
    "STAGING_DIR",
    "USER_AGENT",
    "ChecksumError",
    "DownloadError",
    "DownloadResult",
    "Fetched",
    "annotation_url",
    "audio_url",
    "default_target",
    "download_release",
    "drive_confirmation_url",
    "ensure_writable",
    "fetch",
    "make_session",
    "page_title",
    "read_record",
    "write_record",
]
