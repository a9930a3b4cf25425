"""Stage 1's attempts for every clip: the greedy answer, then sampled retries, each cached.

:func:`generate_attempts` runs a generator over the clips' prompts through
the generation cache (:mod:`dnia.eval.gencache`), in batches, each answer
put through :func:`dnia.eval.options.checks.check_answer`; a set that fails
is tried again at the retry temperature with seeds 1, 2, ... until it passes
or the retries are spent (:func:`dnia.eval.options.generate.generate_options`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.eval.append_log import iter_batches
from dnia.eval.gencache import GenerationCache, generation_hash
from dnia.eval.options.checks import (
    AnswerRejected,
    ExtraCheck,
    OptionSet,
    check_answer,
    option_warnings,
)
from dnia.eval.options.outcome import Attempt, ClipOptions
from dnia.eval.options.schema import schema_json
from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT
from dnia.progress import progress_bar
from dnia.prompting.prompts import prompt_sha256


def request_hash(prompt: str, schema: Mapping[str, Any], max_new_tokens: int, t: float, s: int):
    key = f"{prompt}\x00schema={schema_json(schema)}\x00temperature={t!r}\x00seed={s}"
    return generation_hash(GENERATION_SYSTEM_PROMPT, key, max_new_tokens)


@dataclass
class Stage:
    """What the attempts of one run share."""

    generator: Any
    schema: dict[str, Any]
    max_new_tokens: int
    extra_checks: Sequence[ExtraCheck]
    transcriptions: Mapping[str, str]
    cache: GenerationCache
    force: bool
    batch_size: int
    progress: bool | None
    generated: int = 0
    cached: int = 0

    def attempt(
        self, requests: Sequence[tuple[str, str]], temperature: float, seed: int
    ) -> dict[str, Attempt]:
        """One attempt for each ``(clip_id, prompt)``: from the cache, or generated and cached."""
        out: dict[str, Attempt] = {}
        todo = []
        for clip_id, prompt in requests:
            h = request_hash(prompt, self.schema, self.max_new_tokens, temperature, seed)
            hit = None if self.force else self.cache.get(clip_id, h)
            if hit is not None:
                self.cached += 1
                out[clip_id] = self._judge(temperature, seed, h, hit, None)
            else:
                todo.append((clip_id, prompt, h))
        desc = "options" if temperature == 0 else f"options retry {seed}"
        with progress_bar(total=len(todo), desc=desc, unit="clip", enabled=self.progress) as bar:
            for batch in iter_batches(todo, self.batch_size):
                t0 = time.perf_counter()
                answers = self.generator.generate_json(
                    [p for _, p, _ in batch],
                    system=GENERATION_SYSTEM_PROMPT,
                    schema=self.schema,
                    max_new_tokens=self.max_new_tokens,
                    temperature=temperature,
                    seed=seed,
                )
                share = (time.perf_counter() - t0) / len(batch)
                if len(answers) != len(batch):
                    raise DniaError(
                        f"{getattr(self.generator, 'spec', 'generator')}: returned "
                        f"{len(answers)} answers for {len(batch)} prompts"
                    )
                self.cache.put([(c, h, str(a)) for (c, _, h), a in zip(batch, answers)])
                self.generated += len(batch)
                for (c, _, h), a in zip(batch, answers):
                    out[c] = self._judge(temperature, seed, h, str(a), share)
                bar.update(len(batch))
        return out

    def _judge(self, t: float, s: int, h: str, output: str, seconds: float | None) -> Attempt:
        try:
            self._check(output)
            reason = None
        except AnswerRejected as exc:
            reason = str(exc)
        return Attempt(t, s, h, output, reason, seconds)

    def _check(self, output: str) -> OptionSet:
        return check_answer(output, self.extra_checks)

    def outcome(self, clip_id: str, prompt: str, attempts: Sequence[Attempt]) -> ClipOptions:
        """The clip's outcome from its attempts (the last one decides)."""
        ph = prompt_sha256(f"{GENERATION_SYSTEM_PROMPT}\x00{prompt}")
        last = attempts[-1]
        if last.reason is not None:
            return ClipOptions(clip_id, ph, tuple(attempts))
        checked = self._check(last.output)
        props = self.schema.get("properties", {})
        limits = (
            props.get("Reasoning", {}).get("maxLength", 10**9),
            props.get("Answer", {}).get("properties", {}).get("A", {}).get("maxLength", 10**9),
        )
        warnings = option_warnings(checked, self.transcriptions[clip_id], max_chars=limits)
        return ClipOptions(clip_id, ph, tuple(attempts), checked, tuple(warnings))


def run_attempts(
    stage: Stage, requests: Sequence[tuple[str, str]], retries: int, temperature: float
) -> list[ClipOptions]:
    """Greedy for every clip, then up to ``retries`` sampled attempts for the clips still failing."""
    attempts: dict[str, list[Attempt]] = {c: [] for c, _ in requests}
    pending = list(requests)
    for round_ in range(retries + 1):
        if not pending:
            break
        t, seed = (0.0, 0) if round_ == 0 else (temperature, round_)
        for clip_id, a in stage.attempt(pending, t, seed).items():
            attempts[clip_id].append(a)
        pending = [(c, p) for c, p in pending if attempts[c][-1].reason is not None]
    return [stage.outcome(c, p, attempts[c]) for c, p in requests]


def generate_attempts(
    gen: Any,
    records: Sequence[Any],
    requests: Sequence[Any],
    settings: tuple[Mapping[str, Any], int, tuple[ExtraCheck, ...], bool, int, bool | None],
    cache_dir: Path,
    retries: int,
    retry_temperature: float,
) -> tuple[dict[str, Any], list[ClipOptions], Stage]:
    """Every clip's attempts through the generation cache: the generator's identity (with its
    decoder), the clips' outcomes and the stage (its counts).  ``settings``: schema, token
    cap, extra checks, force, batch size, progress."""
    schema, cap, checks, force, batch_size, progress = settings
    identity = {**gen.identity(), **gen.json_decoder()}
    with GenerationCache(cache_dir, identity, "options stage") as cache:
        stage = Stage(
            gen,
            schema,
            cap,
            checks,
            {rec.clip_id: rec.transcription for rec in records},
            cache,
            force,
            batch_size,
            progress,
        )
        clips = run_attempts(stage, requests, retries, retry_temperature)
    return identity, clips, stage
