"""What a ``dnia transcribe`` run did, clip by clip, and the corpus figures of its table."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.stages import ClipStatus
from dnia.transcribe.wer import pooled_from_counts

__all__ = ["ClipOutcome", "ClipStatus", "TranscribeReport", "clip_line"]


@dataclass
class ClipOutcome:
    """What happened to one clip: its status, a one-line detail, and its row where it has one."""

    clip_id: str
    status: ClipStatus
    detail: str = ""
    #: The clip's row of the table (computed, up to date or kept), else None.
    row: dict[str, Any] | None = None
    #: Why a clip with a row has no WER (no transcription in the annotation, ...), else "".
    unscored: str = ""


def clip_line(outcome: ClipOutcome) -> str:
    """One line for a clip: ``LU_001: computed: WER 0.125 (3/24 words); 2 hesitations kept (um, uh)``.

    A clip without a row says its status and detail (``failed: ...``).
    """
    row = outcome.row
    if row is None:
        return f"{outcome.clip_id}: {outcome.status}: {outcome.detail}".rstrip(": ")
    if row["wer"] is None:
        wer = outcome.unscored or "not scored"
    else:
        wer = f"WER {row['wer']:.3f} ({row['edits']}/{row['reference_words']} words)"
    hes = row["hesitations"]
    kept = f"{len(hes)} hesitation{'s' if len(hes) != 1 else ''} kept" + (
        f" ({', '.join(hes)})" if hes else ""
    )
    extra = f"; {outcome.detail}" if outcome.detail else ""
    return f"{outcome.clip_id}: {outcome.status}: {wer}; {kept}{extra}"


@dataclass
class TranscribeReport:
    """The result of :func:`dnia.transcribe.transcribe_root`."""

    root: Path
    #: ``ROOT/derived/transcripts.parquet``.
    table: Path
    #: The cache key of the run (model, model_revision, initial_prompt, beam_size).
    request: dict[str, Any]
    outcomes: list[ClipOutcome]
    notes: list[str] = field(default_factory=list)
    #: Clips whose transcript ``--fill`` wrote into the annotation in this run.
    filled: list[str] = field(default_factory=list)

    def by_status(self, status: ClipStatus) -> list[ClipOutcome]:
        return [o for o in self.outcomes if o.status == status]

    @property
    def failed(self) -> list[ClipOutcome]:
        return self.by_status("failed")

    @property
    def exit_code(self) -> int:
        """0 when every clip with audio has its transcript, 1 when any failed."""
        return 1 if self.failed else 0

    @property
    def rows(self) -> list[dict[str, Any]]:
        """The table's rows, in the annotation's order."""
        return [o.row for o in self.outcomes if o.row is not None]

    @property
    def scored(self) -> list[dict[str, Any]]:
        """The rows with a WER (the annotation has a transcription for them)."""
        return [r for r in self.rows if r["reference_words"] is not None]

    @property
    def edits(self) -> int:
        return sum(r["edits"] for r in self.scored)

    @property
    def reference_words(self) -> int:
        return sum(r["reference_words"] for r in self.scored)

    @property
    def pooled_wer(self) -> float | None:
        """Sum of edits / sum of reference words over the scored rows; None without any."""
        scored = self.scored
        if not scored:
            return None
        return pooled_from_counts((r["edits"], r["reference_words"]) for r in scored)

    @property
    def hesitations_kept(self) -> int:
        """Hesitation tokens in all the table's transcripts."""
        return sum(len(r["hesitations"]) for r in self.rows)

    def summary(self) -> str:
        """The closing lines: the table's counts, the pooled WER and the hesitations kept."""
        n = {s: len(self.by_status(s)) for s in ("computed", "up-to-date", "kept", "no-audio")}
        lines = [
            f"{self.table}: {len(self.rows)} clips ({n['computed']} computed, "
            f"{n['up-to-date']} up to date"
            + (f", {n['kept']} kept without audio" if n["kept"] else "")
            + f"); {n['no-audio']} without audio; {len(self.failed)} failed"
            + (f"; {len(self.filled)} filled into the annotation" if self.filled else "")
        ]
        wer = self.pooled_wer
        if wer is None:
            lines.append("pooled WER: none (no clip was scored; each clip's line says why)")
        else:
            lines.append(
                f"pooled WER {wer:.3f} over {len(self.scored)} clips "
                f"({self.edits} edits / {self.reference_words} reference words; "
                "lowercase, no punctuation, hesitations removed)"
            )
        lines.append(f"hesitation tokens kept: {self.hesitations_kept}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """The report as JSON-ready data (``dnia transcribe --json``)."""
        return {
            "root": str(self.root),
            "table": str(self.table),
            "request": self.request,
            "pooled_wer": self.pooled_wer,
            "edits": self.edits,
            "reference_words": self.reference_words,
            "hesitations_kept": self.hesitations_kept,
            "clips": [_clip_dict(o) for o in self.outcomes],
            "filled": list(self.filled),
            "notes": list(self.notes),
            "exit_code": self.exit_code,
        }


def _clip_dict(o: ClipOutcome) -> dict[str, Any]:
    out: dict[str, Any] = {"clip_id": o.clip_id, "status": o.status, "detail": o.detail}
    if o.row is not None:
        out.update(
            {k: o.row[k] for k in ("text", "wer", "edits", "reference_words", "hesitations")}
        )
        if o.unscored:
            out["unscored"] = o.unscored
    return out


class Outcomes(dict[str, ClipOutcome]):
    """The outcomes known so far, by clip id, each passed on as it is known."""

    def __init__(self, on_outcome: Callable[[ClipOutcome], None] | None) -> None:
        super().__init__()
        self.on_outcome = on_outcome

    def report(
        self,
        clip_id: str,
        status: ClipStatus,
        detail: str = "",
        row: dict[str, Any] | None = None,
        unscored: str = "",
    ) -> None:
        outcome = ClipOutcome(clip_id, status, detail, row, unscored)
        self[clip_id] = outcome
        if self.on_outcome is not None:
            self.on_outcome(outcome)
