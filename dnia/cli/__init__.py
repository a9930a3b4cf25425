"""The ``dnia`` command line: a thin click layer over the library.

Each command lives in its own module of this package and is imported only
when it runs, so ``dnia --help`` and ``dnia validate`` start fast and work
without the optional extras (whisperx, torch, transformers).  Errors the user
can fix are printed on one line and exit 2; a check that finds problems in
the data exits 1 (docs/commands.md).
"""

from __future__ import annotations

import sys
from typing import Any

import click

from dnia import __version__
from dnia.lazy import load_target, unknown_name

#: Command name -> (module, function, one-line help shown by ``dnia --help``).
COMMANDS: dict[str, tuple[str, str, str]] = {
    "validate": ("dnia.cli.validate", "validate", "Check a DNIA root; report every problem."),
    "manifest": ("dnia.cli.manifest", "manifest", "Write ROOT/data_manifest.csv from the copy."),
    "normalise": ("dnia.cli.normalise", "normalise", "Peak-normalise the audio to -2 dBFS."),
    "split": ("dnia.cli.split", "split", "Write reproducible stratified splits."),
    "precompute-cues": (
        "dnia.cli.cues",
        "precompute_cues",
        "Align words and compute the paper's vocal cues.",
    ),
    "transcribe": ("dnia.cli.transcribe", "transcribe", "Transcribe the clips with Whisper; WER."),
    "options": ("dnia.cli.options", "options", "Generate each clip's reasoning and five choices."),
    "plot": ("dnia.cli.plot", "plot", "Plot a clip's waveform, loudness, pitch and cues."),
    "export": ("dnia.cli.export", "export", "Export for other tools (hf, jsonl, lm-eval, ...)."),
    "download": ("dnia.cli.download", "download", "Download and verify the DNIA release."),
    "ingest": ("dnia.cli.ingest", "ingest", "Lay out a DNIA root from an archive or folder."),
    "eval": ("dnia.cli.eval", "eval_group", "Evaluate an LLM as in the paper."),
    "annotate": (
        "dnia.cli.annotate",
        "annotate_group",
        "Run a listening study in the browser; collect votes.",
    ),
    "decide": ("dnia.cli.decide", "decide", "The whole method on one recording."),
    "demo": ("dnia.cli.demo", "demo", "Run the main job on the embedded sample."),
}


#: What click raises for a group called without a command (click 8.2+), shown as its help.
_NO_ARGS_HELP: type[Exception] = getattr(click.exceptions, "NoArgsIsHelpError", ())  # type: ignore[assignment]


class LazyGroup(click.Group):
    """A group whose commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        return load_target(f"{module}:{attr}")

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        """As click's, with the closest command named when the first word is none."""
        name = args[0] if args else ""
        if name and not name.startswith("-") and name not in COMMANDS:
            ctx.fail(unknown_name("command", name, COMMANDS))
        return super().resolve_command(ctx, args)

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        """Run the command line; a usage error (an unknown option, a bad value) is one line.

        click would print the usage, a hint and the error on several lines;
        here it is ``dnia: error: ...`` naming the command's ``--help``, exit 2,
        like every other error a user can fix.
        """
        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)
        except _NO_ARGS_HELP as exc:  # a group called alone shows its help, as click does
            exc.show()
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
            text = " ".join(exc.format_message().split())
            click.echo(f"dnia: error: {text}{hint}", err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("dnia: error: interrupted", err=True)
            sys.exit(130)
        # click's standalone mode exits 0 after a command returns, whatever it returned,
        # and with the code of ctx.exit(); without it, main returns that code instead.
        sys.exit(rv if isinstance(rv, int) and not isinstance(rv, bool) else 0)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # Short help from the table, so ``dnia --help`` imports no command module.
        rows = [(name, help_) for name, (_, _, help_) in COMMANDS.items()]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="dnia")
def main() -> None:
    """dnia: the DNIA toolkit (Disfluent Navigational Instruction Audio, 'Beyond Text').

    Exit codes: 0 clean, 1 the data failed a check or there is nothing to do, 2 usage or
    input error.
    """


if __name__ == "__main__":  # pragma: no cover - python -m dnia.cli
    main()
