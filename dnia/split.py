"""Reproducible splits of a DNIA root (``dnia split``): ``ROOT/derived/splits.parquet``.

A clip's place depends only on the seed, the clip ids, the strata and the
ratios, never on the row order of the annotation or on a library's random
number generator: clips are ordered by ``sha256(f"{seed}:{clip_id}")``, so
the same inputs give the same split on any machine and any Python or numpy
version, and a cited seed reproduces the split.

Stratified: every stratum of ``n`` clips gives split ``s`` either
``floor(n * r_s)`` or ``ceil(n * r_s)`` clips, so each split's count per
stratum is within one clip of the ideal; the rounding of each stratum goes to
the splits furthest behind their overall ideal, which keeps the split sizes
close to the ratios too.  A stratum needs at least ``ceil(1 / min(ratios))``
clips so that every split gets one (10 for 0.8/0.1/0.1).  By default the
stratification is the finest the data allows (:data:`AUTO_STRATIFY`): LU/VU
crossed with the human label, else LU/VU alone, else none; the result says
which and why (:attr:`SplitResult.stratify_note`).  Stratification asked for
explicitly that the data cannot satisfy is an error naming the smallest
stratum.  K folds are the same with K equal ratios (splits ``fold_0`` ..).

Grouped (``group_by``): clips sharing a value of that annotation column
stay in one split.  The public release has no speaker ids; where a user's
copy has them, a speaker's clips in both train and test let a model learn the
voice rather than the task, and scores come out inflated.  Groups are placed
largest first, each where it brings the per-stratum counts closest to the
ideal; the proportions are then close, not exact.

The module is over 500 lines because a split is one algorithm, read in one
place: the spec and its checks, the strata, the allocation and the files it
writes share the same terms and error messages.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.fsutil import atomic_write_text
from dnia.root import open_root
from dnia.sources import ClipRecord
from dnia.store import make_provenance, write_table
from dnia.tables import table_from_rows
from dnia.vocabulary import LETTERS, UNCERTAINTY_TYPES

DEFAULT_RATIOS: tuple[float, ...] = (0.8, 0.1, 0.1)
DEFAULT_STRATIFY: tuple[str, ...] = ("uncertainty", "label")
#: What the default stratification tries, finest first: the first the data allows is used.
AUTO_STRATIFY: tuple[tuple[str, ...], ...] = (DEFAULT_STRATIFY, ("uncertainty",), ())
#: Split names by the number of ratios.
SPLIT_NAMES: dict[int, tuple[str, ...]] = {2: ("train", "test"), 3: ("train", "validation", "test")}
TABLE_NAME = "splits"
CSV_NAME = "splits.csv"
CSV_COLUMNS: tuple[str, ...] = ("clip_id", "split", "seed", "strategy")

#: Column names accepted for the two built-in stratification columns.
_ALIASES = {
    "uncertainty": "uncertainty",
    "type": "uncertainty",
    "label": "label",
    "answer": "label",
}
_EPS = 1e-9


@dataclass(frozen=True)
class SplitSpec:
    """How to split.

    Attributes
    ----------
    seed:
        Any integer; orders the clips (see the module docstring).
    ratios:
        Two (train, test) or three (train, validation, test) positive
        fractions summing to 1; ignored when ``folds`` is given.
    folds:
        K >= 2 for K folds ``fold_0`` .. ``fold_{K-1}`` instead of ratios.
    stratify:
        Columns whose combinations are kept in proportion: ``uncertainty``
        (LU/VU), ``label`` (the human answer A-E) or any further column of
        the annotation; empty for none.  ``None`` (the default): the finest
        of :data:`AUTO_STRATIFY` the data allows (:func:`resolve_spec`).
    group_by:
        An annotation column whose values must not straddle splits.
    """

    seed: int = 0
    ratios: tuple[float, ...] = DEFAULT_RATIOS
    folds: int | None = None
    stratify: tuple[str, ...] | None = None
    group_by: str | None = None

    def __post_init__(self) -> None:
        if self.folds is not None:
            if self.folds < 2:
                raise DniaError(f"--folds {self.folds}: expected at least 2 folds")
        else:
            if len(self.ratios) not in SPLIT_NAMES:
                raise DniaError(
                    f"ratios {_fmt(self.ratios)}: expected 2 (train,test) or 3 "
                    "(train,validation,test) ratios"
                )
            if any(not (math.isfinite(r) and r > 0) for r in self.ratios):
                raise DniaError(f"ratios {_fmt(self.ratios)}: expected positive fractions")
            if abs(sum(self.ratios) - 1.0) > 1e-6:
                raise DniaError(
                    f"ratios {_fmt(self.ratios)} sum to {sum(self.ratios):g}; expected 1"
                )
        if self.stratify is not None:
            object.__setattr__(self, "stratify", tuple(_column(c) for c in self.stratify))
            if len(set(self.stratify)) != len(self.stratify):
                raise DniaError(f"--stratify {','.join(self.stratify)}: a column appears twice")
        if self.group_by is not None:
            object.__setattr__(self, "group_by", _column(self.group_by))

    @property
    def names(self) -> tuple[str, ...]:
        """The split names, in order."""
        if self.folds is not None:
            return tuple(f"fold_{i}" for i in range(self.folds))
        return SPLIT_NAMES[len(self.ratios)]

    @property
    def fractions(self) -> tuple[float, ...]:
        """The fraction of clips each split should get."""
        if self.folds is not None:
            return tuple(1.0 / self.folds for _ in range(self.folds))
        return tuple(self.ratios)

    @property
    def strategy(self) -> str:
        """A compact description stored in every row, e.g. ``ratios=0.8,0.1,0.1;stratify=...``."""
        parts = [f"folds={self.folds}" if self.folds is not None else f"ratios={_fmt(self.ratios)}"]
        parts.append(
            "stratify=auto"
            if self.stratify is None
            else f"stratify={','.join(self.stratify) or 'none'}"
        )
        if self.group_by:
            parts.append(f"group_by={self.group_by}")
        return ";".join(parts)


def _fmt(ratios: Sequence[float]) -> str:
    return ",".join(f"{r:g}" for r in ratios)


def _column(name: str) -> str:
    key = name.strip().lower()
    if not key:
        raise DniaError("empty column name; expected uncertainty, label or an annotation column")
    return _ALIASES.get(key, key)


def parse_ratios(text: str) -> tuple[float, ...]:
    """``"0.8,0.1,0.1"`` -> ``(0.8, 0.1, 0.1)``; a clear error for anything else."""
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise DniaError(
            f"--ratios {text!r}: expected comma-separated fractions such as 0.8,0.1,0.1"
        ) from None


def parse_columns(text: str) -> tuple[str, ...]:
    """``"uncertainty,label"`` -> a tuple of column names; ``"none"`` or ``""`` -> ``()``."""
    if text.strip().lower() in ("", "none"):
        return ()
    return tuple(part.strip() for part in text.split(","))


def column_value(record: ClipRecord, column: str) -> str | None:
    """A record's value of ``uncertainty``, ``label`` (its letter) or a further column."""
    if column == "uncertainty":
        return record.uncertainty
    if column == "label":
        return record.answer
    return record.extra.get(column)


