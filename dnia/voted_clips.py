"""Keep what the votes were cast on: no silent change of a voted clip's choices or shown text.

``dnia options`` and ``dnia transcribe --fill`` write a clip's choices and
transcription into the annotation (:func:`dnia.ingest.recordings.fill_annotation`).
Where listeners already voted on the clip (the root's own votes:
``ROOT/votes/votes.sqlite``, else ``ROOT/votes/votes.csv``), a change of its
choices, or of its transcription where the votes were cast with it shown
(their ``transcript_sha256``), would change what the votes mean.
:func:`check_voted_clips` refuses such a change, naming the clips, unless
the command was given ``--discard-votes``: then those votes are set aside in
the database (they stay, with the reason, and no longer count; a votes CSV
cannot be changed, and its votes on the old texts are left out by the
loader because their hash no longer matches).

Where the new texts are not known before a model runs (``dnia options
--force`` generates every clip's options again; ``dnia transcribe --fill``
transcribes the clips it has no current transcript of),
:func:`check_regenerated` refuses before any model loads and before any
file is written: the voted clips whose annotation text the run would
re-write are named, unless ``--discard-votes``.

Only the root's own votes are seen: ``options`` and ``transcribe`` take no
``--db``, so votes a study keeps in another database (``annotate serve
--db postgresql://...``) are not checked here; export them to
``ROOT/votes/votes.csv`` (``dnia annotate export --db URL --out
ROOT/votes/votes.csv``) to have them checked.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from dnia.errors import DniaError, few
from dnia.labels import VoteRecord, choices_sha256, read_vote_records
from dnia.vote_files import DB_NAME, read_db_records, root_votes_file


class VotesWouldChange(DniaError):
    """A fill would change what listeners voted on (exit 2; ``--discard-votes`` allows it)."""


#: Sets aside the votes cast on some clips of a root: ``(root, clips, reason)`` -> the
#: number of votes set aside.  The vote store's is
#: :func:`dnia.annotate.set_aside.set_aside_votes`; a command given ``--discard-votes``
#: passes it down, so nothing below the study imports the store.
SetAside = Callable[[Path, Sequence[str], str], int]


def root_vote_records(root: str | Path) -> list[VoteRecord]:
    """Every vote of the root's own votes file (none where it has none), read-only."""
    path = root_votes_file(root)
    if path is None:
        return []
    return read_db_records(path) if path.name == DB_NAME else read_vote_records(path)


def changed_voted_clips(
    records: Iterable[Any],
    values: Mapping[str, Mapping[str, Any]],
    votes: Iterable[VoteRecord],
) -> dict[str, str]:
    """Voted clips whose meaning ``values`` would change: clip id -> ``choices`` or ``transcription``."""
    current = {rec.clip_id: rec for rec in records}
    counted = [v for v in votes if not v.discarded]
    voted = {v.clip_id for v in counted}
    shown = {v.clip_id for v in counted if v.transcript_sha256 is not None}
    out: dict[str, str] = {}
    for clip, vals in values.items():
        rec = current.get(clip)
        if rec is None or clip not in voted:
            continue
        if "choices" in vals and tuple(vals["choices"]) != tuple(rec.choices):
            old = tuple(rec.choices)
            if len(old) != 5 or choices_sha256(list(vals["choices"])) != choices_sha256(old):
                out[clip] = "choices"
                continue
        new_text = " ".join(str(vals.get("transcription", rec.transcription)).split())
        if clip in shown and new_text != rec.transcription:
            out[clip] = "transcription"
    return out


def check_voted_clips(
    root: str | Path,
    records: Iterable[Any],
    values: Mapping[str, Mapping[str, Any]],
    *,
    discard_votes: SetAside | None,
) -> int:
    """Refuse (or with ``discard_votes`` set aside the votes of) a change of voted clips.

    ``discard_votes`` is what sets the votes aside (:data:`SetAside`); ``None``
    refuses.  Returns the number of votes set aside.

    Raises
    ------
    VotesWouldChange
        Naming the clips and what would change, before anything is written.
    """
    changed = changed_voted_clips(records, values, root_vote_records(root))
    if not changed:
        return 0
    clips = sorted(changed)
    what = sorted(set(changed.values()))
    if discard_votes is None:
        raise VotesWouldChange(
            f"{Path(root)}: {len(clips)} clips that listeners voted on would get new "
            f"{' and '.join(what)} ({few(clips)}); their votes would then mean something else. "
            "Nothing written; pass --discard-votes to set those votes aside and write them"
        )
    return discard_votes(
        Path(root), clips, f"the clip's {' and '.join(what)} changed (--discard-votes)"
    )


def check_regenerated(
    root: str | Path,
    clips: Iterable[str],
    what: str,
    *,
    discard_votes: bool,
    shown_only: bool = False,
) -> None:
    """Refuse, before a model runs, a run that would write new ``what`` into voted clips.

    Parameters
    ----------
    root:
        The root whose own votes are read (module docstring).
    clips:
        The clips whose ``what`` (``choices`` or ``transcription``) the run
        would write anew in the annotation, its texts not known yet.
    shown_only:
        Count only votes cast with the transcription shown (their
        ``transcript_sha256``): what a new transcription changes.

    Raises
    ------
    VotesWouldChange
        Naming the voted clips, unless ``discard_votes`` (nothing has run).
    """
    wanted = set(clips)
    if discard_votes or not wanted:
        return
    counted = [v for v in root_vote_records(root) if not v.discarded and v.clip_id in wanted]
    voted = sorted(
        {v.clip_id for v in counted if not shown_only or v.transcript_sha256 is not None}
    )
    if voted:
        raise VotesWouldChange(
            f"{Path(root)}: this run would write new {what} into {len(voted)} clips that "
            f"listeners voted on ({few(voted)}); their votes would then mean something else. "
            "Nothing run or written; pass --discard-votes to set those votes aside"
        )
