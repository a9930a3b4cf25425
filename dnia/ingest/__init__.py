"""Lay out a DNIA root from an archive or a folder, safely.

``ingest(SOURCE, ROOT)`` takes a zip, a tar (any compression :mod:`tarfile`
reads: gzip, bzip2, xz) or a folder, finds ``annotation.csv`` and the clips
wherever they lie in it (a top-level folder, ``DNIA/audio/``, audio beside
the CSV, clips split over several folders), and writes a root
(docs/architecture.md)::

    ROOT/annotation.csv
    ROOT/audio/<clip>.wav

Every entry is checked before anything is written, and the whole source is
refused, naming the entry, for: an absolute path, a ``..`` component, a NUL
byte, a symbolic or hard link (archives), a device file, a FIFO or socket, an
encrypted zip entry, a name that appears twice, or differs from another only
in case (they would collide on macOS and Windows), or is both a file and a
folder.  Zip bombs are refused from the sizes the archive declares: more
than :data:`DEFAULT_MAX_ENTRIES` entries, more than ``max_bytes`` (default
:data:`DEFAULT_MAX_BYTES`) in all, or a compression ratio above
``max_ratio`` (default :data:`DEFAULT_MAX_RATIO`, for an entry or the whole
archive once it holds more than :data:`RATIO_FLOOR_BYTES`); bytes are also
counted while extracting, and an entry yielding more than it declared stops
the run.

A folder is held to the same rules: a device file, FIFO or socket is refused,
and so is every symbolic link by default, naming the link.  With
``follow_links`` (``--follow-links``) a link whose target lies inside the
folder is followed: a file's bytes are copied (the root holds a regular file,
never a link), a folder is walked once (a link back to a folder already
walked, a loop, is not walked again).  A link whose target lies outside the
folder is always refused, naming the link and its target, and so is a broken
link or a loop of links.  Each file is opened without following a link and
must still be the file checked (device and inode), else the run stops.  (The
SOURCE argument itself, and ``annotation=``, may be links: the user named
them.)

Modes are never widened: a copied file gets ``0o666 & ~umask`` narrowed to
the mode of its source (the file in a folder, the link's target, the archive
itself for its entries, the ``annotation=`` file), so a 0600 source gives a
0600 (or narrower) copy.  The root folder and ``audio/`` get ``0o777 &
~umask``, as ``mkdir`` gives.

Only ``annotation.csv`` and audio files (``.wav .flac .ogg .aiff .aif``) are
laid out; other entries (a README, ``__MACOSX/``, hidden files) are checked
and left out.  Audio goes flat into ``audio/`` under its own name; two clips
of the same name in different folders are an error.  An archive without
``annotation.csv`` needs ``annotation=`` (the release's audio archive holds
only audio; ``dnia download`` fetches the annotation from GitHub).

Nothing is left half-written: the root is assembled in a temporary folder
(``.dnia-ingest-*``) beside a new ROOT, renamed onto it at the end; for an
existing ROOT (``force``) the temporary folder is inside it and
``annotation.csv`` then ``audio/`` are swapped in by renames, the old ones
removed after, together with a ``data_manifest.csv`` that described them.
"""

from __future__ import annotations

from dnia.ingest.entry import (
    DEFAULT_MAX_BYTES,
    DEFAULT_MAX_ENTRIES,
    DEFAULT_MAX_RATIO,
    RATIO_FLOOR_BYTES,
    TMP_PREFIX,
    Entry,
    IngestError,
)
from dnia.ingest.finish import finish_root
from dnia.ingest.lay_out import IngestResult, ingest
from dnia.ingest.marker import MARKER_COMMAND, laid_out_by_dnia

__all__ = [
    "DEFAULT_MAX_BYTES",
    "DEFAULT_MAX_ENTRIES",
    "DEFAULT_MAX_RATIO",
    "MARKER_COMMAND",
    "RATIO_FLOOR_BYTES",
    "TMP_PREFIX",
    "Entry",
    "IngestError",
    "IngestResult",
    "finish_root",
    "ingest",
    "laid_out_by_dnia",
]
