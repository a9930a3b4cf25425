"""``dnia eval --shard I/N``: which clips the I-th of N jobs scores, and where it writes.

The clips selected (``--limit`` and ``--limit-total`` select first, as
lm-eval's ``--limit`` takes the first clips of each task before anything
else) are sorted by clip id (Python's order of ``str``: by code point) and
dealt round-robin: the clip at position ``p`` (0-based) of that order goes
to shard ``p mod N + 1`` (:func:`deal`).  That depends on the selected clip
ids alone, never on the machine, the annotation's row order or a hash seed,
so every job of an array agrees on it; the ``N`` shards are disjoint, hold
every clip together, and their sizes differ by at most one.  So
``--limit 2 --shard 1/2`` scores half of the 2+2 clips ``--limit 2`` keeps.

Each shard writes its own files, so no two jobs ever append to one file (an
flock may not hold across the hosts of an NFS or Lustre mount):

* its results, ``DIR/results/<scorer>.shard-I-of-N.jsonl``, under its own lock
  (two runs of the same shard into one folder still refuse each other, as two
  unsharded runs do);
* its run record, ``DIR/results/current.shard-I-of-N.json``
  (:mod:`dnia.eval.run.current`), which also keeps the whole selection (the
  clip ids before sharding, in annotation order), so ``dnia eval report DIR``
  can put the shards' clips back in the unsharded run's order and name a
  missing shard;
* its generations (reasonings, LLM paraphrases) in the shared cache,
  ``<generator>.shard-I-of-N.jsonl`` (:mod:`dnia.eval.gencache`); every job reads
  the files of the other shards too (a torn last line of a writer still at work
  is left out), so nothing is generated twice.

A rows lookup goes by item hash across every results file of the scorer
(:func:`scorer_files`), so an unsharded run after the shards serves their rows.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from dnia.errors import DniaError

T = TypeVar("T")

#: The help of ``--shard`` (``dnia eval`` and ``dnia eval grid``).
SHARD_HELP = (
    "Score only the I-th of N disjoint parts of the clips (1 <= I <= N): the clips selected, "
    "sorted by clip id and dealt round-robin (the p-th, from 0, to shard p mod N + 1), so "
    "every job of a SLURM array agrees whatever the machine.  --limit/--limit-total select "
    "first, then the shard is taken of those clips.  Each shard "
    "writes results/<scorer>.shard-I-of-N.jsonl and its own run record, so the N jobs can run "
    "at once into one DIR; a shard writes no report (it prints its own summary): run "
    "'dnia eval report DIR' once every shard is done."
)

_SPEC = re.compile(r"\s*(\d+)\s*/\s*(\d+)\s*")
_FILE = re.compile(r"\.shard-(\d+)-of-(\d+)$")


@dataclass(frozen=True, order=True)
class Shard:
    """The ``index``-th (1-based) of ``count`` parts of the clips."""

    index: int
    count: int

    def __post_init__(self) -> None:
        ok = all(isinstance(x, int) and not isinstance(x, bool) for x in (self.index, self.count))
        if not ok or self.count < 1 or not 1 <= self.index <= self.count:
            raise DniaError(
                f"--shard {self.index}/{self.count}: expected I/N with 1 <= I <= N, e.g. 1/4"
            )

    @property
    def name(self) -> str:
        """``shard-I-of-N``: the suffix of this shard's files."""
        return f"shard-{self.index}-of-{self.count}"

    @property
    def label(self) -> str:
        """``I/N``, as ``--shard`` takes it."""
        return f"{self.index}/{self.count}"


def parse_shard(value: str | Sequence[int] | Shard | None) -> Shard | None:
    """``"I/N"``, ``(I, N)`` or a :class:`Shard` as a :class:`Shard`; ``None`` stays ``None``.

    Raises
    ------
    DniaError
        For anything else, or I outside 1..N (one line naming the value).
    """
    if value is None or isinstance(value, Shard):
        return value
    if isinstance(value, str):
        m = _SPEC.fullmatch(value)
        if not m:
            raise DniaError(f"--shard {value!r}: expected I/N with 1 <= I <= N, e.g. 1/4")
        return Shard(int(m.group(1)), int(m.group(2)))
    try:
        index, count = value
    except (TypeError, ValueError):
        raise DniaError(f"shard {value!r}: expected (I, N) with 1 <= I <= N") from None
    return Shard(index, count)


def deal(clip_ids: Iterable[str], count: int) -> dict[str, int]:
    """``clip_id -> shard`` (1..``count``): the ids sorted and dealt round-robin."""
    return {c: p % count + 1 for p, c in enumerate(sorted(set(clip_ids)))}


def select_shard(records: Sequence[T], shard: Shard | None, clip_id: Any = None) -> list[T]:
    """The records of ``shard`` (all of them for ``None``), in their order (``clip_id``:
    a record's id, default its ``clip_id`` attribute).

    Raises
    ------
    DniaError
        When the shard holds no record (more shards than clips).
    """
    if shard is None:
        return list(records)
    key = clip_id or (lambda r: r.clip_id)
    dealt = deal((key(r) for r in records), shard.count)
    kept = [r for r in records if dealt[key(r)] == shard.index]
    if not kept:
        raise DniaError(
            f"--shard {shard.label}: the {len(dealt)} clips selected make at most "
            f"{len(dealt)} shards, so shard {shard.index} has none; use N <= {len(dealt)}"
        )
    return kept


def with_shard(path: Path, shard: Shard | None) -> Path:
    """``path`` with ``.shard-I-of-N`` before its suffix (``x.jsonl`` -> ``x.shard-1-of-2.jsonl``)."""
    if shard is None:
        return path
    return path.with_name(f"{path.stem}.{shard.name}{path.suffix}")


def shard_of_path(path: Path) -> Shard | None:
    """The shard a file of :func:`with_shard` belongs to (``None`` for an unsharded file)."""
    m = _FILE.search(path.stem)
    if not m:
        return None
    try:
        return Shard(int(m.group(1)), int(m.group(2)))
    except DniaError:
        return None


def scorer_files(path: Path) -> list[Path]:
    """Every file of the same log as ``path`` (unsharded or any shard), ``path`` first if it exists.

    ``path`` is an unsharded or a shard's file (``x.jsonl`` or ``x.shard-I-of-N.jsonl``); the
    others are ``x.jsonl`` and every ``x.shard-*-of-*.jsonl`` beside it, sorted by name.
    """
    base = _FILE.sub("", path.stem)
    folder = path.parent
    if not folder.is_dir():
        return []
    found = [folder / f"{base}{path.suffix}"]
    found += sorted(
        p
        for p in folder.glob(f"{glob_escape(base)}.shard-*-of-*{path.suffix}")
        if shard_of_path(p) is not None and _FILE.sub("", p.stem) == base
    )
    found = [p for p in found if p.is_file()]
    return sorted(found, key=lambda p: p != path)


def glob_escape(text: str) -> str:
    """``text`` with glob's special characters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", text)
