"""Cached generation: a generator's answers, kept per clip, generator and prompt hash.

The reasoning stage (:mod:`dnia.eval.reasoning`) and the LLM paraphraser of
the attack (:mod:`dnia.eval.attack`) ask a generator for text; each answer is
stored in a JSONL file, ``<folder>/<generator>.jsonl`` (``<generator>``: the
generator's model name made file-safe plus the first 10 hex digits of the
hash of its identity), one line per answer::

    {"clip_id": ..., "prompt_sha256": ..., "generator_key": ..., "generator": {...},
     "output": "..."}

``prompt_sha256`` hashes the system prompt, the prompt and ``max_new_tokens``
together, so a changed prompt (another cue subset, an attacked transcript) is
generated again and an unchanged one never is.  Appends are flushed and
fsynced per batch and a torn last line is dropped (as in
:mod:`dnia.eval.results`), so a killed stage resumes without losing or
repeating an answer.

**Shards.**  A job of ``dnia eval --shard I/N`` appends to its own file,
``<folder>/<generator>.shard-I-of-N.jsonl`` (:mod:`dnia.eval.shards`),
under its own lock, so N jobs sharing one cache folder (on one machine or on
an NFS mount, where an flock may not hold across hosts) never append to one
file.  Every cache reads the answers of the generator's other files too
(unsharded and every shard's), as they are when it opens: a line another job
is still writing is torn, and left out (it is generated again only where this
job needs it, which a shard's disjoint clips never do).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.eval.append_log import AppendLog, identity_key, identity_slug, iter_batches, read_log
from dnia.eval.shards import Shard, scorer_files, with_shard
from dnia.progress import progress_bar
from dnia.prompting.prompts import prompt_sha256

_FIELDS = ("clip_id", "prompt_sha256", "generator_key", "output")


def _key(row: Mapping[str, Any]) -> tuple[str, str, str]:
    return (row["generator_key"], row["clip_id"], row["prompt_sha256"])


def generation_hash(system: str | None, prompt: str, max_new_tokens: int) -> str:
    """The cache key of one generation request."""
    return prompt_sha256(f"{system or ''}\x00{prompt}\x00max_new_tokens={max_new_tokens}")


class GenerationCache(AppendLog):
    """The answers of one generator in one folder (see the module docstring)."""

    def __init__(
        self,
        folder: str | Path,
        identity: Mapping[str, Any],
        what: str,
        shard: Shard | None = None,
    ) -> None:
        self.identity = dict(identity)
        self.generator_key = identity_key(identity)
        self._latest: dict[tuple[str, str], str] = {}
        super().__init__(
            with_shard(Path(folder) / f"{identity_slug(identity)}.jsonl", shard),
            required=_FIELDS,
            key=_key,
            what=what,
        )

    def __enter__(self) -> GenerationCache:
        super().__enter__()
        others = [r for p in scorer_files(self.path)[1:] for r in read_log(p, _FIELDS)]
        self._latest = {
            (r["clip_id"], r["prompt_sha256"]): r["output"]
            for r in [*others, *self.rows]
            if r["generator_key"] == self.generator_key
        }
        return self

    def get(self, clip_id: str, prompt_hash: str) -> str | None:
        """The cached answer of a clip for a request hash, if any."""
        return self._latest.get((clip_id, prompt_hash))

    def put(self, entries: Sequence[tuple[str, str, str]]) -> None:
        """Append ``(clip_id, prompt_hash, output)`` entries (flushed and fsynced)."""
        rows = []
        for clip_id, h, output in entries:
            self._latest[(clip_id, h)] = output
            rows.append(
                {
                    "clip_id": clip_id,
                    "prompt_sha256": h,
                    "generator_key": self.generator_key,
                    "generator": self.identity,
                    "output": output,
                }
            )
        self.append(rows)


def generate_cached(
    requests: Sequence[tuple[str, str]],
    generator: Any,
    *,
    system: str | None,
    folder: str | Path,
    max_new_tokens: int,
    batch_size: int = 8,
    progress: bool | None = None,
    desc: str = "generating",
    what: str = "generation stage",
    shard: Shard | None = None,
) -> dict[str, tuple[str, str]]:
    """Answers to ``(clip_id, prompt)`` requests, from the cache or the generator.

    Parameters
    ----------
    requests:
        One prompt per clip (a clip id appears once).
    generator:
        A :class:`dnia.eval.scorers.base.Generator`.
    system:
        The system prompt given to every request.
    folder:
        The cache folder.
    max_new_tokens:
        Cap on each answer, in tokens.
    batch_size:
        Prompts per ``generate`` call; each batch is stored before the next.
    progress:
        Show a progress bar (default: when stderr is a terminal).
    shard:
        The shard of ``dnia eval --shard`` this job is: its answers go to its
        own file (see the module docstring).

    Returns
    -------
    dict
        ``clip_id -> (output, request hash)``.

    Raises
    ------
    DniaError
        For a non-positive ``max_new_tokens`` or ``batch_size``, a clip asked
        twice, or a generator that returns another number of answers.
    """
    _check_requests(requests, max_new_tokens, batch_size)
    out: dict[str, tuple[str, str]] = {}
    todo: list[tuple[str, str, str]] = []
    with GenerationCache(folder, generator.identity(), what, shard) as cache:
        for clip_id, prompt in requests:
            h = generation_hash(system, prompt, max_new_tokens)
            hit = cache.get(clip_id, h)
            if hit is not None:
                out[clip_id] = (hit, h)
            else:
                todo.append((clip_id, prompt, h))
        bar = progress_bar(total=len(todo), desc=desc, unit="clip", enabled=progress)
        try:
            for batch in iter_batches(todo, batch_size):
                entries = _generate_batch(batch, generator, system, max_new_tokens)
                cache.put(entries)
                for c, h, a in entries:
                    out[c] = (a, h)
                bar.update(len(batch))
        finally:
            bar.close()
    return out


def _check_requests(
    requests: Sequence[tuple[str, str]], max_new_tokens: int, batch_size: int
) -> None:
    """Raise the :func:`generate_cached` errors that need no generator."""
    if max_new_tokens < 1:
        raise DniaError(f"max_new_tokens must be positive, got {max_new_tokens}")
    if batch_size < 1:
        raise DniaError(f"batch size must be positive, got {batch_size}")
    ids = [c for c, _ in requests]
    if len(set(ids)) != len(ids):
        raise DniaError("generate_cached: a clip is asked twice")


def _generate_batch(
    batch: Sequence[tuple[str, str, str]], generator: Any, system: str | None, max_new_tokens: int
) -> list[tuple[str, str, str]]:
    """``(clip_id, request hash, answer)`` of one batch of ``(clip_id, prompt, hash)``."""
    answers = generator.generate(
        [p for _, p, _ in batch], system=system, max_new_tokens=max_new_tokens
    )
    if len(answers) != len(batch):
        raise DniaError(
            f"{getattr(generator, 'spec', 'generator')}: returned {len(answers)} "
            f"answers for {len(batch)} prompts"
        )
    return [(c, h, str(a)) for (c, _, h), a in zip(batch, answers)]
