"""``dnia eval report DIR``: the tables, plots and report.html of a results folder."""

from __future__ import annotations

import click

from dnia.cli.common import handle_errors


@click.command("report")
@click.argument("out_dir", metavar="DIR", type=click.Path(file_okay=False))
@click.option(
    "--out",
    "-o",
    "dest",
    type=click.Path(file_okay=False),
    help="Where to write the report (default DIR/report).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Bootstrap seed.")
@click.option(
    "--resamples",
    type=click.IntRange(min=100),
    default=10_000,
    show_default=True,
    help="Bootstrap resamples per interval.",
)
@click.option("--no-plots", is_flag=True, help="Write the tables only (no PNG).")
@click.option(
    "--html/--no-html",
    default=True,
    show_default=True,
    help="Write report.html beside report.md (as 'dnia eval' always does): one self-contained "
    "page with the tables, plots and a filterable list of the clips with their audio players.",
)
@click.option(
    "--root",
    type=click.Path(file_okay=False),
    help="The DNIA root the results were run on, where it is now (default: the root the "
    "latest run recorded); report.html links its audio relatively and shows its "
    "transcriptions, options and cue blocks.",
)
@click.option(
    "--partial",
    is_flag=True,
    help="Where the latest run is sharded (dnia eval --shard I/N) and a shard has not run: "
    "report the shards there, naming the missing ones in report.md and on stderr (without "
    "it, exit 2 naming them).",
)
@handle_errors
def report(
    out_dir: str,
    dest: str | None,
    seed: int,
    resamples: int,
    no_plots: bool,
    html: bool,
    root: str | None,
    partial: bool,
) -> None:
    """Write the tables and plots of the results in DIR.

    Reads DIR/results/*.jsonl and reports the current results only: the
    clips of the latest run into DIR (as it read them: labels, rho*,
    transcriptions), and for each model and mode evaluated into DIR the items
    of its latest run on those clips.  Results for other clips or inputs are
    ignored, and report.md says how many.  A folder written by an older dnia
    (no DIR/results/current.json) needs one re-run per model first, which
    scores nothing already there.  Writes report.md, CSV tables (winning
    rates with bootstrap intervals and confidence, choice distribution,
    ablation, attack, threshold sensitivity, McNemar tests, the confidence
    over the clips the model picks as the humans did (the paper's Figure 3a)
    and the confidence change dC = C(vocal) - C(text) of each clip between a
    cue mode and the same mode without cues, both with bootstrap intervals),
    summary.json and PNG plots into DIR/report/ (or --out).

    With --html (the default) also report.html: one page that opens from
    file:// without a network (inline CSS, JavaScript and SVG plots): the
    tables, the winning rate and choice plots, and the clips, filterable by
    LU/VU, model, mode and 'model disagrees with the listeners', each with
    its audio player (a link relative to the report's folder to the root's
    clip), transcription, options, cue block, rho* against every model's rho
    as bars, and each model's reasoning.  Where the root is gone (moved
    since the run: give --root) or has no audio, the page has no players
    and says why at its top; the same line goes to stderr.

    The shards of a sharded run (dnia eval --shard 1/N .. N/N into DIR) are
    merged: their report equals the report of one unsharded run of the same
    clips.  A missing shard is refused (exit 2, naming it) unless --partial.
    """
    from dnia.eval.report import write_report  # deferred: numpy via dnia.eval.report

    written = write_report(
        out_dir,
        dest=dest,
        seed=seed,
        resamples=resamples,
        plots=not no_plots,
        html=html,
        root=root,
        partial=partial,
    )
    for path in written.files:
        click.echo(str(path))
    for line in written.missing:
        click.echo(f"partial report: {line}", err=True)
    print_notes(written.notes)


def print_notes(notes: list[str]) -> None:
    """report.html's lines on what it could not show, on stderr."""
    for note in notes:
        click.echo(f"report.html: {note}", err=True)
