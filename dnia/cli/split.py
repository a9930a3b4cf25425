"""``dnia split ROOT``."""

from __future__ import annotations

import click

from dnia.cli.common import handle_errors, root_argument
from dnia.errors import DniaError
from dnia.lock import root_lock
from dnia.root import open_root


@click.command("split")
@root_argument
@click.option("--seed", type=int, default=0, show_default=True, help="Any integer; cite it.")
@click.option(
    "--ratios",
    help="Two (train,test) or three (train,validation,test) fractions summing to 1. "
    "[default: 0.8,0.1,0.1]",
)
@click.option(
    "--folds",
    type=click.IntRange(min=2),
    help="K folds (fold_0 .. fold_K-1) instead of --ratios.",
)
@click.option(
    "--stratify",
    default=None,
    help="Columns kept in proportion in every split: uncertainty (LU/VU), label (the human "
    "answer A-E) or further annotation columns, comma-separated; 'none' for none.  "
    "[default: the finest the data allows: uncertainty,label, else uncertainty, else none]",
)
@click.option(
    "--group-by",
    "group_by",
    metavar="COLUMN",
    help="An annotation column (a speaker id, say) whose clips must stay in one split.",
)
@handle_errors
def split(
    root: str,
    seed: int,
    ratios: str | None,
    folds: int | None,
    stratify: str | None,
    group_by: str | None,
) -> None:
    """Write reproducible splits of ROOT's clips to ROOT/derived/splits.parquet.

    Reads ROOT/annotation.csv only.  Writes ROOT/derived/splits.parquet (one
    row per clip: clip_id, split, seed, strategy; the seed, ratios or folds,
    strategy and stratify columns in its 'dnia' provenance metadata) and its
    CSV twin ROOT/derived/splits.csv, both atomically; prints the counts per
    split x LU/VU x label.

    Deterministic to the byte: clips are ordered by sha256 of the seed and
    the clip id, so the same annotation and options give the same files on
    any machine.  Each split's count per stratum is within one clip of the
    ideal; a stratum needs ceil(1 / smallest ratio) clips (10 for
    0.8,0.1,0.1) so that every split gets one.  By default the
    stratification is the finest the data allows: LU/VU crossed with the
    human label, else LU/VU alone, else none; the command says which it used
    and why, and the provenance records it (stratify, stratify_chosen,
    stratify_note).  An explicit --stratify whose smallest stratum is too
    small is an error naming it (exit 2), as are clips too few to split at
    all.

    --group-by COLUMN keeps clips sharing a value together.  The public
    release has no speaker ids, so speaker-disjoint splits are impossible
    from it; where your copy has a speaker column, use it: clips of one
    speaker in both train and test let a model recognise the voice instead
    of the task and inflate scores.  Grouped splits keep the strata close to,
    not exactly at, the ratios.
    """
    from dnia.split import (  # deferred: pyarrow
        DEFAULT_RATIOS,
        SplitSpec,
        parse_columns,
        parse_ratios,
        split_root,
    )

    if ratios is not None and folds is not None:
        raise DniaError("give either --ratios or --folds, not both")
    spec = SplitSpec(
        seed=seed,
        ratios=parse_ratios(ratios) if ratios is not None else DEFAULT_RATIOS,
        folds=folds,
        stratify=None if stratify is None else parse_columns(stratify),
        group_by=group_by,
    )

    with root_lock(open_root(root).path, "split"):
        result = split_root(root, spec)
    used = result.spec
    group = f", groups by {used.group_by}" if used.group_by else ""
    click.echo(
        f"wrote {result.path} and {result.csv_path.name}: {len(result.records)} clips, "
        f"seed {used.seed}, {used.strategy.split(';')[0]}, {result.stratify_note}{group}"
    )
    click.echo(result.render())
