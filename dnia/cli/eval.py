"""``dnia eval ROOT``, ``dnia eval grid ROOT`` and ``dnia eval report DIR`` (:mod:`dnia.cli.eval_report`)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import click

from dnia.cli.common import PROGRESS_HELP, TableHelpOption, handle_errors, rho_option, root_argument
from dnia.cli.eval_report import print_notes, report
from dnia.cue_kinds import paper_order
from dnia.errors import DniaError
from dnia.eval.append_log import identity_key
from dnia.eval.results import read_results
from dnia.eval.run.current import current_rows, read_record
from dnia.eval.run.runner import CHOICES_FROM, grid_modes, run_eval
from dnia.eval.sampling import SCORING_HELP
from dnia.eval.scorers import GENERATORS, SCORERS, join_words
from dnia.eval.shards import SHARD_HELP, parse_shard
from dnia.lock import lock_if_inside
from dnia.prompting.modes import parse_modes
from dnia.prompting.rotations import PERMUTE_CHOICES, PERMUTE_HELP
from dnia.root import open_root

_MODES_HELP = (
    "Comma-separated modes: transcript, reasoning, cues (transcript, reasoning and the "
    "vocal cue block: the paper's 'Ours'), cues-noreason, cue subsets such as "
    "cues[pitch,loudness] or cues-noreason[duration], thresholds cues{l=0.05,p=500}, "
    "+attack=rule / +attack=llm, and +wording=directional.  Audio modes, for models that "
    "hear the clip (hf-audio:, openai-audio:): audio (the clip in place of the "
    "transcription), and audio+ before any text mode (audio+transcript, audio+cues, "
    "audio+cues-noreason): that mode's prompt with the clip beside the transcription."
)


class EvalGroup(click.Group):
    """A group whose default command (``run``) takes ``ROOT`` as its first argument.

    ``dnia eval ROOT ...`` is ``dnia eval run ROOT ...``; ``grid`` and
    ``report`` are subcommands.  A root folder literally named ``grid`` or
    ``report`` is written ``./grid`` (or ``dnia eval run grid``).
    """

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = ["run", *args]
        return super().parse_args(ctx, args)

    def format_usage(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        formatter.write(
            "Usage: dnia eval ROOT --model SPEC --out DIR [OPTIONS]\n"
            "       dnia eval grid ROOT --model SPEC --out DIR [OPTIONS]\n"
            "       dnia eval report DIR [OPTIONS]\n"
        )


def _model_help() -> str:
    """``--model``'s help: the scorer backends of the registry."""
    phrases = [b.help or b.usage for b in SCORERS.values()]
    return f"The model to score with: {join_words(phrases, serial=True)}."


def _generator_help() -> str:
    """``--generator``'s help: the generator backends of the registry."""
    specs = join_words([f"{name}:..." for name in GENERATORS])
    return (
        "The model that writes the reasonings and the LLM attack's paraphrases "
        f"({specs}); default the --model spec."
    )


def _what_options() -> list[Callable[[Any], Any]]:
    """What to evaluate and where: --model, --out, --generator, --limit, --limit-total."""
    return [
        click.option(
            "--model",
            "-m",
            "model",
            cls=TableHelpOption,
            required=True,
            metavar="SPEC",
            help_from=_model_help,
        ),
        click.option(
            "--out",
            "-o",
            "out",
            required=True,
            type=click.Path(file_okay=False),
            help="Output folder: results/<scorer>.jsonl (resumable) and report/.",
        ),
        click.option("--generator", cls=TableHelpOption, metavar="SPEC", help_from=_generator_help),
        click.option(
            "--limit",
            type=click.IntRange(min=1),
            metavar="N",
            help="Evaluate only the first N clips of each LU/VU group (annotation order): the "
            "items lm-eval's --limit N takes from the 'dnia export --format lm-eval' tasks.",
        ),
        click.option(
            "--limit-total",
            type=click.IntRange(min=1),
            metavar="N",
            help="Evaluate only the first N clips of the annotation, whatever their group.",
        ),
        click.option("--shard", metavar="I/N", help=SHARD_HELP),
    ]


