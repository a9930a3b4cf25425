"""``dnia plot ROOT CLIP_ID -o FILE.png``."""

from __future__ import annotations

import click

from dnia.cli.common import handle_errors, root_argument


@click.command("plot")
@root_argument
@click.argument("clip_id")
@click.option(
    "-o",
    "--output",
    "output",
    required=True,
    type=click.Path(dir_okay=False, writable=True),
    help="The PNG file to write (never over a file ROOT holds).",
)
@click.option("--dpi", type=click.IntRange(min=30, max=600), default=120, show_default=True)
@handle_errors
def plot(root: str, clip_id: str, output: str, dpi: int) -> None:
    """Plot the vocal cues of clip CLIP_ID of ROOT to a PNG file.

    Reads ROOT/derived/frames.parquet, segments.parquet and cues.parquet
    (written by 'dnia precompute-cues ROOT') and the clip's audio in
    ROOT/audio/ where present.  Draws the waveform with the sub-instruction
    spans (long ones marked), the per-second loudness and pitch (with the
    F0 contour of the frames' pitch tracker, Praat's by default), their
    consecutive-second changes against the
    thresholds, the detected cues, and the first and last seconds that
    Algorithm 1 ignores.  Writes only the PNG.

    Exit 0 when written, 2 when the tables or the clip are missing or the
    tables are stale for the clip's audio.
    """
    from dnia.cues.plot import plot_root_clip  # deferred: numpy, soundfile via dnia.cues.plot

    path = plot_root_clip(root, clip_id, output, dpi=dpi)
    click.echo(f"wrote {path}")
