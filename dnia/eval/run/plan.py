"""The plan of a run: what every mode shares (:class:`Run`), the rows already written
(:class:`Earlier`), and each mode's items sorted into cached, copied and to score
(:func:`plan_mode`, :class:`Todo`, :func:`by_clips`), with the generation stages
(attack paraphrases, reasonings) that come before the prompts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia import __version__
from dnia.errors import DniaError
from dnia.eval import attack as attack_mod
from dnia.eval import reasoning as reasoning_mod
from dnia.eval.append_log import canonical_json, identity_key
from dnia.eval.results import (
    INPUT_FIELDS,
    OPTIONAL_INPUT_FIELDS,
    ResultsFile,
    item_sha256,
)
from dnia.eval.run.current import RunInfo, clip_fingerprint
from dnia.eval.run.outcome import ModeOutcome
from dnia.eval.sampling import SAMPLE_FIELDS, SampleScoring
from dnia.eval.shards import Shard
from dnia.prompting.cue_texts import CueTexts
from dnia.prompting.destination import destination
from dnia.prompting.modes import (
    Mode,
)
from dnia.prompting.prompts import prompt_sha256
from dnia.prompting.rotations import IDENTITY, rotations, to_options
from dnia.vocabulary import LETTERS

# --- the run --------------------------------------------------------------------------------


def row_inputs(label_row: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """An item's inputs besides its prompt (:data:`dnia.eval.results.INPUT_FIELDS`), as JSON reads them back."""
    inputs = {
        "label": int(label_row["label"]),
        "answer": label_row["answer"],
        "uncertainty": label_row["uncertainty"],
        "label_distribution": [float(x) for x in label_row["label_distribution"]],
        "label_source": label_row["label_source"],
    }
    inputs.update(
        {k: v for k, v in extra.items() if k in INPUT_FIELDS or k in OPTIONAL_INPUT_FIELDS}
    )
    # Through JSON and back, so the hash of these inputs equals the hash of the row read later.
    return json.loads(canonical_json(inputs))


