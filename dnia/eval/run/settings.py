"""The settings of a run besides its root, model, modes and output folder (:class:`EvalSettings`).

``run_eval(root, model, modes, out=..., settings=EvalSettings(limit=2))`` and
``run_eval(root, model, modes, out=..., limit=2)`` are the same call, as
faster-whisper's ``TranscriptionOptions`` stands behind ``transcribe``'s
keywords.  None of these fields enters a result's cache key directly: a row is
keyed by what it was computed from (:func:`dnia.eval.results.item_sha256`: the
prompt, label, rho*, reasoning, paraphrase, audio), so ``cache_dir``,
``limit``, ``shard``, ``progress`` or ``chunk_size`` never make a scored item
stale (a sharded run's rows equal the unsharded run's).
``scoring`` is the one exception: a row of ``sample:K`` carries its settings
(K, temperature, seed, alpha) as an input, ``scoring``, hashed into its key;
rows of the default ``logprobs`` carry none and hash as before.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

#: Prompts scored and appended together (a kill loses at most one chunk).
CHUNK_SIZE = 32


@dataclass(frozen=True)
class EvalSettings:
    """Everything :func:`dnia.eval.run.runner.run_eval` takes besides root, model, modes, out.

    Attributes
    ----------
    generator:
        A generator spec or object for modes with reasoning and the LLM
        attack; default the model's spec (a baseline cannot generate).
    limit:
        Keep the first ``limit`` clips of each LU/VU group, in annotation
        order (the clips lm-eval's ``--limit`` takes from the tasks of
        ``dnia export --format lm-eval``).
    limit_total:
        Keep the first ``limit_total`` clips of the annotation (exclusive
        with ``limit``).
    scorer_options, generator_options:
        Options for :func:`dnia.eval.scorers.load_scorer` /
        :func:`~dnia.eval.scorers.load_generator` (``dtype``, ``device``,
        ``batch_size``, ``base_url``, ...).
    max_new_tokens:
        Cap on generated reasonings and paraphrases, in tokens (default
        :data:`dnia.eval.reasoning.MAX_NEW_TOKENS` and
        :data:`dnia.eval.attack.MAX_NEW_TOKENS`).
    cache_dir:
        Where reasonings and LLM paraphrases are cached (``reasoning/`` and
        ``attack/`` inside it); default ``dnia.paths.cache_dir()``.
    votes:
        A votes CSV (``clip_id,annotator,choice``) for rho*; default the
        root's own votes (``ROOT/votes/``, :mod:`dnia.annotate.evidence`).
    chunk_size:
        Prompts per scorer call and per append.
    progress:
        Show progress bars (default: when stderr is a terminal).
    cue_wording:
        ``"paper"`` or ``"directional"``: the wording of the loudness line of
        every cue mode (:meth:`Mode.with_wording`; the mode names say it);
        ``None`` keeps each mode's own (the paper's unless its name has
        ``+wording=directional``).
    rho:
        How votes become rho*: ``"votes"`` (normalised counts) or
        ``"dawid-skene"`` (the Dawid-Skene posterior; needs votes).
    keep_unheard:
        Count the votes cast before the clip could have been heard too (left
        out by default, named on stderr: :func:`dnia.labels.tally_votes`).
    choices_from:
        ``"release"``: every prompt offers the annotation's five choices;
        ``"generated"``: those of ``ROOT/derived/options.parquet`` (``dnia
        options``), in the prompts and so in each item's prompt hash.
    permute:
        The position-bias control (:mod:`dnia.prompting.rotations`):
        ``"none"`` (the paper's order only), ``"cyclic"`` (the 4 rotations of
        A-D, E kept last) or ``"all"`` (the 5 rotations of A-E).  Every
        rotation is an item of its own (its row keyed by it); the paper's
        order is the plain item, so rows of ``"none"`` serve every permute.
    scoring:
        How rho is read (:mod:`dnia.eval.sampling`): ``"logprobs"`` (the
        paper's protocol: the next-token log-probabilities of A-E) or
        ``"sample:K"`` (K answers drawn and counted, for a model without
        log-probabilities).  A sampled row has its settings as an input
        (``scoring``), so it is keyed by them; ``logprobs`` rows have none and
        hash as before.
    sample_temperature, sample_seed:
        The temperature and seed of ``sample:K`` (default 1.0 and 0; ``None``
        for those defaults); given with ``logprobs``, an error.
    shard:
        ``(I, N)``, ``"I/N"`` or a :class:`dnia.eval.shards.Shard`: score
        only the I-th of N disjoint parts of the clips (sha256 of the clip id
        mod N), taken after ``limit``/``limit_total``; its results, run record
        and generations go to files of its own (:mod:`dnia.eval.shards`).
        Not an input of any row.

    """

    generator: str | Any | None = None
    limit: int | None = None
    limit_total: int | None = None
    scorer_options: Mapping[str, Any] | None = None
    generator_options: Mapping[str, Any] | None = None
    max_new_tokens: int | None = None
    cache_dir: str | Path | None = None
    votes: str | Path | None = None
    chunk_size: int = CHUNK_SIZE
    progress: bool | None = None
    cue_wording: str | None = None
    rho: str = "votes"
    choices_from: str = "release"
    keep_unheard: bool = False
    permute: str = "none"
    scoring: str = "logprobs"
    sample_temperature: float | None = None
    sample_seed: int | None = None
    shard: Any = None

    def with_keywords(self, keywords: Mapping[str, Any]) -> EvalSettings:
        """These settings with ``keywords`` (names of fields) replaced; an unknown name is a
        :class:`TypeError` naming it and the known ones."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(keywords) - known)
        if unknown:
            raise TypeError(
                f"run_eval() got unexpected keyword argument(s) {', '.join(unknown)}; "
                f"expected settings among {', '.join(sorted(known))}"
            )
        return replace(self, **keywords)
