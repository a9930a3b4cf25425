"""``dnia export ROOT --format hf|jsonl|lm-eval|lhotse|csv --out DIR``.

The formats, their options and their lines in the help come from
:data:`dnia.export.FORMATS`.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable
from typing import Any

import click

from dnia.cli.common import (
    TableChoice,
    TableHelpCommand,
    handle_errors,
    jobs_option,
    progress_option,
    rho_option,
    root_argument,
)
from dnia.export import FORMATS
from dnia.export import export as run_export
from dnia.prompting.modes import split_mode_list

#: Column of the format names in the help's list of formats.
_NAME_WIDTH = 9

#: How a format-specific option's text becomes the export function's keyword value.
_PARSE: dict[str, Callable[[str], Any]] = {"modes": split_mode_list}

_HELP = """Export the DNIA root ROOT for other tools into the folder --out.

    Reads ROOT/annotation.csv, the clips in ROOT/audio/ (measured once and
    remembered in the dnia cache) and the tables in ROOT/derived/ where they
    exist (stale ones are refused); changes nothing in ROOT.  The output is
    written to a temporary folder beside --out and renamed into place when
    complete, with the marker .dnia-output.json; --out may be a new folder
    inside ROOT (ROOT/exports/hf) but never ROOT, a folder holding it, or
    anything it holds (annotation.csv, audio/, .originals/, derived/, votes/,
    data_manifest.csv), nor the --votes file.

    \b
    {formats}

    Exit 0 when written, 1 when there is nothing to export (lhotse: no clip
    has audio; nothing is written), 2 for a usage error, a missing root, a
    broken annotation or stale derived tables.
"""


def _formats_help() -> str:
    """The help's list of formats: the name, then its lines of :data:`FORMATS`, aligned."""
    lines = []
    for name, fmt in FORMATS.items():
        for i, line in enumerate(fmt.help):
            lines.append((f"{name:<{_NAME_WIDTH - 1}} " if i == 0 else " " * _NAME_WIDTH) + line)
    return "\n".join(lines)


def _command_help() -> str:
    """``dnia export --help``'s text, with the formats :data:`FORMATS` holds now."""
    return inspect.cleandoc(_HELP).replace("{formats}", _formats_help())


def _options(fmt: str, given: dict[str, Any]) -> dict[str, Any]:
    """The format-specific options the user gave (``given``, by keyword) that ``fmt`` takes.

    An option left out or empty is not passed, so the function's default holds.
    """
    options = {}
    for key in FORMATS[fmt].options:
        value = given[key]
        if value:
            options[key] = _PARSE.get(key, str)(value)
    return options


@click.command("export", cls=TableHelpCommand, help_from=_command_help)
@root_argument
@click.option(
    "--format",
    "fmt",
    type=TableChoice(lambda: tuple(FORMATS)),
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
    help="A votes CSV (clip_id,annotator,choice) for the label distributions "
    "(default: ROOT/votes/, the dnia annotate database, where it holds votes).",
)
@click.option(
    "--keep-unheard",
    is_flag=True,
    help="Count the votes cast before the clip could have been heard too (left out by "
    "default; a note says how many votes were left out, and why).",
)
@rho_option
@jobs_option
@progress_option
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
    keep_unheard: bool,
    rho: str,
    jobs: int,
) -> None:
    """Export the DNIA root ROOT for other tools into the folder --out (help: ``_HELP``)."""
    options: dict[str, Any] = {
        "force": force,
        "votes_path": votes_path,
        "keep_unheard": keep_unheard,
        "jobs": jobs,
    }
    options.update(_options(fmt, {"audio": audio, "modes": modes, "split": split, "rho": rho}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run_export(root, fmt, out, **options)
    click.echo(result.summary())
