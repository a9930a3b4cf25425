"""``dnia ingest SOURCE [--to ROOT]``: a root from an archive or a folder you already have."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from dnia.cli.common import fail, handle_errors, jobs_option, max_duration_option, progress_option
from dnia.download import default_target
from dnia.errors import EXIT_FINDINGS, EXIT_OK
from dnia.ingest import DEFAULT_MAX_BYTES, DEFAULT_MAX_RATIO, finish_root
from dnia.ingest import ingest as run_ingest
from dnia.ingest.recordings import ingest_recordings

WHERE = (
    "Where data goes: --to ROOT; without it $DNIA_DATA_DIR when set, else the per-user "
    "data folder (platformdirs): ~/.local/share/dnia/DNIA on Linux, "
    "~/Library/Application Support/dnia/DNIA on macOS, %LOCALAPPDATA%\\dnia\\DNIA on Windows. "
    "dnia.load_dataset('dnia') looks in data_dir=, then $DNIA_DATA_DIR, then that folder."
)


class WhereCommand(click.Command):
    """A command whose help ends with the default root on this machine."""

    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        super().format_epilog(ctx, formatter)
        formatter.write_paragraph()
        # Written as is, not wrapped: a wrapped path breaks at its hyphens.
        indent = " " * (formatter.current_indent + 2)
        formatter.write(f"{indent}Default root here and now: {default_target()}\n")


def print_outcome(
    root: Path, report, written: int | None, *, strict: bool, ignore: tuple[str, ...] = ()
) -> int:
    """Print the manifest line, the validation summary and how to use the root; the exit code."""
    from dnia.validate import render_summary  # deferred: numpy, pyarrow via dnia.validate

    if written is not None:
        click.echo(f"manifest    {root / 'data_manifest.csv'} ({written} clips)")
    else:
        click.echo("manifest    not written: the annotation has problems (listed below)")
    click.echo("")
    click.echo(render_summary(report.summary))
    errors = [f for f in report.errors if f.check not in ignore]
    counts: dict[str, int] = {}
    for f in errors + report.warnings:
        counts[f.check] = counts.get(f.check, 0) + 1
    by_check = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    verdict = "OK" if not errors else "FAILED"
    line = f"validate    {verdict}: {len(errors)} errors, {len(report.warnings)} warnings"
    if by_check:
        line += f" ({by_check}); 'dnia validate {root}' lists them"
    click.echo(line)
    if root.resolve() == default_target().resolve():
        click.echo("use it      dnia.load_dataset('dnia') and every command find it here")
    else:
        click.echo(
            f"use it      DNIA_DATA_DIR={root}  or  dnia.load_dataset('dnia', data_dir='{root}')"
        )
    return EXIT_FINDINGS if strict and errors else EXIT_OK


@click.command("ingest", cls=WhereCommand, epilog=WHERE)
@click.argument("source", type=click.Path(path_type=str))
@click.option(
    "--to",
    "to",
    type=click.Path(file_okay=False, path_type=str),
    help="The root to write (default: $DNIA_DATA_DIR, else the per-user data folder below).",
)
@click.option(
    "--annotation",
    type=click.Path(dir_okay=False, path_type=str),
    help="The annotation CSV to lay out, for a SOURCE without one (the release's audio "
    "archive) or to use instead of SOURCE's.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Replace the annotation.csv and audio/ (and manifest) of an existing root that "
    "'dnia ingest' or 'dnia download' laid out; a copy of your own is never replaced.  The "
    "annotation replaced is kept as a dated copy in ROOT/.annotation-history/.  With "
    "--recordings it never drops a filled field (see below).",
)
@click.option(
    "--max-bytes",
    type=click.IntRange(min=1),
    default=DEFAULT_MAX_BYTES,
    show_default=True,
    help="Refuse an archive that declares more bytes than this in all.",
)
@click.option(
    "--max-ratio",
    type=click.FloatRange(min=1),
    default=DEFAULT_MAX_RATIO,
    show_default=True,
    help="Refuse an archive (or an entry over 4 MiB) compressed more than this ratio.",
)
@click.option(
    "--follow-links",
    is_flag=True,
    help="For a folder SOURCE: copy the bytes of a symbolic link whose target lies inside "
    "SOURCE (a linked folder is walked once).  Without it every link is refused; a link "
    "out of SOURCE, a broken link or a loop is refused always, and archives' links too.",
)
@click.option(
    "--recordings",
    is_flag=True,
    help="SOURCE is a folder (or archive) of new recordings with no annotation: clip ids "
    "from the file names, and an annotation dnia writes and owns, its transcription, "
    "choices, type and label empty until 'dnia transcribe --fill', 'dnia options', you "
    "(the type column) and 'dnia annotate' (the votes) fill them.",
)
@max_duration_option(
    "With --recordings: refuse SOURCE, naming the file, when a recording lasts longer than "
    "this many seconds (read from its header)."
)
@click.option("--strict", is_flag=True, help="Exit 1 when the validation finds errors.")
@jobs_option
@progress_option
@handle_errors
def ingest(
    source: str,
    to: str | None,
    annotation: str | None,
    force: bool,
    max_bytes: int,
    max_ratio: float,
    follow_links: bool,
    recordings: bool,
    max_duration_s: float,
    strict: bool,
    jobs: int,
) -> None:
    """Lay out a DNIA root from SOURCE: a zip, a tar (.tar, .tar.gz, .tar.bz2, .tar.xz)
    or a folder you already have, e.g. the release's audio archive or the
    GitHub repository's zip.

    Finds annotation.csv and the audio files (.wav .flac .ogg .aiff .aif)
    wherever SOURCE holds them (a top-level folder, DNIA/audio/, beside the
    CSV) and writes ROOT/annotation.csv and ROOT/audio/<clip>; other entries
    are left out.  Then writes ROOT/data_manifest.csv, validates the root and
    prints the summary.  SOURCE is only read.

    Safe: every entry is checked before anything is written, and SOURCE is
    refused, naming the entry, for absolute paths, '..', symbolic or hard
    links, device files, FIFOs, encrypted entries, and names that repeat
    (also differing only in case); and as a zip bomb beyond --max-bytes or
    --max-ratio.  A folder's symbolic links are refused too, unless
    --follow-links and the link's target lies inside SOURCE; one leading out
    of SOURCE is refused always, naming the link and its target.  Copies are
    never more readable than their source (the umask applies too), and the
    root gets the umask's mode.  The root is assembled in a temporary folder
    and renamed into place, so a failure leaves nothing half-written.

    With --recordings, SOURCE holds only audio (new recordings of your
    own): each file becomes a clip, its id the file name without the
    extension, and dnia writes the annotation (transcription, choices, type
    and label empty; validate lists them as annotation.missing_* warnings).
    Run again on that root (with or without --force) it merges: clips
    still in SOURCE keep every field filled since, new recordings are
    added, clips whose recordings are gone keep their rows and audio and
    are reported; a recording that changed is refused, or with --force
    replaced, its clip keeping its fields and flagged in the annotation's
    'review' column (validate warns until you clear it).  The annotation
    as it was is kept in ROOT/.annotation-history/.
    A recording longer than --max-duration-s is refused before anything is
    written.

    Exit 0 when the root was laid out (validation findings are printed;
    --strict makes errors exit 1), 2 when SOURCE is refused or unreadable.
    """
    root = Path(to) if to else default_target()
    if recordings and annotation:
        fail(f"{annotation}: --recordings writes its own annotation; drop --annotation")
    options = dict(
        force=force,
        max_bytes=max_bytes,
        max_ratio=max_ratio,
        after=lambda r: finish_root(r, jobs=jobs),  # under the root's lock
    )
    if recordings:
        result = ingest_recordings(
            source, root, follow_links=follow_links, max_duration_s=max_duration_s, **options
        )
    else:
        result = run_ingest(
            source, root, annotation=annotation, follow_links=follow_links, **options
        )
    click.echo(f"root        {root}" + (" (annotation.csv and audio/ replaced)" * result.replaced))
    click.echo(f"annotation  from {result.annotation_from}")
    click.echo(
        f"audio       {result.audio_files} files from the {result.kind} {source}"
        + (f"; {result.left_out} other entries left out" if result.left_out else "")
    )
    for note in result.notes:
        click.echo(f"note        {note}")
    report, written = result.after
    code = print_outcome(root, report, written, strict=strict)
    if recordings:
        click.echo(
            f"next        dnia transcribe {root} --fill; "
            f"dnia precompute-cues {root} --aligner whisper-words; "
            f"dnia options {root} --generator hf:smollm2 --pin-fallback; "
            "fill the type column (LU/VU); "
            f"dnia annotate serve {root} (the listeners' votes give the labels)"
        )
    sys.exit(code)