@dataclass
class Scoring:
    """The scorer of a run: the object, its spec and identity, and whether scores may be copied.

    ``per_item``: the scores depend on the clip and mode (``baseline:random``), not
    on the prompt alone, so they are never copied to another item.
    """

    scorer: Any
    spec: str
    identity: dict[str, Any]
    key: str
    per_item: bool

    @classmethod
    def of(cls, scorer: Any, spec: str) -> Scoring:
        identity = scorer.identity()
        per_item = bool(getattr(scorer, "scores_depend_on_item", False))
        return cls(scorer, spec, identity, identity_key(identity), per_item)

    def reuse_key(
        self,
        prompt_hash: str,
        mode_name: str,
        clip_id: str,
        audio_sha256: str | None = None,
        method: Mapping[str, Any] | None = None,
    ) -> tuple[str, ...]:
        """What a row must share with an item to lend it its log-probabilities (the audio
        heard too, for audio modes; the sampling settings, ``method``, for a sampled row:
        a sampled row never lends to a scored one, nor the other way)."""
        key = (prompt_hash, mode_name, clip_id) if self.per_item else (prompt_hash,)
        key = (*key, audio_sha256) if audio_sha256 else key
        return (*key, "scoring=" + canonical_json(method)) if method else key

    def row(
        self,
        item: Any,
        logprobs: Sequence[float],
        inputs: Mapping[str, Any],
        prompt_hash: str,
        reused_from: str | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """A results row of this scorer: the item, its log-probabilities, rho, pick and KL.

        ``reused_from`` names the mode whose row lent the log-probabilities;
        ``extra`` are fields added as they are (a sampled row's counts).  Where
        ``inputs`` has a ``rotation``, the log-probabilities are per letter shown and
        rho, the pick and the KL divergence are per original option (mapped back:
        :func:`dnia.prompting.rotations.to_options`).
        """
        from dnia.eval.metrics import kl_divergence, pick, rho  # deferred: numpy

        lp = [float(x) for x in logprobs]
        if len(lp) != len(LETTERS) or any(math.isnan(x) or x == math.inf for x in lp):
            raise DniaError(
                f"{self.spec}: expected five finite log-probabilities for {item.clip_id} "
                f"({item.mode}), got {lp}"
            )
        rotation = inputs.get("rotation")
        by_option = to_options(lp, rotation) if rotation else lp
        dist = rho(by_option)
        k = pick(by_option)
        label_fields = ("label", "answer", "uncertainty", "label_distribution", "label_source")
        row = {
            "clip_id": item.clip_id,
            "mode": item.mode,
            "prompt_sha256": prompt_hash,
            "logprobs": lp,
            "rho": [float(x) for x in dist],
            "pick": int(k),
            "choice": LETTERS[int(k)],
            **{f: inputs[f] for f in label_fields},
            "kl": kl_divergence(dist, inputs["label_distribution"]),
            "scorer": dict(self.identity),
            "scorer_key": self.key,
            "spec": self.spec,
            "toolkit_version": __version__,
        }
        row.update({k: v for k, v in inputs.items() if k not in label_fields})
        row.update(extra or {})
        if reused_from is not None:
            row["reused_from"] = reused_from
        return row


@dataclass(frozen=True)
class Inputs:
    """What a run reads before any model: the clips, their label rows, cue blocks and audio."""

    records: Sequence[Any]
    labels: Mapping[str, Mapping[str, Any]]
    cues: CueTexts
    audio: Mapping[str, Any]


@dataclass
class Run:
    """What every mode of one :func:`run_eval` call shares."""

    out: str | Path
    records: Sequence[Any]
    labels: Mapping[str, Mapping[str, Any]]
    cues: CueTexts
    audio: Mapping[str, Any]
    scoring: Scoring
    gen: Any
    gen_identity: dict[str, Any] | None
    cache_root: Path | None
    max_new_tokens: int | None
    chunk_size: int
    progress: bool | None
    info: RunInfo
    #: ``--permute``'s name and its rotations of the options (the paper's order first)
    permute: str = "none"
    rotations: tuple[str, ...] = (IDENTITY,)
    #: ``--scoring sample:K``'s settings (``None``: the log-probabilities) and the ``scoring``
    #: input of its rows (:mod:`dnia.eval.sampling`)
    sampling: SampleScoring | None = None
    scoring_input: dict[str, Any] | None = None

    @classmethod
    def start(
        cls,
        out: str | Path,
        root: Any,
        inputs: Inputs,
        scoring: Scoring,
        gen: Any,
        cache_dir: str | Path | None,
        max_new_tokens: int | None,
        chunk_size: int,
        progress: bool | None,
        permute: str = "none",
        sampling: SampleScoring | None = None,
        shard: Shard | None = None,
        selection: Sequence[str] = (),
    ) -> Run:
        """A run's shared state, with its run record's clip fingerprints (``root``: an open root;
        ``shard`` and ``selection``: the run's ``--shard`` and the clips before it)."""
        records, labels = inputs.records, inputs.labels
        fingerprints = {rec.clip_id: clip_fingerprint(rec, labels[rec.clip_id]) for rec in records}
        return cls(
            out=out,
            records=records,
            labels=labels,
            cues=inputs.cues,
            audio=inputs.audio,
            scoring=scoring,
            gen=gen,
            gen_identity=gen.identity() if gen is not None else None,
            cache_root=Path(cache_dir) if cache_dir is not None else None,
            max_new_tokens=max_new_tokens,
            chunk_size=chunk_size,
            progress=progress,
            info=RunInfo.new(fingerprints, root.path, shard, selection),
            permute=permute,
            rotations=rotations(permute),
            sampling=sampling,
            scoring_input=_scoring_input(scoring, sampling),
        )


def _scoring_input(scoring: Scoring, sampling: SampleScoring | None) -> dict[str, Any] | None:
    """The ``scoring`` input of a sampled run's rows (``None`` for log-probabilities), as
    JSON reads it back; a scorer that cannot sample stops the run here, before anything."""
    if sampling is None:
        return None
    return json.loads(canonical_json(sampling.input(scoring.scorer.sampling())))


@dataclass
class Earlier:
    """The rows already in the results file of this scorer, as the run reuses them."""

    by_hash: dict[tuple[str, ...], Mapping[str, Any]] = field(default_factory=dict)
    #: (mode, clip, rotation or "", scoring settings or "") of every row of this scorer
    scored_before: set[tuple[str, str, str, str]] = field(default_factory=set)

    @classmethod
    def of(cls, rows: Sequence[Mapping[str, Any]], scoring: Scoring) -> Earlier:
        out = cls()
        for row in rows:
            if row["scorer_key"] == scoring.key:
                out.add(row, scoring)
                out.scored_before.add(
                    (row["mode"], row["clip_id"], row.get("rotation") or "", _method(row))
                )
        return out

    def add(self, row: Mapping[str, Any], scoring: Scoring) -> None:
        """Offer a row's log-probabilities to later items (the first row of a key is kept)."""
        key = scoring.reuse_key(
            row["prompt_sha256"],
            row["mode"],
            row["clip_id"],
            row.get("audio_sha256"),
            row.get("scoring"),
        )
        self.by_hash.setdefault(key, row)


def _method(row: Mapping[str, Any]) -> str:
    """A row's (or an item's inputs') scoring settings as text, ``""`` for log-probabilities."""
    return canonical_json(row["scoring"]) if row.get("scoring") else ""


def attack_paraphrases(
    run: Run, mode: Mode, texts: Mapping[str, str] | None, outcome: ModeOutcome
) -> dict[str, Any] | None:
    """The attack paraphrase of every clip, ``None`` for a mode without an attack."""
    if mode.attack is None:
        return None
    requests = attack_mod.attack_requests(run.records, texts)
    if mode.attack == "rule":
        paraphrases = attack_mod.rule_attack(requests)
    else:
        paraphrases = attack_mod.llm_paraphrase(
            requests,
            run.gen,
            cache_dir=(run.cache_root / attack_mod.CACHE_SUBDIR) if run.cache_root else None,
            max_new_tokens=run.max_new_tokens or attack_mod.MAX_NEW_TOKENS,
            progress=run.progress,
            shard=run.info.shard,
        )
    outcome.attack_fallbacks = sum(1 for p in paraphrases.values() if p.fallback is not None)
    return paraphrases


def mode_reasonings(
    run: Run,
    mode: Mode,
    texts: Mapping[str, str] | None,
    paraphrases: Mapping[str, Any] | None,
    outcome: ModeOutcome,
) -> dict[str, Any] | None:
    """The reasoning of every clip, ``None`` for a mode without reasoning."""
    if not mode.reasoning:
        return None
    found = reasoning_mod.generate_reasonings(
        reasoning_mod.reasoning_requests(run.records, mode, texts, paraphrases),
        run.gen,
        goals={rec.clip_id: destination(rec.transcription) for rec in run.records},
        cache_dir=(run.cache_root / reasoning_mod.CACHE_SUBDIR) if run.cache_root else None,
        max_new_tokens=run.max_new_tokens or reasoning_mod.MAX_NEW_TOKENS,
        progress=run.progress,
        shard=run.info.shard,
        desc=f"reasoning {mode.name}",
    )
    for x in found.values():
        outcome.reasoning_sources[x.source] = outcome.reasoning_sources.get(x.source, 0) + 1
    return found


def item_inputs(
    run: Run,
    mode: Mode,
    item: Any,
    found: Mapping[str, Any] | None,
    paraphrases: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """An item's inputs: its label row, its reasoning, generator and paraphrase (shared by
    every rotation of the clip's options), and its rotation (none for the paper's order)."""
    clip_id = item.clip_id
    extra: dict[str, Any] = {}
    if item.rotation:
        extra["rotation"] = item.rotation
    if found is not None:
        extra["reasoning"] = found[clip_id].text
        extra["reasoning_source"] = found[clip_id].source
    if run.gen_identity is not None and mode.needs_model_output:
        extra["generator"] = run.gen_identity
    if paraphrases is not None:
        p = paraphrases[clip_id]
        extra["attack_transcription"] = p.transcription
        extra["attack_fallback"] = p.fallback
    if mode.has_audio:
        extra["audio_sha256"] = run.audio[clip_id].sha256
    if run.scoring_input is not None:
        extra["scoring"] = run.scoring_input
    return row_inputs(run.labels[clip_id], extra)


def plan_mode(
    run: Run,
    mode: Mode,
    items: Sequence[Any],
    found: Mapping[str, Any] | None,
    paraphrases: Mapping[str, Any] | None,
    results: ResultsFile,
    earlier: Earlier,
    outcome: ModeOutcome,
) -> tuple[list[Todo], list[dict[str, Any]], dict[str, str]]:
    """Sort a mode's items: served as they are, copied from a row of the same prompt, or to score.

    Returns ``(todo, copies, done)``: the items to score, the copied rows,
    and ``rotation -> clip_id -> item hash`` of every item (the paper's order
    under :data:`dnia.prompting.rotations.IDENTITY`).
    """
    scoring = run.scoring
    todo: list[Todo] = []
    copies: list[dict[str, Any]] = []
    done: dict[str, dict[str, str]] = {}
    for item in items:
        h = prompt_sha256(item.prompt)
        inputs = item_inputs(run, mode, item, found, paraphrases)
        sha = item_sha256({**inputs, "prompt_sha256": h})
        done.setdefault(item.rotation or IDENTITY, {})[item.clip_id] = sha
        if (scoring.key, mode.name, item.clip_id, sha) in results.keys:
            outcome.cached += 1
            continue
        stale = (mode.name, item.clip_id, item.rotation, _method(inputs)) in earlier.scored_before
        outcome.stale += stale
        src = earlier.by_hash.get(
            scoring.reuse_key(
                h, mode.name, item.clip_id, inputs.get("audio_sha256"), inputs.get("scoring")
            )
        )
        if src is not None:
            lent = {f: src[f] for f in SAMPLE_FIELDS if f in src}
            copies.append(scoring.row(item, src["logprobs"], inputs, h, src["mode"], lent))
            outcome.stale_reused += stale
            continue
        todo.append(Todo(item, h, inputs, outcome, bool(stale)))
    return todo, copies, done


@dataclass
class Todo:
    """An item to score: its prompt hash and inputs, its mode's outcome, and whether an
    earlier row of it was stale."""

    item: Any
    prompt_hash: str
    inputs: dict[str, Any]
    outcome: ModeOutcome
    stale: bool

    def key(self, scoring: Scoring) -> tuple[str, ...]:
        """What an item must share with this one to take its log-probabilities."""
        return scoring.reuse_key(
            self.prompt_hash,
            self.item.mode,
            self.item.clip_id,
            self.inputs.get("audio_sha256"),
            self.inputs.get("scoring"),
        )


def by_clips(run: Run, todo: Sequence[Todo]) -> list[list[Todo]]:
    """``todo`` in chunks of whole clips (every mode of a clip in one chunk, in annotation
    order), each chunk at least ``run.chunk_size`` items but the last: one scorer call sees
    every prompt of its clips, so their shared tokens are computed once."""
    order = {rec.clip_id: i for i, rec in enumerate(run.records)}
    clips: dict[str, list[Todo]] = {}
    for t in sorted(todo, key=lambda t: order.get(t.item.clip_id, len(order))):
        clips.setdefault(t.item.clip_id, []).append(t)
    chunks: list[list[Todo]] = [[]]
    for members in clips.values():
        if len(chunks[-1]) >= run.chunk_size:
            chunks.append([])
        chunks[-1].extend(members)
    return [c for c in chunks if c]