def _check_columns(records: Sequence[ClipRecord], spec: SplitSpec, file: str) -> None:
    wanted = list(spec.stratify or ()) + ([spec.group_by] if spec.group_by else [])
    available = sorted({k for r in records for k in r.extra})
    for col in wanted:
        if col in ("uncertainty", "label"):
            continue
        if not records or col not in records[0].extra:
            have = ", ".join(["uncertainty", "label", *available])
            raise DniaError(f"{file}: no column {col!r}; the columns to choose from are {have}")
        for r in records:
            if not (r.extra.get(col) or "").strip():
                raise DniaError(
                    f"{file} row {r.row} ({r.clip_id}) field {col!r}: empty; every clip needs "
                    f"a value to {'group' if col == spec.group_by else 'stratify'} by"
                )


def _umask_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _order_key(seed: int, *parts: str) -> bytes:
    return hashlib.sha256(":".join([str(seed), *parts]).encode("utf-8")).digest()


def _stratum_name(spec: SplitSpec, key: tuple[str, ...]) -> str:
    if not spec.stratify:
        return "all clips"
    return ", ".join(f"{c}={v}" for c, v in zip(spec.stratify, key))


def _min_per_stratum(spec: SplitSpec) -> int:
    """Clips a stratum needs so that every split gets one: ``ceil(1 / min(fractions))``."""
    return math.ceil(1.0 / min(spec.fractions) - _EPS)


