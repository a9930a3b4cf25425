"""``dnia validate ROOT``."""

from __future__ import annotations

import click

from dnia.cli.common import (
    finish_report,
    handle_errors,
    jobs_option,
    limit_option,
    progress_option,
    root_argument,
)


@click.command("validate")
@root_argument
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, writable=True),
    help="Also write the full report as JSON to this file (never over a file ROOT holds "
    "or the --manifest).",
)
@click.option(
    "--manifest",
    "manifest_path",
    # Checked by validate_root: a missing or unreadable file is one line, exit 2.
    type=click.Path(path_type=str, readable=False),
    help="Compare with this manifest instead of ROOT/data_manifest.csv "
    "(e.g. the release manifest, data_manifest.csv in the repository); "
    "a file that is missing or unreadable is a usage error (exit 2).",
)
@click.option("--strict", is_flag=True, help="Warnings fail too (exit 1).")
@limit_option
@jobs_option
@progress_option
@handle_errors
def validate(
    root: str, json_path: str | None, manifest_path: str | None, strict: bool, limit: int, jobs: int
) -> None:
    """Check the DNIA root ROOT and report every problem at once; change nothing.

    Reads ROOT/annotation.csv, every clip in ROOT/audio/ (decoded to the end)
    and ROOT/data_manifest.csv where it exists.  Checks the annotation (at
    least one clip, unique ids, fields under 128 KiB, LU/VU against the file
    name, five options with E the ask-another-person fallback, labels A-E,
    transcriptions), the audio (present, not empty, the container its
    extension names, decodable, truncation, mono, one sample rate, 10-30 s,
    peak at -2.0 +- 0.1 dBFS as the release claims, clipping, silence,
    NaN/Inf), the manifest (missing and extra
    clips, checksums) and, for a 500-clip root, the paper's counts.

    Runs on -j's process pool only (no --scheduler: reading and checking a
    clip is cheaper than sending it to a cluster; precompute-cues and
    transcribe take one).

    Exit 0 when clean (warnings allowed unless --strict), 1 when the data
    fails a check, 2 for a usage error or an unreadable root.
    """
    from dnia.validate import render_summary, validate_root  # deferred: soundfile

    report = validate_root(root, manifest=manifest_path, strict=strict, jobs=jobs)
    click.echo(report.render(limit=limit))
    click.echo("")
    click.echo(render_summary(report.summary))
    finish_report(report, json_path)