def _backend_options() -> list[Callable[[Any], Any]]:
    """The scorer's and generator's options: --dtype .. --seed, and --option KEY=VALUE."""
    return [
        click.option(
            "--dtype",
            type=click.Choice(["float32", "bfloat16", "float16"]),
            help="hf: and hf-audio: weights' dtype (float32 is the reference; bfloat16 is faster on GPUs and CPUs with native bf16, slower elsewhere).",
        ),
        click.option("--device", help="hf: and hf-audio: torch device (cpu, cuda, cuda:1)."),
        click.option(
            "--batch-size",
            type=click.IntRange(min=1),
            help="hf: and hf-audio: prompts per forward pass.",
        ),
        click.option(
            "--threads", type=click.IntRange(min=1), help="hf: and hf-audio: torch CPU threads."
        ),
        click.option("--base-url", help="openai: and openai-audio: the server's base URL (…/v1)."),
        click.option("--seed", type=int, help="baseline:random: the seed."),
        click.option(
            "--option",
            "extra",
            multiple=True,
            metavar="KEY=VALUE",
            help="Any other scorer option (repeatable; VALUE read as JSON where it parses), "
            "e.g. --option concurrency=4.",
        ),
    ]


def _run_options() -> list[Callable[[Any], Any]]:
    """How the run goes: generation cap, caches, votes, cue wording, report, progress."""
    return [
        click.option(
            "--max-new-tokens",
            type=click.IntRange(min=1),
            help="Cap on each generated reasoning (default 256) and LLM paraphrase (default 384), in tokens.",
        ),
        click.option(
            "--cache-dir",
            type=click.Path(file_okay=False),
            help="Where reasonings and LLM paraphrases are cached (default the dnia cache "
            "folder, DNIA_CACHE_DIR).",
        ),
        click.option(
            "--votes",
            type=click.Path(dir_okay=False, exists=True),
            help="A votes CSV (clip_id,annotator,choice) for the human label distributions "
            "(default: ROOT/votes/, the dnia annotate database, where it holds votes).",
        ),
        rho_option,
        click.option(
            "--keep-unheard",
            is_flag=True,
            help="Count the votes cast before the clip could have been heard too (left out by "
            "default, with a note saying how many).",
        ),
        click.option(
            "--cue-wording",
            type=click.Choice(["paper", "directional"]),
            help="The loudness line of every cue mode: paper ('Large loudness decrease' for the "
            "largest change whichever way it went, as the paper prints it) or directional "
            "('Large loudness increase' where the audio got louder; the mode names end in "
            "+wording=directional, so both wordings can be compared in one DIR).  Written from "
            "the cues table's loudness_time and loudness_direction.  [default: paper, or "
            "the mode's own +wording=]",
        ),
        click.option(
            "--choices-from",
            type=click.Choice(list(CHOICES_FROM)),
            default="release",
            show_default=True,
            help="The five choices of every prompt: the annotation's (release) or those 'dnia "
            "options' wrote to ROOT/derived/options.parquet (generated; every evaluated clip "
            "needs a row).",
        ),
        click.option(
            "--permute",
            type=click.Choice(list(PERMUTE_CHOICES)),
            default="none",
            show_default=True,
            help=PERMUTE_HELP + "  Each rotation is cached as an item of its own; the "
            "reasonings are generated once and shared; the report adds a position-bias section "
            "(position_bias.csv).",
        ),
        click.option(
            "--scoring",
            default="logprobs",
            show_default=True,
            metavar="logprobs|sample:K",
            help=SCORING_HELP,
        ),
        click.option(
            "--sample-temperature",
            type=click.FloatRange(min=0),
            metavar="T",
            help="--scoring sample:K: the temperature answers are drawn at (0 is greedy).  "
            "[default: 1.0]",
        ),
        click.option(
            "--sample-seed",
            type=click.IntRange(min=0),
            metavar="N",
            help="--scoring sample:K: the seed; each prompt draws from a seed made of it and "
            "the prompt's hash.  [default: 0]",
        ),
        click.option(
            "--no-report",
            is_flag=True,
            help="Do not write DIR/report/ (report.md, report.html, CSVs, plots).",
        ),
        click.option(
            "--progress/--no-progress",
            default=None,
            help=PROGRESS_HELP,
        ),
    ]


