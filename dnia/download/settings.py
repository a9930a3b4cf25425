"""What the release is and where it is fetched from, where its pieces go in a root, transfer settings."""

from __future__ import annotations

import os
from pathlib import Path

from dnia import __version__
from dnia.paths import ENV_DATA_DIR, download_dir
from dnia.root import DOWNLOAD_RECORD

# --- what the release is --------------------------------------------------------------------

ANNOTATION_REPO = "beyond-text/DNIA-dataset"
ANNOTATION_COMMIT = "75869bc301b7341fe61b20843c7d08dff461aa8a"
ANNOTATION_PATH = "DNIA/annotation.csv"
ANNOTATION_SHA256 = "1fc5901b2666dbc05df1a0e44fdc3d20e44a3f46da6f0e8536965100026aeefc"

AUDIO_DRIVE_ID = "1s34hZIs_Pl6VYbfGHF0QAknF96dTO_zy"
#: The audio archive's sha256 where it is known; ``None`` means the first
#: download records it (in ``download.json``) and later downloads are checked
#: against that record.
AUDIO_ARCHIVE_SHA256: str | None = None

GITHUB_RAW_BASE = "https://raw.githubusercontent.com"
DRIVE_BASE = "https://drive.google.com"
ENV_GITHUB_BASE = "DNIA_GITHUB_BASE"
ENV_DRIVE_BASE = "DNIA_DRIVE_BASE"

# --- where things go in the target root ------------------------------------------------------

#: Folder inside the target root holding what is being downloaded.
STAGING_DIR = ".partial"
#: Suffix of a file being received; the bytes so far, resumed by the next run.
PARTIAL_SUFFIX = ".partial"
#: The sidecar in the root recording what was downloaded (:data:`dnia.root.DOWNLOAD_RECORD`).
RECORD_NAME = DOWNLOAD_RECORD
ARCHIVE_NAME = "audio-archive"

# --- transfer settings -----------------------------------------------------------------------

#: (connect, read) timeouts in seconds of every request.
DEFAULT_TIMEOUT = (15.0, 60.0)
DEFAULT_RETRIES = 4
DEFAULT_BACKOFF_S = 1.0
CHUNK_BYTES = 128 * 1024
#: The most confirmation pages followed before giving up on Google Drive.
MAX_DRIVE_HOPS = 4
#: The most bytes of an HTML page read to look for a confirmation or an error.
MAX_PAGE_BYTES = 2 * 1024 * 1024
USER_AGENT = f"dnia/{__version__} (+https://github.com/{ANNOTATION_REPO})"


def annotation_url(github_base: str | None = None) -> str:
    """The raw URL of the pinned annotation (``{base}/{repo}/{commit}/{path}``)."""
    base = (github_base or os.environ.get(ENV_GITHUB_BASE) or GITHUB_RAW_BASE).rstrip("/")
    return f"{base}/{ANNOTATION_REPO}/{ANNOTATION_COMMIT}/{ANNOTATION_PATH}"


def audio_url(drive_base: str | None = None, file_id: str = AUDIO_DRIVE_ID) -> str:
    """Google Drive's download URL of the audio archive (``{base}/uc?export=download&id=...``)."""
    base = (drive_base or os.environ.get(ENV_DRIVE_BASE) or DRIVE_BASE).rstrip("/")
    return f"{base}/uc?export=download&id={file_id}"


def default_target() -> Path:
    """Where ``dnia download`` puts the root: ``DNIA_DATA_DIR`` if set, else :func:`download_dir`."""
    env = os.environ.get(ENV_DATA_DIR)
    return Path(env) if env else download_dir()
