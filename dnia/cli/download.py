"""``dnia download [--to DIR] [--annotation-only] [--force]``."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from dnia.cli.common import handle_errors, jobs_option, progress_option
from dnia.cli.ingest import WHERE, WhereCommand, print_outcome
from dnia.download import (
    DEFAULT_RETRIES,
    DRIVE_BASE,
    ENV_DRIVE_BASE,
    ENV_GITHUB_BASE,
    GITHUB_RAW_BASE,
    DownloadResult,
    default_target,
    download_release,
)
from dnia.errors import EXIT_OK
from dnia.ingest import finish_root


@click.command(
    "download",
    cls=WhereCommand,
    epilog=WHERE
    + " A copy you already have: 'dnia ingest SOURCE --to ROOT', then DNIA_DATA_DIR=ROOT "
    "or dnia.load_dataset('dnia', data_dir=ROOT).",
)
@click.option(
    "--to",
    "to",
    type=click.Path(file_okay=False, path_type=str),
    help="The root to fill (default: $DNIA_DATA_DIR, else the per-user data folder below).",
)
@click.option("--annotation-only", is_flag=True, help="Fetch annotation.csv only, not the audio.")
@click.option(
    "--force",
    is_flag=True,
    help="Download again what is present and verified (a partial download is discarded); "
    "replaces only a root 'dnia download' or 'dnia ingest' laid out, never an annotation.csv "
    "or audio/ of your own.",
)
@click.option(
    "--keep-archive",
    is_flag=True,
    help="Keep the verified audio archive in ROOT/.partial/ after laying it out.",
)
@click.option(
    "--github-base",
    envvar=ENV_GITHUB_BASE,
    show_envvar=True,
    default=GITHUB_RAW_BASE,
    show_default=True,
    help="Base URL of the annotation: BASE/<repo>/<commit>/DNIA/annotation.csv (a mirror).",
)
@click.option(
    "--drive-base",
    envvar=ENV_DRIVE_BASE,
    show_envvar=True,
    default=DRIVE_BASE,
    show_default=True,
    help="Base URL of the audio archive: BASE/uc?export=download&id=<file id> (a mirror).",
)
@click.option(
    "--timeout",
    type=click.FloatRange(min=1),
    default=60.0,
    show_default=True,
    help="Seconds to wait for a server's next bytes before retrying.",
)
@click.option(
    "--retries",
    type=click.IntRange(min=0),
    default=DEFAULT_RETRIES,
    show_default=True,
    help="Retries in a row of a dropped connection or a 5xx answer (each resumes).",
)
@click.option(
    "--strict",
    is_flag=True,
    help="Exit 1 when the validation finds errors (off by default: the release's own "
    "audio misses its -2 dBFS headroom claim).",
)
@jobs_option
@progress_option
@handle_errors
def download(
    to: str | None,
    annotation_only: bool,
    force: bool,
    keep_archive: bool,
    github_base: str,
    drive_base: str,
    timeout: float,
    retries: int,
    strict: bool,
    jobs: int,
) -> None:
    """Download the DNIA release, verify it and lay out a root (annotation.csv, audio/).

    \b
    Reads (HTTPS):
      annotation.csv  raw.githubusercontent.com, repository beyond-text/DNIA-dataset
                      at a pinned commit, checked against its pinned sha256
      audio archive   Google Drive (the release's one archive of 500 WAV files),
                      through Drive's virus-scan confirmation page
    Writes into the root:
      annotation.csv, audio/<clip>.wav, data_manifest.csv (one row per clip),
      download.json (URLs and sha256 of what was fetched: the archive's sha256
      is recorded on the first download and later downloads must match it),
      .partial/ while a transfer is under way (the next run resumes it).

    Streams with a progress bar, resumes interrupted transfers (HTTP Range),
    writes each file under a temporary name and renames it only when complete
    and verified.  Then lays out the archive as 'dnia ingest' does, writes the
    manifest, validates the root and prints the summary.  A root already
    downloaded is left as it is (--force downloads again).

    Exit 0 when the root is in place (validation findings are printed; --strict
    makes errors exit 1); 1 for a checksum mismatch (the bad file is removed);
    2 for no network, an HTTP error, an HTML page instead of a file, a full
    disk or a folder that is not writable.
    """
    root = Path(to) if to else default_target()
    click.echo(f"root        {root}")
    result = download_release(
        root,
        annotation_only=annotation_only,
        force=force,
        keep_archive=keep_archive,
        github_base=github_base,
        drive_base=drive_base,
        timeout=(min(15.0, timeout), timeout),
        retries=retries,
        log=click.echo,
    )
    for note in result.notes:
        click.echo(f"note        {note}")
    sys.exit(_finish(root, result, annotation_only=annotation_only, strict=strict, jobs=jobs))


def _finish(
    root: Path, result: DownloadResult, *, annotation_only: bool, strict: bool, jobs: int
) -> int:
    """Write the manifest, validate and print the outcome of a download; the exit code.

    A root already laid out from the recorded archive is left as it is (exit 0).
    """
    if result.archive == "present":
        click.echo(
            f"done        already downloaded; 'dnia validate {root}' checks it, --force "
            "downloads again"
        )
        return EXIT_OK
    report, written = finish_root(root, jobs=jobs)
    ignore: tuple[str, ...] = ()
    if annotation_only:
        ignore = ("audio.missing",)
        click.echo("note        audio not downloaded (--annotation-only)")
    return print_outcome(root, report, written, strict=strict, ignore=ignore)
