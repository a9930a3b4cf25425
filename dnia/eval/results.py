"""Per-item evaluation results in JSONL: the record of a run and its resumable cache.

One file per scorer under the output folder, ``DIR/results/<scorer>.jsonl``
(``<scorer>`` is the model name made file-safe plus the first 10 hex digits
of :func:`identity_key`), one JSON object per line and per (clip, mode,
inputs):

``clip_id``, ``mode``, ``prompt_sha256``
    The item, and the sha256 of the exact prompt text scored.
``logprobs``
    The five natural-log probabilities of " A".." E" the scorer returned.
``rho``, ``pick``, ``choice``
    Their normalised distribution, its argmax (0 = A) and that letter.
``label``, ``answer``, ``uncertainty``, ``label_distribution``, ``label_source``
    The human label (0-4) and its letter, LU/VU, and rho* with how it was
    made (:mod:`dnia.labels`).
``kl``
    KL(rho || rho*) in nats (the confidence is its inverse: :mod:`dnia.eval.metrics`).
``scorer``, ``scorer_key``, ``spec``
    The scorer's identity (backend, model, revision, dtype, ...: never an API
    key), its hash, and the spec it was loaded from.
``reasoning``, ``reasoning_source``, ``generator``
    For modes with reasoning (or the LLM attack): the reasoning text in the
    prompt, how it was extracted from the generator's answer
    (:data:`dnia.eval.reasoning.SOURCES`), and the generator's identity.
``attack_transcription``, ``attack_fallback``
    For attack modes: the paraphrase that replaced the transcription and
    option A, and ``"rule"`` where the LLM paraphraser's answer was unusable.
``audio_sha256``
    For audio modes: the sha256 of the clip's audio file the scorer heard.
``rotation``
    For the rotations of ``--permute`` other than the paper's order: the
    order the prompt showed the options in (:mod:`dnia.prompting.rotations`,
    ``"BCDAE"`` showed option B at A, ...).  ``logprobs`` are then per letter
    shown, as the scorer returned them, and ``rho``, ``pick``, ``choice`` and
    ``kl`` are per original option (mapped back), so ``pick`` compares with
    ``label`` in every row.
``scoring``, ``sample_counts``, ``unparsed``
    For ``--scoring sample:K`` (:mod:`dnia.eval.sampling`): the method, ``k``,
    temperature, seed, smoothing ``alpha`` and how the backend answered (an
    input of the row); the answers per letter shown and the answers the
    strict parser could not read.  ``logprobs`` are then the natural logs of
    the smoothed counts.  Rows of the default ``logprobs`` have none of them.
``reused_from``
    Present when the log-probabilities were not scored again but copied
    from a row with the same scorer and the same prompt hash: of another mode
    (a threshold study cell whose cue block equals the cues table's, say), or
    of the same item scored against an older label or rho*; that row's mode.

**The cache.**  An item is done when the file has a row with the same
scorer key, mode and clip and the same inputs: the prompt hash and every
field of :data:`INPUT_FIELDS` (the label and rho* it is scored against, the
reasoning and its generator, the attack paraphrase, the audio of an audio
mode: :data:`AUDIO_INPUT_FIELDS`, and the rotation of the options,
:data:`ROTATION_INPUT_FIELDS`, and a sampled row's settings,
:data:`SCORING_INPUT_FIELDS`, all hashed only where present, so text rows
of the paper's order scored by log-probabilities hash as they did before
audio modes, ``--permute`` and ``--scoring`` existed), hashed together by
:func:`item_sha256`; the scorer's options are in its key.  A re-run scores
only the others, so a finished run re-run calls no scorer and a killed run
resumes where it stopped; a row whose inputs changed (a label corrected, a
votes CSV that moves rho*) is stale: it is never served, the item is scored
again (from the same scorer's log-probabilities for the same prompt where the
file has them, since those depend on the prompt alone).  Rows of older
versions carry the same fields, so their hash is computed the same way.
Rows are appended in batches, each batch flushed and fsynced before the next
is scored, so a kill loses at most the batch in flight.  A kill in the middle
of a write leaves a torn last line: :func:`read_rows` drops it and
:meth:`ResultsFile.append` cuts it off before appending, so no item is lost
or duplicated.  A malformed line that is *not* the last is corruption, and
reading stops with an error naming the file and the line.

A (scorer, mode, clip) may have several rows (its label or prompt changed);
which of them the report uses is the run record's business
(:mod:`dnia.eval.run.current`), never the file order.  An exclusive lock on
``<file>.lock`` keeps two runs from appending to one file at once.  A job of
``dnia eval --shard I/N`` writes its own file, ``<scorer>.shard-I-of-N.jsonl``
(:mod:`dnia.eval.shards`); a run finds its items in every file of its
scorer (unsharded and every shard's), so rows are never scored twice.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dnia.eval.append_log import (
    AppendLog,
    canonical_json,
    identity_slug,
    read_log,
)
from dnia.eval.shards import Shard, with_shard

RESULTS_DIR = "results"

#: The fields every result row has (others are optional).
REQUIRED_FIELDS: tuple[str, ...] = (
    "clip_id",
    "mode",
    "prompt_sha256",
    "logprobs",
    "rho",
    "pick",
    "label",
    "uncertainty",
    "scorer",
    "scorer_key",
)


#: The fields of a row that are inputs of its result (besides the scorer, mode, clip and prompt).
INPUT_FIELDS: tuple[str, ...] = (
    "label",
    "answer",
    "uncertainty",
    "label_distribution",
    "label_source",
    "reasoning",
    "reasoning_source",
    "generator",
    "attack_transcription",
    "attack_fallback",
)

#: Inputs hashed only where a row has them (added after rows were written without them).
AUDIO_INPUT_FIELDS: tuple[str, ...] = ("audio_sha256",)

#: The order of the options a row's prompt showed (``--permute``), hashed only where a row
#: has one: rows of the paper's order have none, so they hash as before ``--permute`` existed.
ROTATION_INPUT_FIELDS: tuple[str, ...] = ("rotation",)

#: How rho was read where it was not the default log-probabilities (``--scoring sample:K``:
#: :mod:`dnia.eval.sampling`), hashed only where a row has it, so rows of ``logprobs`` hash
#: as before ``--scoring`` existed.
SCORING_INPUT_FIELDS: tuple[str, ...] = ("scoring",)

#: Every input hashed only where present.
OPTIONAL_INPUT_FIELDS: tuple[str, ...] = (
    *AUDIO_INPUT_FIELDS,
    *ROTATION_INPUT_FIELDS,
    *SCORING_INPUT_FIELDS,
)


def item_sha256(row: Mapping[str, Any]) -> str:
    """The sha256 of a row's inputs: its prompt hash and its :data:`INPUT_FIELDS`.

    An absent field counts as ``null``, so rows of older versions (and rows
    of modes without reasoning or attack) hash like the rows written now.
    """
    inputs = {f: row.get(f) for f in INPUT_FIELDS}
    inputs.update({f: row[f] for f in OPTIONAL_INPUT_FIELDS if row.get(f)})
    inputs["prompt_sha256"] = row["prompt_sha256"]
    return hashlib.sha256(canonical_json(inputs).encode("utf-8")).hexdigest()


def row_key(row: Mapping[str, Any]) -> tuple[str, str, str, str]:
    """``(scorer_key, mode, clip_id, item_sha256)``: what makes a result unique."""
    return (row["scorer_key"], row["mode"], row["clip_id"], item_sha256(row))


class ResultsFile(AppendLog):
    """The results file of one scorer (rows of :data:`REQUIRED_FIELDS`, keyed by :func:`row_key`)."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path, required=REQUIRED_FIELDS, key=row_key, what="dnia eval")


def results_path(
    out_dir: str | Path, identity: Mapping[str, Any], shard: Shard | None = None
) -> Path:
    """Where the results of the scorer with ``identity`` go under ``out_dir`` (those of a
    ``--shard``, a :class:`dnia.eval.shards.Shard`: ``<scorer>.shard-I-of-N.jsonl``)."""
    return with_shard(Path(out_dir) / RESULTS_DIR / f"{identity_slug(identity)}.jsonl", shard)


def results_files(out_dir: str | Path) -> list[Path]:
    """The results files of an output folder, sorted by name."""
    folder = Path(out_dir) / RESULTS_DIR
    return sorted(folder.glob("*.jsonl")) if folder.is_dir() else []


def read_rows(path: str | Path, required: Sequence[str] = REQUIRED_FIELDS) -> list[dict]:
    """Every row of a results file, in file order (:func:`dnia.eval.append_log.read_log`)."""
    return read_log(path, required)


def read_results(out_dir: str | Path) -> list[dict]:
    """Every row of every results file of ``out_dir`` (see :func:`read_rows`)."""
    rows: list[dict] = []
    for path in results_files(out_dir):
        rows.extend(read_rows(path))
    return rows
