"""``dnia normalise ROOT (--out DIR | --in-place)``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import click

from dnia.cli.common import (
    finish_report,
    handle_errors,
    jobs_option,
    limit_option,
    progress_option,
    root_argument,
)

if TYPE_CHECKING:  # numpy: imported only when the command runs
    from dnia.normalise import NormaliseRun


@click.command("normalise")
@root_argument
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=str),
    help="Write a complete normalised copy of ROOT here (the safe default way).",
)
@click.option("--in-place", is_flag=True, help="Replace ROOT's audio instead (originals kept).")
@click.option(
    "--target-db",
    type=float,
    default=-2.0,
    show_default=True,
    help="Target peak in dBFS (-30 up to 0, not included).",
)
@click.option(
    "--true-peak",
    is_flag=True,
    help="Normalise the 4x oversampled true peak instead of the sample peak.",
)
@click.option(
    "--no-backup",
    is_flag=True,
    help="With --in-place: keep no copy of the originals in ROOT/.originals/.",
)
@click.option("--dry-run", is_flag=True, help="Print the plan per clip; write nothing.")
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, writable=True),
    help="Also write the findings as a JSON report to this file (the one file a "
    "--dry-run writes; never over a file ROOT or --out holds).",
)
@click.option("--strict", is_flag=True, help="Warnings (clipped sources, missing audio) fail too.")
@limit_option
@jobs_option
@progress_option
@handle_errors
def normalise(
    root: str,
    out: str | None,
    in_place: bool,
    target_db: float,
    true_peak: bool,
    no_backup: bool,
    dry_run: bool,
    json_path: str | None,
    strict: bool,
    limit: int,
    jobs: int,
) -> None:
    """Peak-normalise every clip of ROOT to --target-db (default -2.0 dBFS).

    The release says its audio is "normalized with a headroom of -2dB"; the
    real clips peak from -12 to 0 dBFS.  One constant gain per clip, nothing
    else: no resampling, no change of channels, length or sample format
    (PCM_16 stays PCM_16, float stays float, FLAC stays FLAC; in a little-endian WAV
    only the samples change, every other chunk is kept byte for byte, and a
    float WAV's PEAK chunk is updated to the new peak).  Integer samples
    are scaled in double precision, rounded to the nearest code with ties to
    even, and clipped to the code range (never reached below 0 dBFS); no
    dither.  Every result is decoded and measured again: its peak is within
    0.01 dB of the target, or nothing is written.  A clip already within
    0.01 dB is kept byte for byte (gain 0.0), so a second run over its own
    output changes nothing.  'dnia validate' checks the sample peak, so with
    --true-peak it may still report headroom findings.

    Reads ROOT/annotation.csv and the clips it names in ROOT/audio/.

    With --out DIR: writes DIR/audio/, DIR/annotation.csv (the same bytes),
    a fresh DIR/data_manifest.csv and DIR/normalise_audit.csv (per clip: peak
    before, gain, peak after, clipped samples found, action); ROOT is only
    read.  DIR must be new, empty, or an earlier --out run's output for the
    same ROOT (recognised by the marker .dnia-output.json it left, never by
    its contents), and never ROOT or anything it holds.  The root written
    (ROOT in place, DIR otherwise) is locked while the run lasts.

    With --in-place: replaces each clip in ROOT/audio/ atomically, keeping
    the original first in ROOT/.originals/audio/ (and ROOT's old
    data_manifest.csv in ROOT/.originals/) unless --no-backup; writes
    ROOT/data_manifest.csv and ROOT/normalise_audit.csv.  To undo, copy
    ROOT/.originals/ back over ROOT.

    Crash-safe: every file is replaced atomically, so after a kill each one
    is either as it was or complete; run the same command again to finish
    (in place, the gain is taken from the kept original).

    Findings: a clip with clipped samples in the source is normalised and
    flagged (a warning: clipping cannot be undone); an all-silent,
    unreadable, damaged or lossy clip is left as it is (an error); the rest
    go on.  Exit 0 when every clip is fine (warnings allowed unless
    --strict), 1 when a clip failed, 2 for a usage error.
    """
    from dnia.normalise import normalise_root  # deferred: numpy

    run = normalise_root(
        root,
        out=out,
        in_place=in_place,
        target_db=target_db,
        true_peak=true_peak,
        backup=not no_backup,
        dry_run=dry_run,
        jobs=jobs,
        strict=strict,
    )
    _echo_run(run, limit=limit)
    finish_report(run.report, json_path)


def _echo_run(run: NormaliseRun, *, limit: int) -> None:
    """Print the plan (dry run), the findings, the counts and what was written."""
    from dnia.normalise import render_plan  # deferred: numpy

    report = run.report
    kind = "true peak (4x)" if run.true_peak else "sample peak"
    if run.dry_run:
        click.echo(f"plan (dry run, nothing written): {kind} to {run.target_db:.2f} dBFS")
        click.echo(render_plan(run.results))
        click.echo("")
    if report.findings:
        click.echo(report.render(limit=limit))
        click.echo("")
    counts = ", ".join(f"{n} {action}" for action, n in run.counts.items())
    where = run.out_root if run.out_root is not None else run.root
    click.echo(f"{len(run.results)} clips, {kind} to {run.target_db:.2f} dBFS: {counts}")
    if not run.dry_run:
        files = sum(1 for r in run.results if r.written)
        click.echo(
            f"wrote {files} audio files in {where}/audio; audit {where}/normalise_audit.csv, "
            f"manifest {where}/data_manifest.csv"
        )
