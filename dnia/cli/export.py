"""``dnia export ROOT --format hf|jsonl|lm-eval|lhotse|csv --out DIR``."""

from __future__ import annotations

import warnings

import click

from dnia.cli.common import handle_errors, jobs_option, root_argument

_FORMATS = ("hf", "jsonl", "lm-eval", "lhotse", "csv")


@click.command("export")
@root_argument
@click.option(
    "--format",
    "fmt",
    type=click.Choice(_FORMATS),
    required=True,
    help="What to write (described above).",
)
@click.option(
    "--out",
    "out",
    type=click.Path(path_type=str),
    required=True,
    help="Folder to write: new, empty, or an earlier export's (then --force replaces it); "
    "never the root or anything it holds.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Replace --out when an earlier 'dnia export' wrote it (it holds .dnia-output.json).",
)
@click.option(
    "--audio",
    type=click.Choice(("path", "base64", "none")),
    default="path",
    show_default=True,
    help="jsonl and csv: the audio as the file's absolute path, as base64 bytes, or left out.",
)
@click.option(
    "--modes",
    default=None,
    help="lm-eval and hf (the prompts config): comma-separated prompt modes (default: "
    "transcript, and with a cues "
    "table the cues-noreason ablation modes).",
)
@click.option(
    "--split",
    "split",
    default=None,
    help="lm-eval: only the clips of this split (default: every clip, as the paper).",
)
@click.option(
    "--votes",
    "votes_path",
    type=click.Path(dir_okay=False, path_type=str),
    default=None,
    help="A votes CSV (clip_id,annotator,choice) for the label distributions.",
)
@jobs_option
@handle_errors
def export(
    root: str,
    fmt: str,
    out: str,
    force: bool,
    audio: str,
    modes: str | None,
    split: str | None,
    votes_path: str | None,
    jobs: int,
) -> None:
    """Export the DNIA root ROOT for other tools into the folder --out.

    Reads ROOT/annotation.csv, the clips in ROOT/audio/ (measured once and
    remembered in the dnia cache) and the tables in ROOT/derived/ where they
    exist (stale ones are refused); changes nothing in ROOT.  The output is
    written to a temporary folder beside --out and renamed into place when
    complete, with the marker .dnia-output.json; --out may be a new folder
    inside ROOT (ROOT/exports/hf) but never ROOT, a folder holding it, or
    anything it holds (annotation.csv, audio/, .originals/, derived/, votes/,
    data_manifest.csv), nor the --votes file.

    \b
    hf       README.md dataset card (YAML configs:, figures from the data) and
             data/<config>/<split>-<i>-of-<n>.parquet (shards of ~500 MB at
             most) for clips (audio bytes embedded), words, segments, frames,
             cues (where ROOT has them) and prompts;
             datasets.load_dataset(OUT) loads it without dnia
    jsonl    clips.jsonl (one record per clip: transcription, choice_A..E,
             answer, label, p_A..E, votes_A..E, audio facts, cue_text, the
             audio as --audio says) and words, segments, frames, cues .jsonl
             where ROOT has them, with schema.json (each column's type, unit,
             description, pandas and polars dtype)
    lm-eval  a task folder for lm-evaluation-harness (multiple_choice, the
             paper's prompts): lm-eval run --model hf
             --model_args pretrained=MODEL --tasks dnia_transcript --include_path OUT
    lhotse   dnia_recordings_<split>.jsonl.gz and dnia_supervisions_<split>.jsonl.gz
             with the word alignments, for lhotse.load_manifest
    csv      the same tables and columns as jsonl, as CSV, with schema.json

    Exit 0 when written, 1 when there is nothing to export (lhotse: no clip
    has audio; nothing is written), 2 for a usage error, a missing root, a
    broken annotation or stale derived tables.
    """
    from dnia.export import export as run_export

    options: dict = {"force": force, "votes_path": votes_path, "jobs": jobs}
    if fmt in ("jsonl", "csv"):
        options["audio"] = audio
    if fmt in ("lm-eval", "hf") and modes:
        from dnia.prompting.modes import split_mode_list

        key = "modes" if fmt == "lm-eval" else "prompt_modes"
        options[key] = split_mode_list(modes)
    if fmt == "lm-eval" and split:
        options["split"] = split
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run_export(root, fmt, out, **options)
    click.echo(result.summary())
