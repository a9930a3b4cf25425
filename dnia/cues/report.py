"""What ``dnia precompute-cues`` tells about a run: each clip's outcome and the summary."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from dnia.stages import ClipStatus

__all__ = ["ClipOutcome", "ClipStatus", "Outcomes", "PrecomputeReport"]


@dataclass
class ClipOutcome:
    """What happened to one clip in a run."""

    clip_id: str
    status: ClipStatus
    detail: str = ""


@dataclass
class PrecomputeReport:
    """The result of :func:`precompute`."""

    root: Path
    outcomes: list[ClipOutcome]
    notes: list[str]
    written: list[Path]
    #: Clips in the tables none of whose words the aligner timed (each has a warning in notes).
    unaligned: list[str] = field(default_factory=list)

    def by_status(self, status: ClipStatus) -> list[ClipOutcome]:
        return [o for o in self.outcomes if o.status == status]

    @property
    def failed(self) -> list[ClipOutcome]:
        return self.by_status("failed")

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0

    def summary(self) -> str:
        counts = {s: len(self.by_status(s)) for s in ("computed", "up-to-date", "kept")}
        n = sum(counts.values())
        return (
            f"{self.root / 'derived'}: {n} clips in the cue tables "
            f"({counts['computed']} computed, {counts['up-to-date']} up to date"
            + (f", {counts['kept']} kept without audio" if counts["kept"] else "")
            + f"); {len(self.by_status('no-audio'))} without audio; {len(self.failed)} failed"
            + (
                f"; {len(self.unaligned)} with no aligned word (see the warnings)"
                if self.unaligned
                else ""
            )
        )


class Outcomes(dict[str, ClipOutcome]):
    """The outcomes known so far, by clip id, each passed on as it is known."""

    def __init__(self, on_outcome: Callable[[ClipOutcome], None] | None) -> None:
        super().__init__()
        self.on_outcome = on_outcome

    def report(self, clip_id: str, status: ClipStatus, detail: str = "") -> None:
        outcome = ClipOutcome(clip_id, status, detail)
        self[clip_id] = outcome
        if self.on_outcome is not None:
            self.on_outcome(outcome)