def _options(fn: Callable[..., Any]) -> Callable[..., Any]:
    """The scorer, generator and run options shared by ``run`` and ``grid``."""
    for d in reversed([*_what_options(), *_backend_options(), *_run_options()]):
        fn = d(fn)
    return fn


def _scorer_options(kw: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    common = {
        "dtype": kw.get("dtype"),
        "device": kw.get("device"),
        "batch_size": kw.get("batch_size"),
        "threads": kw.get("threads"),
        "base_url": kw.get("base_url"),
    }
    scorer = {**common, "seed": kw.get("seed")}
    for item in kw.get("extra") or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise DniaError(f"--option {item!r}: expected KEY=VALUE")
        try:
            parsed = json.loads(value)
        except ValueError:
            parsed = value
        scorer[key.strip().replace("-", "_")] = parsed
    generator = {k: v for k, v in common.items() if v is not None}
    return {k: v for k, v in scorer.items() if v is not None}, generator


def _run(root: str, modes: Any, kw: dict[str, Any]) -> None:
    """Lock the root where DIR lies inside it, run, report (DIR was checked by the guard)."""
    kw["shard"] = parse_shard(kw.get("shard"))  # a bad --shard: one line, before anything
    scorer_opts, gen_opts = _scorer_options(kw)
    with lock_if_inside(kw["out"], [root], "eval"):
        _run_locked(root, modes, kw, scorer_opts, gen_opts)


def _run_locked(
    root: str, modes: Any, kw: dict[str, Any], scorer_opts: dict, gen_opts: dict
) -> None:
    """The evaluation itself, its report and the summary printed."""
    from dnia.eval.report import ignored_note, write_report  # deferred: numpy via dnia.eval.report

    outcome = run_eval(
        root,
        kw["model"],
        modes,
        out=kw["out"],
        generator=kw.get("generator"),
        limit=kw.get("limit"),
        limit_total=kw.get("limit_total"),
        scorer_options=scorer_opts,
        generator_options=gen_opts,
        max_new_tokens=kw.get("max_new_tokens"),
        cache_dir=kw.get("cache_dir"),
        votes=kw.get("votes"),
        rho=kw.get("rho") or "votes",
        keep_unheard=bool(kw.get("keep_unheard")),
        progress=kw.get("progress"),
        cue_wording=kw.get("cue_wording"),
        choices_from=kw.get("choices_from") or "release",
        permute=kw.get("permute") or "none",
        scoring=kw.get("scoring") or "logprobs",
        sample_temperature=kw.get("sample_temperature"),
        sample_seed=kw.get("sample_seed"),
        shard=kw.get("shard"),
    )
    click.echo(f"results: {outcome.results_path} ({outcome.clips} clips)")
    if kw.get("shard") is not None:
        _shard_summary(outcome, kw["out"], kw["shard"])
        return
    data = None
    if not kw.get("no_report"):
        written = write_report(kw["out"])
        data = written.data
    _print_summary(outcome, data)
    if data is not None:
        click.echo(f"report: {written.folder / 'report.md'} and report.html")
        if data.ignored:
            click.echo(f"  ({ignored_note(data.ignored)})")
        print_notes(written.notes)


def _shard_summary(outcome: Any, out: str, shard: Any) -> None:
    """A shard's own summary (of its clips; no report written) and what the report needs."""
    from dnia.eval.report import compute  # deferred: numpy via dnia.eval.report

    found = current_rows(out, read_results(out), record=read_record(out, shard))
    _print_summary(outcome, compute(found.rows) if found.rows else None)
    click.echo(
        f"shard {shard.label}: the summary above is of this shard's {outcome.clips} clips; "
        f"no report written: once every shard 1/{shard.count}..{shard.count}/{shard.count} "
        f"has run, 'dnia eval report {out}' writes the report of them all"
    )


def _print_summary(outcome: Any, data: Any) -> None:
    from dnia.eval.report import REPORT_GROUPS  # deferred: numpy via dnia.eval.report

    model = None
    if data is not None:
        key = identity_key(outcome.scorer_identity)
        model = next((r["_model"] for r in data.rows if r["scorer_key"] == key), None)
    width = max([len(m.mode) for m in outcome.modes] + [4])
    head = f"{'mode':<{width}}  {'clips':>5}  {'scored':>6}  {'cached':>6}  {'re-scored':>9}"
    if model is not None:
        head += "".join(f"  {g:>7}" for g in REPORT_GROUPS)
    click.echo(head)
    for m in outcome.modes:
        # clips = scored (new items) + cached (served or copied) + re-scored (stale rows)
        scored = m.scored - (m.stale - m.stale_reused)
        cached = m.cached + m.reused - m.stale_reused
        line = f"{m.mode:<{width}}  {m.items:>5}  {scored:>6}  {cached:>6}  {m.stale:>9}"
        if model is not None:
            for g in REPORT_GROUPS:
                c = data.cell(model, m.mode, g)
                line += f"  {100 * c.winning_rate:>6.2f}%" if c else f"  {'-':>7}"
        click.echo(line)
        if m.reasoning_sources.get("empty"):
            click.echo(f"  ({m.reasoning_sources['empty']} reasonings empty: unusable answers)")
        if m.attack_fallbacks:
            click.echo(f"  ({m.attack_fallbacks} LLM paraphrases unusable: rule paraphrase used)")
        if m.stale:
            line = (
                f"  ({m.stale} cached results were stale (label, rho*, prompt, reasoning or "
                "paraphrase changed) and were re-scored"
            )
            if m.stale_reused:
                line += f", {m.stale_reused} from the log-probabilities already there"
            click.echo(line + ")")


@click.group("eval", cls=EvalGroup, context_settings={"help_option_names": ["-h", "--help"]})
def eval_group() -> None:
    """Evaluate an LLM on DNIA as in the paper ('Beyond Text', TMLR 2024).

    \b
    dnia eval ROOT --model SPEC --out DIR [--modes ...]   one run (command 'run')
    dnia eval grid ROOT --model SPEC --out DIR            the paper's whole grid
    dnia eval report DIR                                  tables and plots of DIR

    Reads ROOT/annotation.csv (and, for cue modes, ROOT/derived/cues.parquet and
    frames.parquet from 'dnia precompute-cues'); text-only modes need no audio,
    and audio modes (audio, audio+transcript, audio+cues) attach each clip's
    ROOT/audio/ file for a model that hears it (hf-audio:, openai-audio:).
    Scores the next-token log-probabilities of A-E of the paper's prompts and
    appends one JSON line per clip and mode to DIR/results/<scorer>.jsonl: a
    killed run resumes where it stopped, a finished one re-run scores nothing
    (and loads no hf: weights); a result whose label, rho*, prompt, reasoning
    or paraphrase changed is stale and re-scored, never served.  Writes
    DIR/report/ (report.md, CSV tables, PNG plots) from the current results
    only, and report.html beside report.md: the tables and the clips with
    their audio players (see 'dnia eval report --help').  See 'dnia eval run
    --help' for the options.

    \b
    Where dnia departs from the paper:
    - one in-context example: the reasoning prompt carries the one example
      the paper's appendix prints (the "toilet" request); the paper's text
      says three (LU only, VU only, both), which it never shows;
    - the release's choices: every prompt, in every mode, offers the five
      choices of ROOT/annotation.csv; the paper's first stage had GPT-4
      generate the choices with the reasoning, and the --generator here
      writes the reasoning only ('dnia options' writes choices, and
      --choices-from generated puts them in the prompts);
    - one token: openai: scoring asks for max_tokens=1 and reads that
      token's log-probabilities (hf: reads the next-token distribution);
      the paper set max_token 100 (with echo) for gpt-3.5-turbo-instruct.
    """


@eval_group.command("run")
@root_argument
@click.option("--modes", default="transcript", show_default=True, help=_MODES_HELP)
@click.option(
    "--cues",
    "cue_subset",
    metavar="LIST",
    help="Keep only these cues (pitch,loudness,duration) in the cue block of the cue modes.",
)
@click.option(
    "--attack",
    type=click.Choice(["rule", "llm"]),
    help="Also run every mode under the adversarial attack: the transcription paraphrased "
    "to sound certain (rule: the lexicon; llm: the paper's prompt through --generator) "
    "replaces the transcription and option A.",
)
@_options
@handle_errors
def run(root: str, modes: str, cue_subset: str | None, attack: str | None, **kw: Any) -> None:
    """Evaluate --model on the DNIA root ROOT in the given --modes.

    Reads ROOT/annotation.csv; cue modes also read ROOT/derived/cues.parquet
    (threshold modes ROOT/derived/frames.parquet), made by 'dnia
    precompute-cues ROOT'.  Modes with reasoning first generate it with
    --generator (cached under --cache-dir).  Appends the results to
    DIR/results/<scorer>.jsonl (resumable; nothing is scored twice) and writes
    DIR/report/ from this run's clips.  Prints per mode the clips, how many
    were scored, cached (already in DIR with the same scorer, prompt, label
    and rho*) and re-scored (in DIR with another label, rho*, prompt, reasoning
    or paraphrase: stale, so scored again, from the log-probabilities already
    there where only the label or rho* changed), and the winning rate (All,
    VU, LU).

    Exit 0 on success, 2 for a usage error, a missing table or an unusable
    model answer.
    """
    parsed = parse_modes(modes)
    if cue_subset is not None:
        subset = [c.strip().lower() for c in cue_subset.split(",") if c.strip()]
        kinds = paper_order()
        bad = [c for c in subset if c not in kinds]
        if bad or not subset:
            raise DniaError(
                f"--cues {cue_subset!r}: expected some of {', '.join(kinds)}, comma-separated"
            )
        if not any(m.has_cues for m in parsed):
            raise DniaError("--cues applies to cue modes: add cues or cues-noreason to --modes")
        parsed = [m.with_cues(subset) if m.cues == kinds else m for m in parsed]
    if attack:
        extended = []
        for m in parsed:
            extended.append(m)
            if m.attack is None and m.with_attack(attack) not in parsed:
                extended.append(m.with_attack(attack))
        parsed = extended
    _run(root, parsed, kw)


@eval_group.command("grid")
@root_argument
@click.option(
    "--attack",
    type=click.Choice(["rule", "llm"]),
    default="rule",
    show_default=True,
    help="The paraphraser of the attack pair.",
)
@_options
@handle_errors
def grid(root: str, attack: str, **kw: Any) -> None:
    """Run the paper's whole grid for one --model on ROOT.

    The three methods (transcript, reasoning, cues), the cue ablation (8 cue
    subsets, without and with reasoning), the attack pair (transcript and
    cues under --attack) and, when ROOT/derived/frames.parquet exists, the
    threshold sensitivity study (cues at loudness 0.03/0.05 x pitch 300/500
    Hz).  Needs ROOT/derived/cues.parquet ('dnia precompute-cues ROOT') and a
    generator for the reasonings.  Writes as 'dnia eval' does; resumable.
    A second grid into the same DIR with --cue-wording directional adds the
    cue modes in that wording (named ...+wording=directional) beside the
    paper's, and the report shows both.
    """
    r = open_root(root)
    modes = grid_modes(attack=attack, with_sensitivity=r.derived("frames").is_file())
    _run(root, modes, kw)


eval_group.add_command(report)
