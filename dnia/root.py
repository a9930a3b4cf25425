"""A DNIA root on disk (docs/architecture.md) and where its pieces live.

::

    <root>/annotation.csv        the release's annotation, read only
    <root>/audio/<clip>.wav      the release's audio, read only unless --in-place
    <root>/data_manifest.csv     one row per clip: what the copy holds
    <root>/derived/*.parquet     what the toolkit computed, with provenance
    <root>/votes/votes.sqlite    the listening study's votes (dnia annotate), never derived
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dnia.errors import RootError
from dnia.outputs import written_by
from dnia.sources import Annotation, ClipRecord, parse_annotation

ANNOTATION = "annotation.csv"
AUDIO_DIR = "audio"
MANIFEST = "data_manifest.csv"
DERIVED_DIR = "derived"
#: The sidecar ``dnia download`` writes in a root: what was downloaded, from where, its sha256.
DOWNLOAD_RECORD = "download.json"

#: The marker fields by which ``dnia ingest --recordings`` says it wrote the annotation
#: itself (``ROOT/.dnia-output.json``: command ``ingest``, annotation ``recordings``).
RECORDINGS_MARKER: dict[str, str] = {"command": "ingest", "annotation": "recordings"}

#: The annotation column in which ``dnia ingest --recordings`` flags a clip whose
#: recording changed under fields a person filled (``dnia validate`` warns until it is cleared).
REVIEW_COLUMN = "review"

#: File extensions counted as audio when listing a root's audio folder.
AUDIO_EXTENSIONS: tuple[str, ...] = (".wav", ".flac", ".ogg", ".aiff", ".aif")


@dataclass(frozen=True)
class Root:
    """Paths of a DNIA root.  Construct with :func:`open_root` to have it checked."""

    path: Path

    @property
    def annotation_path(self) -> Path:
        return self.path / ANNOTATION

    @property
    def audio_dir(self) -> Path:
        return self.path / AUDIO_DIR

    @property
    def manifest_path(self) -> Path:
        return self.path / MANIFEST

    @property
    def derived_dir(self) -> Path:
        return self.path / DERIVED_DIR

    def derived(self, name: str) -> Path:
        """Path of derived table ``name`` (``words`` -> ``derived/words.parquet``)."""
        return self.derived_dir / f"{name}.parquet"

    def audio_path(self, record: ClipRecord | str) -> Path:
        """Where the audio of a clip (a record or an ``audio_name``) is expected."""
        name = record.audio_name if isinstance(record, ClipRecord) else record
        return self.audio_dir / name

    def audio_files(self) -> list[Path]:
        """Audio files present in ``audio/`` (hidden files skipped), sorted by name."""
        if not self.audio_dir.is_dir():
            return []
        return sorted(
            p
            for p in self.audio_dir.iterdir()
            if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in AUDIO_EXTENSIONS
        )

    @property
    def owns_annotation(self) -> bool:
        """Whether dnia wrote this root's annotation (``dnia ingest --recordings``).

        Such an annotation may hold clips without a transcription, choices,
        type or label yet, and ``transcribe --fill`` and ``options`` write
        into it; a release's annotation is read only and must be complete.
        """
        fields = {k: v for k, v in RECORDINGS_MARKER.items() if k != "command"}
        return written_by(self.path, RECORDINGS_MARKER["command"], **fields)

    def parse(self) -> Annotation:
        """Parse the annotation, collecting problems (see :func:`dnia.sources.parse_annotation`).

        On a root dnia owns the annotation of (:attr:`owns_annotation`), clips
        not labelled yet are records with None and empty fields.
        """
        return parse_annotation(self.annotation_path, unlabelled=self.owns_annotation)

    def records(self) -> list[ClipRecord]:
        """The annotation's records, read strictly: what every command but ``validate`` uses.

        Raises
        ------
        AnnotationError
            On any malformed row, for an annotation without clips, and for a
            clip id two rows use (naming the id and both rows); see
            :meth:`dnia.sources.Annotation.strict_records`.
        """
        return self.parse().strict_records()


def open_root(path: str | Path) -> Root:
    """Check that ``path`` is a DNIA root and return it.

    Raises
    ------
    RootError
        When the folder does not exist, is not a folder, or has no readable
        ``annotation.csv``; the message says what was expected.
    """
    p = Path(path)
    if not p.exists():
        raise RootError(
            f"{p}: no such folder; expected a DNIA root holding {ANNOTATION} and {AUDIO_DIR}/"
        )
    if not p.is_dir():
        raise RootError(
            f"{p}: not a folder; expected a DNIA root holding {ANNOTATION} and {AUDIO_DIR}/"
        )
    ann = p / ANNOTATION
    if not ann.is_file():
        raise RootError(
            f"{p}: no {ANNOTATION}; expected a DNIA root holding {ANNOTATION} and {AUDIO_DIR}/ "
            "(run 'dnia ingest' on a downloaded archive to lay one out)"
        )
    try:
        with ann.open("rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise RootError(f"{ann}: cannot read ({exc.strerror or exc})") from None
    return Root(p)
