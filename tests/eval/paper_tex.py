"""Read the paper's prompt boxes and examples out of ``../shared/paper/beyond_text.tex``.

The paper's example transcripts are DNIA release rows, so the tests read them
from the .tex at test time instead of keeping copies in the repository.
"""

from __future__ import annotations

import re

import pytest

from tests.synth import REPO

TEX = REPO.parent / "shared" / "paper" / "beyond_text.tex"


def tex_text() -> str:
    """The paper's LaTeX source, or skip the test."""
    if not TEX.is_file():
        pytest.skip(f"the paper's source is not at {TEX} (a fresh clone has none)")
    return TEX.read_text(encoding="utf-8")


def _unlatex(text: str) -> str:
    text = text.strip().replace(r"\{\}", "\x00").replace(r"\#", "#").replace(r"\quad", "")
    while True:  # \textit{...} around any run without braces, innermost first
        new = re.sub(r"\\textit\{([^{}]*)\}", r"\1", text)
        if new == text:
            break
        text = new
    text = text.replace("``", '"').replace("''", '"').replace("\x00", "{}")
    text = re.sub(r"\s*\$\\Rightarrow\$\s*", " => ", text)
    return " ".join(text.split())


def box_to_text(latex: str) -> str:
    """A promptbox as text: one line per paragraph, an empty line per ``\\vspace``."""
    lines: list[str] = []
    for para in re.split(r"\n\s*\n", latex.strip()):
        para = para.strip()
        if not para:
            continue
        parts = re.split(r"\\vspace\{[^}]*\}", para)
        for i, part in enumerate(parts):
            if part.strip():
                lines.append(_unlatex(part))
            if i < len(parts) - 1:
                lines.append("")
    while lines and lines[-1] == "":
        lines.pop()
    return "\n".join(lines)


def tcolorbox_after(marker: str, start_at: str) -> str:
    """The raw LaTeX of the first tcolorbox after ``marker`` (itself after ``start_at``)."""
    tex = tex_text()
    pos = tex.find(marker, tex.find(start_at))
    b = tex.find(r"\begin{tcolorbox}", pos)
    b = tex.find("\n", b) + 1
    return tex[b : tex.find(r"\end{tcolorbox}", b)]


def promptbox_before(caption: str) -> str:
    """The text of the promptbox that the prompt with ``caption`` holds."""
    tex = tex_text()
    at = tex.find(caption)
    assert at > 0, f"caption {caption!r} not found in {TEX}"
    start = tex.rfind(r"\begin{promptbox}", 0, at)
    end = tex.find(r"\end{promptbox}", start)
    body = tex[start:end]
    return box_to_text(body[body.index("\n") + 1 :])  # drop the \begin{promptbox}[...] line


def listings_after(marker: str, count: int, start_at: str | None = None) -> list[str]:
    """The contents of the ``count`` lstlisting blocks that follow ``marker``."""
    tex = tex_text()
    at = tex.find(start_at) if start_at else 0
    pos = tex.find(marker, at)
    assert pos >= 0, f"{marker!r} not found in {TEX}"
    out = []
    begin = r"\begin{lstlisting}"
    for _ in range(count):
        b = tex.find(begin, pos) + len(begin)
        if tex.startswith("[", b):  # options, possibly over several lines
            b = tex.find("]", b) + 1
        b = tex.find("\n", b) + 1
        e = tex.find(r"\end{lstlisting}", b)
        out.append(tex[b:e].strip("\n"))
        pos = e
    return out
