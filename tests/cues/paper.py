"""The paper's example transcripts and cue blocks, read out of its .tex at test time.

These transcripts are DNIA release rows: they are never pasted into the
repository.  ``../shared/paper/beyond_text.tex`` holds them inside
``lstlisting`` blocks: a transcript is a line in double quotes, and the cue
block that follows it is the run of lines starting ``Large loudness``,
``Large pitch`` and ``Duration:``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from tests.synth import REPO

PAPER_TEX = REPO.parent / "shared" / "paper" / "beyond_text.tex"

_PREFIXES = ("Large loudness", "Large pitch", "Duration:")
_DURATION = re.compile(
    r'^Duration: "(?P<text>.*)" => \[(?P<start>\d+\.\d{3}), (?P<end>\d+\.\d{3})\] '
    r"\((?P<dur>\d+\.\d{2}) seconds\)(?P<tail>.*)$"
)
_AT = re.compile(
    r"^Large (?P<kind>loudness|pitch) (?P<word>\w+): (?:at time = (?P<t>[\d.]+) second|No Change)$"
)


@dataclass
class PaperExample:
    """A transcript and the cue block the paper prints for it."""

    transcript: str
    block: str  # the block's lines joined by "\n", exactly as in the .tex
    line: int  # 1-based line of the block's first line in the .tex

    @property
    def lines(self) -> list[str]:
        return self.block.split("\n")

    def durations(self) -> list[dict]:
        out = []
        for line in self.lines:
            m = _DURATION.match(line)
            if m:
                out.append(
                    {
                        "text": m["text"],
                        "start": float(m["start"]),
                        "end": float(m["end"]),
                        "duration_s": float(m["dur"]),
                        "tail": m["tail"],
                    }
                )
        return out

    def cue(self, kind: str) -> tuple[str, float | None]:
        """(word after 'Large <kind>', time or None for No Change)."""
        for line in self.lines:
            m = _AT.match(line)
            if m and m["kind"] == kind:
                return m["word"], (float(m["t"]) if m["t"] else None)
        raise LookupError(kind)


def examples(path: Path = PAPER_TEX) -> list[PaperExample]:
    """Every (transcript, cue block) pair of the paper, in order."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out: list[PaperExample] = []
    transcript: str | None = None
    i = 0
    while i < len(lines):
        s = lines[i].strip()
        if len(s) > 2 and s.startswith('"') and s.endswith('"'):
            transcript = s[1:-1]
        if s.startswith(_PREFIXES) and transcript is not None:
            j = i
            while j < len(lines) and lines[j].strip().startswith(_PREFIXES):
                j += 1
            out.append(
                PaperExample(transcript, "\n".join(x.strip() for x in lines[i:j]), line=i + 1)
            )
            transcript = None
            i = j
            continue
        i += 1
    return out