def _how(spec: SplitSpec) -> str:
    return f"{spec.folds} folds" if spec.folds else f"ratios {_fmt(spec.ratios)}"


def _strata(
    records: Sequence[ClipRecord], spec: SplitSpec
) -> dict[tuple[str, ...], list[ClipRecord]]:
    strata: dict[tuple[str, ...], list[ClipRecord]] = defaultdict(list)
    for r in records:
        strata[tuple(column_value(r, c) or "" for c in spec.stratify or ())].append(r)
    return strata


def _too_small(records: Sequence[ClipRecord], spec: SplitSpec) -> str | None:
    """Why ``spec``'s strata cannot give every split a clip (naming the smallest), or ``None``."""
    need = _min_per_stratum(spec)
    small = sorted((len(m), k) for k, m in _strata(records, spec).items() if len(m) < need)
    if not small:
        return None
    n, key = small[0]
    others = len(small) - 1
    more = f" (and {others} more {'stratum' if others == 1 else 'strata'})" if others else ""
    return (
        f"stratum {_stratum_name(spec, key)} has {n} clip{'s' * (n != 1)}; "
        f"{_how(spec)} need at least {need} per stratum so that every split gets one{more}"
    )


def _by(columns: Sequence[str]) -> str:
    return ", ".join(columns) or "nothing"


def resolve_spec(
    records: Sequence[ClipRecord], spec: SplitSpec, file: str = "annotation.csv"
) -> tuple[SplitSpec, str]:
    """``spec`` with its stratification chosen, and a sentence saying which and why.

    An explicit ``stratify`` is kept.  ``None`` takes the first of
    :data:`AUTO_STRATIFY` whose every stratum has enough clips for every
    split (grouped splits, which place whole groups, take the finest); the
    sentence then names the stratum that ruled out the next finer one.

    Raises
    ------
    DniaError
        When even unstratified the clips are too few for the splits.
    """
    if spec.stratify is not None:
        return spec, f"stratified by {_by(spec.stratify)} (--stratify)"
    if spec.group_by is not None:
        return replace(spec, stratify=AUTO_STRATIFY[0]), f"stratified by {_by(AUTO_STRATIFY[0])}"
    finer: tuple[tuple[str, ...], str] | None = None
    for cols in AUTO_STRATIFY:
        candidate = replace(spec, stratify=cols)
        problem = _too_small(records, candidate)
        if problem is not None:
            finer = (cols, problem)
            continue
        if finer is None:
            return candidate, f"stratified by {_by(cols)}"
        return candidate, (
            f"stratified by {_by(cols)}, the finest the data allows "
            f"(not by {_by(finer[0])}: {finer[1]})"
        )
    n = len(records)
    raise DniaError(
        f"{file}: {n} clip{'s' * (n != 1)}; {_how(spec)} need at least "
        f"{_min_per_stratum(spec)} clips so that every split gets one, even unstratified; "
        "choose other ratios or fewer folds"
    )


def _allocate(strata: dict[tuple[str, ...], list[ClipRecord]], spec: SplitSpec) -> dict[str, str]:
    """Stratified assignment (no groups): clip id -> split name."""
    names, fr = spec.names, spec.fractions
    running_ideal = [0.0] * len(names)
    running = [0] * len(names)
    out: dict[str, str] = {}
    for key in sorted(strata):
        members = sorted(strata[key], key=lambda r: _order_key(spec.seed, r.clip_id))
        n = len(members)
        ideal = [n * f for f in fr]
        counts = [math.floor(x + _EPS) for x in ideal]
        for s in range(len(names)):
            running_ideal[s] += ideal[s]
        need = n - sum(counts)
        candidates = [s for s in range(len(names)) if ideal[s] - counts[s] > _EPS]
        stratum = _stratum_name(spec, key)
        candidates.sort(
            key=lambda s: (
                -(running_ideal[s] - running[s] - counts[s]),
                _order_key(spec.seed, stratum, names[s]),
            )
        )
        for s in candidates[:need]:
            counts[s] += 1
        pos = 0
        for s, c in enumerate(counts):
            running[s] += c
            for r in members[pos : pos + c]:
                out[r.clip_id] = names[s]
            pos += c
    return out


