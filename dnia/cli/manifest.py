"""``dnia manifest ROOT``."""

from __future__ import annotations

import click

from dnia.cli.common import handle_errors, jobs_option, progress_option, root_argument
from dnia.lock import lock_if_inside
from dnia.root import open_root


@click.command("manifest")
@root_argument
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    help="Write here instead of ROOT/data_manifest.csv (never over another file ROOT holds).",
)
@jobs_option
@progress_option
@handle_errors
def manifest(root: str, out: str | None, jobs: int) -> None:
    """Write ROOT/data_manifest.csv: one row per clip of the annotation.

    Each row holds the checksum of the clip's annotation row and the facts of
    its audio as present in ROOT/audio/ (sha256, bytes, duration, sample rate,
    channels, subtype, frames, peak dBFS); audio columns stay empty for a clip
    whose file is absent.  The file is written atomically.  Reads the
    annotation and the audio; changes nothing else.  Runs on -j's process
    pool only (no --scheduler: hashing a clip is cheaper than sending it to
    a cluster; precompute-cues and transcribe take one).
    """
    from dnia import manifest as m  # deferred: soundfile

    r = open_root(root)
    target = out or r.manifest_path
    with lock_if_inside(target, [r.path], "manifest"):
        records = r.records()
        rows = m.build(r, records, jobs=jobs)
        m.write(target, rows)
    present = sum(1 for row in rows if row.sha256)
    click.echo(f"wrote {target}: {len(rows)} clips, {present} with audio")
