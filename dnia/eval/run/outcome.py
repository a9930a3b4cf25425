"""What a run did: per mode (:class:`ModeOutcome`) and in all (:class:`RunOutcome`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class ModeOutcome:
    """What a run did for one mode.

    ``items`` = ``scored`` (prompts sent to the scorer) + ``reused`` (log-probabilities
    copied from a row of the same scorer and prompt) + ``cached`` (rows served as they
    were).  ``stale`` counts the items, scored or reused, whose earlier rows were
    ignored because an input changed (label, rho*, prompt, reasoning, paraphrase);
    ``stale_reused`` those of them that were reused.
    """

    mode: str
    items: int = 0
    scored: int = 0
    cached: int = 0
    reused: int = 0
    stale: int = 0
    stale_reused: int = 0
    seconds: float = 0.0
    reasoning_sources: dict[str, int] = field(default_factory=dict)
    attack_fallbacks: int = 0


@dataclass
class RunOutcome:
    """What :func:`run_eval` did: where the results are, and per mode."""

    results_path: Path
    scorer_identity: dict[str, Any]
    modes: list[ModeOutcome]
    clips: int

    @property
    def scored(self) -> int:
        """Prompts sent to the scorer in this run."""
        return sum(m.scored for m in self.modes)