def _allocate_groups(
    strata_of: dict[str, tuple[str, ...]], groups: dict[str, list[ClipRecord]], spec: SplitSpec
) -> dict[str, str]:
    """Grouped assignment: every group to one split, greedily closest to the ideal counts."""
    names, fr = spec.names, spec.fractions
    total = sum(len(m) for m in groups.values())
    per_stratum = Counter(strata_of.values())
    ideal = [{k: n * f for k, n in per_stratum.items()} for f in fr]
    ideal_total = [total * f for f in fr]
    counts: list[Counter] = [Counter() for _ in names]
    sizes = [0] * len(names)
    order = sorted(groups, key=lambda g: (-len(groups[g]), _order_key(spec.seed, "group", g)))
    out: dict[str, str] = {}
    for g in order:
        vec = Counter(strata_of[r.clip_id] for r in groups[g])
        size = len(groups[g])

        def cost(s: int, vec: Counter = vec, size: int = size) -> float:
            c = 0.0
            for k, m in vec.items():
                have = counts[s][k] - ideal[s][k]
                c += (have + m) ** 2 - have**2
            have = sizes[s] - ideal_total[s]
            return c + (have + size) ** 2 - have**2

        best = min(range(len(names)), key=lambda s: (cost(s), s))
        counts[best].update(vec)
        sizes[best] += size
        for r in groups[g]:
            out[r.clip_id] = names[best]
    return out


def _validate(records: Sequence[ClipRecord], spec: SplitSpec, file: str) -> None:
    """Clips to split, unique clip ids, and the columns ``spec`` names present and filled."""
    if not records:
        raise DniaError(f"{file}: no clips to split")
    seen: dict[str, int] = {}
    for r in records:
        if r.clip_id in seen:
            raise DniaError(
                f"{file} row {r.row}: clip id {r.clip_id} already used in row {seen[r.clip_id]}; "
                "a split needs unique clip ids"
            )
        seen[r.clip_id] = r.row
    _check_columns(records, spec, file)


def assign_splits(records: Sequence[ClipRecord], spec: SplitSpec, file: str = "annotation.csv"):
    """The split name of every record, in record order.

    ``spec.stratify`` ``None`` is resolved first (:func:`resolve_spec`).

    Raises
    ------
    DniaError
        For a duplicate clip id, a missing or empty column, a stratum too
        small for the ratios (named), or groups too few or too large to fill
        every split.
    """
    _validate(records, spec, file)
    if spec.stratify is None:
        spec = resolve_spec(records, spec, file)[0]
    names = spec.names
    strata_of = {
        r.clip_id: tuple(column_value(r, c) or "" for c in spec.stratify or ()) for r in records
    }
    if spec.group_by is None:
        problem = _too_small(records, spec)
        if problem:
            raise DniaError(
                f"{file}: {problem}; stratify by fewer columns (--stratify, or leave it out for the "
                "finest the data allows), or choose other ratios or fewer folds"
            )
        assignment = _allocate(_strata(records, spec), spec)
    else:
        groups: dict[str, list[ClipRecord]] = defaultdict(list)
        for r in records:
            groups[r.extra[spec.group_by].strip()].append(r)
        if len(groups) < len(names):
            raise DniaError(
                f"{file}: column {spec.group_by!r} has {len(groups)} distinct values; "
                f"{len(names)} splits need at least {len(names)} groups"
            )
        assignment = _allocate_groups(strata_of, groups, spec)
        sizes = Counter(assignment.values())
        empty = [s for s in names if not sizes.get(s)]
        if empty:
            raise DniaError(
                f"{file}: grouping by {spec.group_by!r} leaves split {empty[0]!r} empty "
                f"({len(groups)} groups; the largest holds "
                f"{max(len(m) for m in groups.values())} clips); choose other ratios or fewer "
                "folds"
            )
    return [assignment[r.clip_id] for r in records]


# --------------------------------------------------------------------------- counts


def count_table(
    records: Sequence[ClipRecord], splits: Sequence[str], names: Sequence[str]
) -> dict[tuple[str, str], dict[str, int]]:
    """Counts per (LU/VU, label letter) and split, every combination present in ``records``."""
    table: dict[tuple[str, str], dict[str, int]] = {}
    for r, s in zip(records, splits):
        row = table.setdefault((r.uncertainty, r.answer), dict.fromkeys(names, 0))
        row[s] += 1
    # Clips of new recordings without a type or label yet sort after the others.
    order = {
        (u, a): (
            UNCERTAINTY_TYPES.index(u) if u else len(UNCERTAINTY_TYPES),
            LETTERS.index(a) if a else len(LETTERS),
        )
        for (u, a) in table
    }
    return dict(sorted(table.items(), key=lambda kv: order[kv[0]]))


