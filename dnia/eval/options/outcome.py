"""What one run of stage 1 gives: each clip's attempts, its options, and the run's counts.

:func:`dnia.eval.options.generate.generate_options` returns an :class:`OptionsOutcome`;
``dnia options --json`` prints its :meth:`OptionsOutcome.as_dict`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.eval.options.checks import OptionSet


@dataclass(frozen=True)
class Attempt:
    """One generation for a clip: its decoding, answer, and why it was refused (or ``None``).

    ``seconds`` is the generation's share of its batch's wall time, ``None``
    for an answer served from the cache.
    """

    temperature: float
    seed: int
    request_sha256: str
    output: str
    reason: str | None
    seconds: float | None


@dataclass(frozen=True)
class ClipOptions:
    """A clip's outcome: its options (``None`` when every attempt failed) and the attempts."""

    clip_id: str
    prompt_sha256: str
    attempts: tuple[Attempt, ...]
    options: OptionSet | None = None
    warnings: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return self.options is not None

    @property
    def reason(self) -> str | None:
        """Why the last attempt was refused; ``None`` for a clip that passed."""
        return None if self.ok else self.attempts[-1].reason


@dataclass
class OptionsOutcome:
    """What :func:`generate_options` did."""

    path: Path
    generator: str
    shape: str
    clips: list[ClipOptions]
    generated: int = 0
    cached: int = 0
    filled: list[str] = field(default_factory=list)
    kept_in_annotation: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[ClipOptions]:
        return [c for c in self.clips if not c.ok]

    @property
    def first_time(self) -> int:
        """Clips whose first (greedy) set passed the checks."""
        return sum(1 for c in self.clips if c.ok and len(c.attempts) == 1)

    def generation_seconds(self) -> list[float]:
        """Per generated answer (not cached), its share of its batch's wall time, in seconds."""
        return [a.seconds for c in self.clips for a in c.attempts if a.seconds is not None]

    def as_dict(self) -> dict[str, Any]:
        """The outcome as JSON-ready data (``dnia options --json``)."""
        clips = []
        for c in self.clips:
            clips.append(
                {
                    "clip_id": c.clip_id,
                    "ok": c.ok,
                    "reasoning": c.options.reasoning if c.options else None,
                    "choices": list(c.options.choices) if c.options else None,
                    "warnings": list(c.warnings),
                    "reason": c.reason,
                    "attempts": [
                        {
                            "temperature": a.temperature,
                            "seed": a.seed,
                            "reason": a.reason,
                            "seconds": a.seconds,
                            "output": a.output,
                        }
                        for a in c.attempts
                    ],
                }
            )
        return {
            "table": str(self.path),
            "generator": self.generator,
            "shape": self.shape,
            "clips": clips,
            "ok": len(self.clips) - len(self.failed),
            "failed": [c.clip_id for c in self.failed],
            "first_time": self.first_time,
            "generated": self.generated,
            "cached": self.cached,
            "filled": list(self.filled),
            "kept_in_annotation": list(self.kept_in_annotation),
            "removed": list(self.removed),
        }


__all__ = ["Attempt", "ClipOptions", "OptionsOutcome"]
