"""NLTK's ``punkt_tab`` sentence splitter, which ``whisperx.align`` loads, made to work offline.

whisperx 3.8.6 (``whisperx/alignment.py``) loads
``tokenizers/punkt_tab/english.pickle`` through ``nltk.data.load``; NLTK 3.9+
answers that with a ``PunktTokenizer("english")``, which reads the four
parameter files of ``tokenizers/punkt_tab/english/`` from NLTK's data path.
When they are absent whisperx calls ``nltk.download("punkt_tab")``, which
cannot succeed offline, and ``align`` fails with a ``LookupError``.

whisperx uses the splitter only to group the aligned words of a segment
into sentences (``segments[i]``); the word times come from the CTC alignment
of the whole segment and do not depend on it.  So where ``punkt_tab`` is not
installed, :func:`ensure_punkt` writes an *untrained* Punkt parameter set (no
learned abbreviations, collocations or sentence starters: it splits after
``.``, ``?`` and ``!`` followed by white space) to
``<dnia cache>/nltk_data/tokenizers/punkt_tab/english/`` and appends that
folder to ``nltk.data.path``.  An installed ``punkt_tab`` is always
preferred.  Which one was used goes into the words table's provenance.
"""

from __future__ import annotations

from pathlib import Path

from dnia.fsutil import atomic_write_text
from dnia.paths import cache_dir

#: The files ``nltk.tokenize.punkt.load_punkt_params`` reads.
PUNKT_FILES: tuple[str, ...] = (
    "collocations.tab",
    "sent_starters.txt",
    "abbrev_types.txt",
    "ortho_context.tab",
)
INSTALLED = "nltk punkt_tab english (installed)"
UNTRAINED = "punkt with untrained parameters (nltk punkt_tab not installed)"


def fallback_root() -> Path:
    """The NLTK data folder dnia writes the untrained parameters to."""
    return cache_dir() / "nltk_data"


def ensure_punkt(language: str = "english") -> str:
    """Make ``PunktTokenizer(language)`` loadable without a download; say which data it uses.

    Returns
    -------
    str
        :data:`INSTALLED` when NLTK finds ``punkt_tab`` already, else
        :data:`UNTRAINED` (after writing the untrained parameter files).
    """
    import nltk  # deferred: nltk (whisperx's dependency)

    resource = f"tokenizers/punkt_tab/{language}/"
    try:
        found = Path(str(nltk.data.find(resource)))
    except LookupError:
        found = None
    root = fallback_root()
    if found is not None:
        return UNTRAINED if root in found.parents else INSTALLED
    folder = root / "tokenizers" / "punkt_tab" / language
    folder.mkdir(parents=True, exist_ok=True)
    for name in PUNKT_FILES:
        if not (folder / name).is_file():
            atomic_write_text(folder / name, "")
    if str(root) not in nltk.data.path:
        nltk.data.path.append(str(root))
    nltk.data.find(resource)  # raises LookupError if NLTK still cannot see it
    return UNTRAINED
