"""``dnia decide``: the whole Beyond Text method on one recording, as a robot would call it.

::

    import dnia, soundfile as sf
    x, sr = sf.read("instruction.wav", dtype="float32")
    decider = dnia.Decider(model="hf:smollm2")           # models load once, on first use
    d = decider(x, sr, choices=[..., "Ask another person near you for direction"])
    d.pick, d.distribution, d.timings_s

The stages, each timed (seconds of wall time, ``timings_s``):

``transcribe``
    Whisper (faster-whisper, the bundled tiny.en by default) with word
    timestamps and the paper's initial prompt (:data:`dnia.transcribe.wer.PAPER_PROMPT`).
``align``
    The transcript's words take Whisper's own word times
    (:func:`dnia.align.whisper_words.words_onto_text`; no second model pass).
``cues``
    Algorithm 1 and the sub-instruction durations on the clip
    (:func:`dnia.cues.clip.audio_clip_cues`): the cue block the prompts embed.
    It equals what ``dnia precompute-cues --aligner whisper-words`` computes on a
    root whose annotation holds this transcript.
``generate``
    Only with a generator: the paper's stage 1 (:mod:`dnia.eval.options.generate`),
    a reasoning and five choices as JSON (E pinned to
    :data:`dnia.sources.FALLBACK_OPTION` by the decoder; a set failing the
    other checks is generated again, sampled, up to three times); None
    without one.
``score``
    The paper's scoring prompt, A-E from the next-token log-probabilities
    (:mod:`dnia.eval.scorers`): mode ``cues`` (transcript, reasoning and cue
    block) with a generator, ``cues-noreason`` with given choices.  With
    ``permute="cyclic"`` or ``"all"`` the prompt is scored under every
    rotation of its options in one scorer call (:mod:`dnia.prompting.rotations`),
    and the distribution is their mean mapped back to the options
    (:mod:`dnia.eval.permutation`): an argmax without the model's preference
    for a letter.

Nothing here is new logic: it composes the aligners, the cue stage, the
prompts and the scorers that the dataset commands use.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dnia.errors import DniaError
from dnia.sources import FALLBACK_OPTION
from dnia.vocabulary import LETTERS, PAPER_PROMPT

#: The keys of :meth:`Decision.as_dict` (``dnia decide --json``), in order.
DECISION_KEYS: tuple[str, ...] = (
    "transcript",
    "cues",
    "reasoning",
    "choices",
    "pick",
    "distribution",
    "timings_s",
)

#: The stages of ``timings_s``, in order, then ``total``.
STAGES: tuple[str, ...] = ("transcribe", "align", "cues", "generate", "score")

#: The clip id the one recording gets in prompts and cue tables.
CLIP_ID = "decide"


@dataclass(frozen=True)
class Decision:
    """What :class:`Decider` concluded for one recording (module docstring)."""

    transcript: str
    cues: str
    reasoning: str | None
    choices: tuple[str, ...]
    pick: str
    distribution: tuple[float, ...]
    timings_s: dict[str, float | None]
    #: Whisper's words with times (seconds) and probabilities, for whoever wants them.
    words: list[dict[str, Any]] = field(default_factory=list, compare=False)

    def as_dict(self) -> dict[str, Any]:
        """Exactly :data:`DECISION_KEYS`, JSON-ready."""
        return {
            "transcript": self.transcript,
            "cues": self.cues,
            "reasoning": self.reasoning,
            "choices": list(self.choices),
            "pick": self.pick,
            "distribution": [float(p) for p in self.distribution],
            "timings_s": dict(self.timings_s),
        }


def check_choices(choices: Sequence[str]) -> tuple[str, ...]:
    """Five non-empty texts, the fifth exactly the release's fallback option.

    Raises
    ------
    DniaError
        Naming what is wrong (exit 2 in the CLI).
    """
    texts = tuple(" ".join(str(c).split()) for c in choices)
    if len(texts) != len(LETTERS):
        raise DniaError(
            f"choices: expected {len(LETTERS)} texts (A-E), got {len(texts)}"
            + (": separate them with '|'" if len(texts) == 1 else "")
        )
    empty = [x for x, t in zip(LETTERS, texts) if not t]
    if empty:
        raise DniaError(f"choices: option {empty[0]} is empty")
    if texts[4].rstrip(".") != FALLBACK_OPTION:
        raise DniaError(f"choices: option E is {texts[4]!r}; expected exactly {FALLBACK_OPTION!r}")
    return texts


class Decider:
    """The method on one recording, models kept loaded between calls.

    Parameters
    ----------
    model:
        The scorer spec (``hf:smollm2``, ``hf:PATH``, ``openai:MODEL``, a baseline).
    generator:
        A generator spec for stage 1 (reasoning and choices); None: the caller
        gives the choices.
    whisper_model:
        A CTranslate2 Whisper folder or name; None: the bundled tiny.en.
    initial_prompt:
        Whisper's initial prompt (the paper's by default; ``""`` for none).
    beam_size:
        Whisper's beam width.
    cue_settings:
        Thresholds and rules of the cue stage (the paper's by default).
    scorer_options, generator_options:
        Passed to :func:`dnia.eval.scorers.load_scorer` / ``load_generator``.
    permute:
        ``"none"`` (the paper's order), ``"cyclic"`` (the 4 rotations of A-D,
        E kept last) or ``"all"`` (the 5 rotations of A-E): the position-bias
        control of the score stage.
    lazy:
        ``True`` (the default): the models load on the first call (or
        :meth:`load`); ``False``: :meth:`load` runs here, so the first
        decision pays no loading.
    """

    def __init__(
        self,
        model: str = "hf:smollm2",
        *,
        generator: str | None = None,
        whisper_model: str | os.PathLike | None = None,
        initial_prompt: str = PAPER_PROMPT,
        beam_size: int = 5,
        cue_settings: Any = None,
        scorer_options: dict[str, Any] | None = None,
        generator_options: dict[str, Any] | None = None,
        permute: str = "none",
        lazy: bool = True,
    ) -> None:
        from dnia.prompting.rotations import check_permute  # deferred: kept beside its use

        self.permute = check_permute(permute)
        self.model = model
        self.generator_spec = generator
        self.whisper_model = whisper_model
        self.initial_prompt = initial_prompt
        self.beam_size = beam_size
        self.cue_settings = cue_settings
        self.scorer_options = dict(scorer_options or {})
        self.generator_options = dict(generator_options or {})
        self._aligner: Any = None
        self._scorer: Any = None
        self._generator: Any = None
        #: Tokens every scoring prompt starts with, kept computed by :meth:`load` (0: none).
        self.shared_prompt_tokens = 0
        if not lazy:
            self.load()

    # -- the models, loaded on first use --------------------------------------------------

    @property
    def aligner(self) -> Any:
        """The ``whisper-words`` aligner (Whisper loaded once)."""
        if self._aligner is None:
            from dnia.align.whisper_words import WhisperWordsAligner  # deferred: faster_whisper

            self._aligner = WhisperWordsAligner(
                self.whisper_model, beam_size=self.beam_size, initial_prompt=self.initial_prompt
            )
        return self._aligner

    @property
    def scorer(self) -> Any:
        if self._scorer is None:
            from dnia.eval.scorers import load_scorer  # deferred: torch, transformers for hf:

            self._scorer = load_scorer(self.model, **self.scorer_options)
        return self._scorer

    @property
    def generator(self) -> Any:
        if self._generator is None and self.generator_spec:
            from dnia.eval.scorers import load_generator  # deferred: torch, transformers

            self._generator = load_generator(self.generator_spec, **self.generator_options)
        return self._generator

    def load(self) -> Decider:
        """Load every model now and compute once what every decision's prompt shares.

        Whisper, the scorer and the generator are loaded; with a scorer that
        keeps key/value caches (``hf:``), the tokens every scoring prompt of
        this decider starts with (the system prompt and the instructions up to
        the transcript) are computed and kept, so each decision computes only
        its own tokens, and one made-up prompt is scored, so the scorer's
        first-call check (``verify``) is paid here.  Returns the decider;
        calling it again loads nothing new.
        """
        _ = self.aligner
        for obj in (self.scorer, self.generator):
            load = getattr(obj, "load", None)
            if callable(load):
                load()
        self._remember_shared_prompt()
        return self

    def _remember_shared_prompt(self) -> None:
        """Keep the scorer's cache of the tokens two made-up decisions' prompts share."""
        remember = getattr(self.scorer, "remember_prefix", None)
        encode = getattr(self.scorer, "encode", None)
        if not (callable(remember) and callable(encode)):
            return
        reasoning = "x" if self.generator_spec else None
        made_up = [
            self.scoring_prompts(text, "x", reasoning, LETTERS)[0]
            for text in ("Go straight.", "Turn right at the hall.")
        ]
        ids = [encode(item.prompt) for item in made_up]
        n = next((i for i, (a, b) in enumerate(zip(*ids)) if a != b), min(map(len, ids)))
        remember(ids[0][:n])
        self.shared_prompt_tokens = n
        # A first score: the scorer's first-call check of its fast path runs here, not in the
        # first decision.
        self.scorer.score(made_up[:1])

    def warm_up(self, samples: np.ndarray, sample_rate: int, choices: Sequence[str]) -> None:
        """:meth:`load`, then run the whole method once (before latency measurements)."""
        self.load()
        self(samples, sample_rate, choices=choices)

    def scoring_prompts(
        self, transcript: str, cues: str, reasoning: str | None, choices: Sequence[str]
    ) -> list[Any]:
        """The score stage's prompts (one per rotation of the options) for these inputs."""
        from dnia.prompting.prompts import build_prompt  # deferred: the prompt shapes
        from dnia.prompting.rotations import rotations  # deferred: kept beside its use

        record = {
            "clip_id": CLIP_ID,
            "transcription": transcript,
            "choices": tuple(choices),
            "uncertainty": "",
        }
        mode = "cues" if reasoning is not None else "cues-noreason"
        return [
            build_prompt(record, mode, cue_text=cues, reasoning=reasoning, rotation=r)
            for r in rotations(self.permute)
        ]

    def close(self) -> None:
        """Release the scorer's and generator's resources."""
        for obj in (self._scorer, self._generator):
            close = getattr(obj, "close", None)
            if callable(close):
                close()

    # -- one recording ----------------------------------------------------------------------

    def __call__(
        self,
        samples: np.ndarray,
        sample_rate: int,
        *,
        choices: Sequence[str] | None = None,
    ) -> Decision:
        """Decide on one recording.

        Parameters
        ----------
        samples:
            Mono float samples in [-1, 1), shape (frames,); a 2-D array
            (frames, channels) is averaged to mono.
        sample_rate:
            Hz.
        choices:
            The five options (E the fallback option); required without a
            generator, and with one they replace the generated choices
            (the reasoning is still generated).

        Raises
        ------
        DniaError
            No choices and no generator, malformed choices, a clip Whisper
            heard no words in, or a stage's own error.
        """
        given = check_choices(choices) if choices is not None else None
        if given is None and not self.generator_spec:
            raise DniaError("decide needs the five choices (--choices) or a --generator")
        x = _mono(samples)
        timings: dict[str, float | None] = dict.fromkeys(STAGES)
        start = time.perf_counter()
        transcript, words, alignment = self._hear(x, sample_rate, timings)
        cue_text = self._cues(x, sample_rate, transcript, alignment.words, timings)
        reasoning, generated = self._generate(transcript, cue_text, timings)
        final = given if given is not None else generated
        assert final is not None  # a generator ran when no choices were given
        dist = self._score(transcript, cue_text, reasoning, final, timings)
        timings["total"] = time.perf_counter() - start
        return Decision(
            transcript=transcript,
            cues=cue_text,
            reasoning=reasoning,
            choices=final,
            pick=LETTERS[int(np.argmax(dist))],
            distribution=tuple(float(p) for p in dist),
            timings_s=timings,
            words=words,
        )

    def _hear(self, x: np.ndarray, sr: int, timings: dict[str, float | None]) -> Any:
        from dnia.align.whisper_words import words_onto_text  # deferred: faster_whisper

        t0 = time.perf_counter()
        transcription = self.aligner.transcribe(x, sr)
        t1 = time.perf_counter()
        transcript = transcription.transcript or ""
        if not transcript.strip():
            raise DniaError("decide: Whisper heard no words in the recording")
        alignment = words_onto_text(transcript, transcription)
        t2 = time.perf_counter()
        timings["transcribe"], timings["align"] = t1 - t0, t2 - t1
        words = [
            {"word": w.word, "start": w.start, "end": w.end, "probability": w.score}
            for w in transcription.words
        ]
        return transcript, words, alignment

    def _cues(
        self, x: np.ndarray, sr: int, transcript: str, words: Any, timings: dict[str, float | None]
    ) -> str:
        from dnia.cues.clip import CueSettings, audio_clip_cues  # deferred: numpy, scipy, praat

        t0 = time.perf_counter()
        settings = self.cue_settings or CueSettings()
        cues = audio_clip_cues(CLIP_ID, x, sr, transcript, words, settings)
        timings["cues"] = time.perf_counter() - t0
        return cues.cue_text

    def _generate(
        self, transcript: str, cue_text: str, timings: dict[str, float | None]
    ) -> tuple[str | None, tuple[str, ...] | None]:
        if not self.generator_spec:
            return None, None
        from dnia.eval.options.generate import generate_one  # deferred: the generation stage
        from dnia.eval.options.schema import options_schema  # deferred: the generation stage

        t0 = time.perf_counter()
        # E pinned to the fallback by the decoder: a robot needs its fifth option to be
        # "ask another person" whatever the generator prefers.
        schema = options_schema(pin_fallback=True)
        result = generate_one(self.generator, transcript, cue_text, schema=schema)
        timings["generate"] = time.perf_counter() - t0
        return result.reasoning, tuple(result.choices)

    def _score(
        self,
        transcript: str,
        cue_text: str,
        reasoning: str | None,
        choices: tuple[str, ...],
        timings: dict[str, float | None],
    ) -> np.ndarray:
        """rho over the options: of the paper's order, or debiased over the rotations."""
        from dnia.eval.permutation import debiased  # deferred: the scorers' metrics
        from dnia.prompting.rotations import rotations  # deferred: kept beside its use

        items = self.scoring_prompts(transcript, cue_text, reasoning, choices)
        orders = rotations(self.permute)
        t0 = time.perf_counter()
        scores = self.scorer.score(items)  # one call: the rotations share their prefix
        timings["score"] = time.perf_counter() - t0
        return debiased(dict(zip(orders, scores)))


def _mono(samples: np.ndarray) -> np.ndarray:
    x = np.asarray(samples, dtype=np.float32)
    if x.ndim == 2:
        from dnia.audio.decode import mix_to_mono  # deferred: soundfile

        x = mix_to_mono(x)
    if x.ndim != 1 or x.size == 0:
        raise DniaError(f"decide: expected mono samples of shape (frames,), got shape {x.shape}")
    return x


def decide(
    samples: np.ndarray,
    sample_rate: int,
    *,
    choices: Sequence[str] | None = None,
    decider: Decider | None = None,
    **options: Any,
) -> Decision:
    """The method on one recording (see :class:`Decider`; pass ``decider=`` to keep models loaded).

    ``options`` are :class:`Decider`'s when no ``decider`` is given; the
    decider made for them is kept per options, so repeated calls with the same
    options load the models once.
    """
    if decider is None:
        key = tuple(sorted((k, repr(v)) for k, v in options.items()))
        decider = _DECIDERS.get(key)
        if decider is None:
            decider = _DECIDERS[key] = Decider(**options)
    return decider(samples, sample_rate, choices=choices)


_DECIDERS: dict[tuple[tuple[str, str], ...], Decider] = {}