def render_counts(
    records: Sequence[ClipRecord], splits: Sequence[str], names: Sequence[str]
) -> str:
    """The count table as text: one row per LU/VU x label, one column per split, and totals."""
    table = count_table(records, splits, names)
    width = max(8, *(len(n) for n in names))
    head = f"{'type':<5}{'label':<6}" + "".join(f"{n:>{width + 1}}" for n in names)
    lines = [head + f"{'total':>{width + 1}}"]
    totals = dict.fromkeys(names, 0)
    for (u, a), row in table.items():
        cells = "".join(f"{row[n]:>{width + 1}}" for n in names)
        lines.append(f"{u or '-':<5}{a or '-':<6}{cells}{sum(row.values()):>{width + 1}}")
        for n in names:
            totals[n] += row[n]
    cells = "".join(f"{totals[n]:>{width + 1}}" for n in names)
    lines.append(f"{'all':<11}{cells}{sum(totals.values()):>{width + 1}}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- a root


@dataclass
class SplitResult:
    """What :func:`split_root` wrote."""

    path: Path
    csv_path: Path
    records: list[ClipRecord]
    splits: list[str]
    spec: SplitSpec
    provenance: dict[str, Any] = field(default_factory=dict)
    #: Which stratification was used and why, e.g. "stratified by uncertainty, the finest ...".
    stratify_note: str = ""

    def render(self) -> str:
        return render_counts(self.records, self.splits, self.spec.names)


def render_csv(records: Sequence[ClipRecord], splits: Sequence[str], spec: SplitSpec) -> str:
    """The CSV twin of the splits table (LF line ends, :data:`CSV_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r, s in zip(records, splits):
        w.writerow([r.clip_id, s, spec.seed, spec.strategy])
    return buf.getvalue()


def split_root(path: str | Path, spec: SplitSpec | None = None) -> SplitResult:
    """Split the clips of a root's annotation; write ``derived/splits.parquet`` and ``.csv``.

    Reads only ``ROOT/annotation.csv`` (no audio).  Both files are written
    atomically and deterministically: the same annotation and spec give the
    same bytes.  The provenance (schema metadata ``dnia``) records the seed,
    ratios or folds, the strategy, the stratify and group columns (and
    ``stratify_chosen``: ``"auto"`` or ``"explicit"``, with
    ``stratify_note`` saying why), the split names, the counts and the
    annotation's sha256.

    Raises
    ------
    DniaError
        See :func:`assign_splits`; also for an unreadable root or annotation.
    """
    spec = spec or SplitSpec()
    root = open_root(path)
    records = root.records()
    file = str(root.annotation_path)
    _validate(records, spec, file)
    chosen = "auto" if spec.stratify is None else "explicit"
    spec, note = resolve_spec(records, spec, file)
    splits = assign_splits(records, spec, file)
    rows = [
        {"clip_id": r.clip_id, "split": s, "seed": spec.seed, "strategy": spec.strategy}
        for r, s in zip(records, splits)
    ]
    table = table_from_rows(TABLE_NAME, rows)
    sizes = Counter(splits)
    provenance = make_provenance(
        TABLE_NAME,
        seed=spec.seed,
        strategy=spec.strategy,
        ratios=None if spec.folds is not None else list(spec.ratios),
        folds=spec.folds,
        split_names=list(spec.names),
        stratify=list(spec.stratify or ()),
        stratify_chosen=chosen,
        stratify_note=note,
        group_by=spec.group_by,
        order="sha256(seed:clip_id) within each stratum",
        clips=len(records),
        counts={n: sizes.get(n, 0) for n in spec.names},
        annotation_sha256=hashlib.sha256(root.annotation_path.read_bytes()).hexdigest(),
    )
    out = root.derived(TABLE_NAME)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_table(out, table, provenance)
    csv_path = root.derived_dir / CSV_NAME
    atomic_write_text(csv_path, render_csv(records, splits, spec))
    for p in (out, csv_path):  # the temporary files are created 0600
        os.chmod(p, _umask_mode())
    return SplitResult(out, csv_path, records, splits, spec, provenance, note)
