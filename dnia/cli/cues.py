"""``dnia precompute-cues ROOT``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from dnia.align.registry import DEFAULT_ALIGNER, aligner_choices, aligner_help
from dnia.cli.common import (
    TableChoice,
    TableHelpOption,
    handle_errors,
    jobs_option,
    pitch_tracker_option,
    progress_option,
    root_argument,
    scheduler_options,
    stage_executor,
)
from dnia.lock import root_lock
from dnia.root import open_root

if TYPE_CHECKING:
    from dnia.cues.clip import CueSettings
    from dnia.cues.pipeline import ClipOutcome


def _threshold_option(flag: str, default: float, help_: str) -> Any:
    """A non-negative threshold option with its default shown."""
    return click.option(
        flag, type=click.FloatRange(min=0), default=default, show_default=True, help=help_
    )


@click.command("precompute-cues")
@root_argument
@click.option(
    "--aligner",
    cls=TableHelpOption,
    type=TableChoice(aligner_choices),
    default=DEFAULT_ALIGNER,
    show_default=True,
    help_from=aligner_help,
)
@click.option(
    "--model", default=None, help="Whisper model name or local folder (aligner's default)."
)
@click.option(
    "--align-model", default=None, help="whisperx: wav2vec2 CTC model name or local folder."
)
@click.option(
    "--device", type=click.Choice(["cpu", "cuda"]), default=None, help="Device for the aligner."
)
@click.option("--compute-type", default=None, help="CTranslate2 compute type (int8, float32, ...).")
@jobs_option
@progress_option
@scheduler_options
@_threshold_option(
    "--loudness-threshold",
    0.03,
    "theta_l: a change of mean frame RMS between consecutive seconds above this is a "
    "loudness candidate (linear amplitude).",
)
@_threshold_option(
    "--pitch-threshold",
    300.0,
    "theta_p in Hz: a change of the per-second pitch (--pitch-tracker's; Praat's mean "
    "voiced F0 by default) between consecutive seconds above this is a pitch candidate.",
)
@pitch_tracker_option()
@click.option(
    "--cue-wording",
    type=click.Choice(["paper", "directional"]),
    default="paper",
    show_default=True,
    help="How cue_text names the largest loudness change: paper writes 'Large loudness "
    "decrease' whichever way it went, as every line of the paper does; directional writes "
    "'Large loudness increase' where the audio got louder.  The direction is in "
    "loudness_direction either way.",
)
@click.option(
    "--allow-estimated-durations",
    is_flag=True,
    help="Give a clip none of whose words the aligner could time Duration lines anyway, "
    "spread by word count (by default its cue block has none, and a warning names it).",
)
@click.option("--force", is_flag=True, help="Recompute every clip, reusing nothing.")
@handle_errors
def precompute_cues(
    root: str,
    aligner: str,
    model: str | None,
    align_model: str | None,
    device: str | None,
    compute_type: str | None,
    jobs: int,
    scheduler: str | None,
    connect_timeout_s: float,
    worker_timeout_s: float,
    loudness_threshold: float,
    pitch_threshold: float,
    pitch_tracker: str,
    cue_wording: str,
    allow_estimated_durations: bool,
    force: bool,
) -> None:
    """Align the words of every clip of ROOT and compute the paper's vocal cues.

    Reads ROOT/annotation.csv and ROOT/audio/.  Writes, atomically,
    ROOT/derived/words.parquet (one row per release word with its times),
    frames.parquet (per-second loudness and pitch, by --pitch-tracker), segments.parquet
    (sub-instructions with their spans, is_long and timing) and cues.parquet (the
    largest loudness and pitch change of Algorithm 1, first and last 3 s
    ignored, and cue_text, the block the prompts embed, in --cue-wording), each
    with provenance.

    Incremental: a clip whose audio, transcription and aligner settings are
    unchanged is not aligned again, nor measured again; new thresholds only
    recompute the cues, a new --pitch-tracker the frames and cues (not the
    words).  --force recomputes all.  An interrupted run resumes.
    A clip that fails is reported with its reason and the others go on;
    clips without audio are reported and skipped; a truncated or all-silent
    clip gets its cues and a warning.  A clip none of whose words the aligner
    could time (segments.timing 'spread') gets a warning naming it and no
    Duration lines unless --allow-estimated-durations; the other segments
    say whether both their ends were aligned or one was interpolated.
    New --cue-wording or --allow-estimated-durations only rewrite the cues.
    ROOT is locked while the run lasts
    (a second writer into ROOT stops at once).

    Exit 0 when every clip with audio has its cues, 1 when any failed or no
    clip has audio (nothing to compute; no table is written),
    2 for a usage error or an unreadable root.
    """
    from dnia.cues.pipeline import precompute  # deferred: numpy, pyarrow via dnia.cues

    settings = _settings(
        loudness_threshold, pitch_threshold, cue_wording, allow_estimated_durations, pitch_tracker
    )
    opened = open_root(Path(root).resolve() if scheduler else root)
    with (
        root_lock(opened.path, "precompute-cues"),
        stage_executor(
            scheduler, connect_timeout_s, jobs, opened.annotation_path, worker_timeout_s
        ) as (
            executor,
            jobs,
        ),
    ):
        report = precompute(
            opened,
            aligner=aligner,
            aligner_options={
                "model": model,
                "align_model": align_model,
                "device": device,
                "compute_type": compute_type,
            },
            settings=settings,
            jobs=jobs,
            executor=executor,
            force=force,
            on_outcome=_show,
        )
    for note in report.notes:
        click.echo(f"dnia: {note}", err=True)
    click.echo(report.summary())
    sys.exit(report.exit_code)


def _settings(
    loudness_threshold: float,
    pitch_threshold: float,
    cue_wording: str,
    allow_estimated: bool,
    pitch_tracker: str = "praat",
) -> CueSettings:
    """The cue settings of the flags; a bad value is a usage error naming it."""
    from dnia.cues.clip import CueSettings  # deferred: numpy via dnia.cues
    from dnia.cues.features import FeatureSettings  # deferred: numpy

    try:
        return CueSettings(
            loudness_threshold=loudness_threshold,
            pitch_threshold_hz=pitch_threshold,
            features=FeatureSettings(pitch_tracker=pitch_tracker),
            cue_wording=cue_wording,
            allow_estimated_durations=allow_estimated,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def _show(outcome: ClipOutcome) -> None:
    """Print a clip's failure or skip on stderr as it is known."""
    if outcome.status == "failed":
        click.echo(f"dnia: {outcome.clip_id}: failed: {outcome.detail}", err=True)
    elif outcome.status in ("no-audio", "kept"):
        click.echo(f"dnia: {outcome.clip_id}: skipped: {outcome.detail}", err=True)
