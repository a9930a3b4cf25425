"""The ``hf-audio:`` backend: a transformers model that hears the clip scores A-E.

A model with an audio processor (``AutoProcessor`` with a feature extractor
and an audio token, such as Qwen2-Audio's) and the model class its config
names (``architectures``: ``Qwen2AudioForConditionalGeneration``), from a
local folder or a Hub name in the local Hugging Face cache.

Scoring (:class:`HfAudioScorer`)
--------------------------------
Exactly as ``hf:`` scores (:mod:`dnia.eval.scorers.hf.scorer`): the natural-log
probabilities of the next tokens ``" A"`` .. ``" E"`` (each a single token of
the model's tokenizer, checked when the model is opened), ``log_softmax``
over the whole vocabulary in float32 at the prompt's last position, the
prompt's trailing whitespace dropped.  What differs:

* an item of an audio mode has the processor's audio placeholder (its
  ``audio_bos_token``, ``audio_token`` and ``audio_eos_token``) where its
  prompt holds :data:`dnia.prompting.item.AUDIO_SLOT`, and the clip
  (:mod:`dnia.eval.scorers.audio_clip`: mono, resampled with soxr to the
  feature extractor's rate) goes to the processor beside the text; the
  processor expands the placeholder to one token per audio frame of the
  encoder.  An item of a text mode is the text alone;
* a clip longer than the feature extractor's window (``n_samples``: 30 s
  for Whisper-style encoders) is an error naming the clip, never truncated;
* each item is processed on its own and items are batched by padding the
  token ids on the right (the positions of the real tokens are those of the
  item alone, so a batch gives the log-probabilities of one at a time),
  sorted by length, packed as ``hf:`` packs them; the logits are
  computed at the last real position of each item only where the inner
  language model takes ``logits_to_keep``.  There is no prefix reuse: the
  audio sits right after the shared prefix, and each prompt is computed in
  full.

Options: ``device``, ``dtype``, ``batch_size``, ``threads``,
``attn_implementation``, ``cache`` (as ``hf:``).  The weights load on the
first prompt to score, so a finished run re-run never loads them.
"""

from __future__ import annotations

import contextlib
import inspect
import logging
import os
from collections.abc import Sequence
from typing import Any, Self

from dnia.errors import DniaError
from dnia.eval.scorers.audio_clip import hear
from dnia.eval.scorers.base import Scorer
from dnia.eval.scorers.hf.deps import import_torch, import_transformers
from dnia.eval.scorers.hf.fast.tree_passes import pack_batches
from dnia.eval.scorers.hf.letter_sampling import LetterSampling
from dnia.eval.scorers.hf.loading import (
    LazyWeights,
    check_batch_size,
    check_dtype,
    check_threads,
    context_length,
    first_line,
    load_weights,
    pad_token_id,
    torch_device,
)
from dnia.eval.scorers.hf.models import resolve
from dnia.eval.scorers.hf.scorer import letter_token_ids
from dnia.prompting.item import PromptItem

log = logging.getLogger(__name__)

#: The spec's backend name.
BACKEND = "hf-audio"


def _renamed(exc: DniaError, name: str) -> DniaError:
    """A resolver's ``hf:NAME`` message, told as ``hf-audio:NAME``."""
    return DniaError(str(exc).replace(f"hf:{name}", f"{BACKEND}:{name}", 1))


def audio_placeholder(processor: Any, name: str) -> str:
    """The text that stands for a clip in the processor's prompts (``<|audio_bos|><|AUDIO|>...``).

    Raises
    ------
    DniaError
        When the processor names no audio token.
    """
    token = getattr(processor, "audio_token", None)
    if not isinstance(token, str) or not token:
        raise DniaError(
            f"{BACKEND}:{name}: its processor ({type(processor).__name__}) names no audio "
            "token (audio_token), so dnia cannot place the clip in the prompt; hf-audio: "
            "takes processors that do, such as Qwen2-Audio's"
        )
    bos = getattr(processor, "audio_bos_token", None) or ""
    eos = getattr(processor, "audio_eos_token", None) or ""
    return f"{bos}{token}{eos}"


def model_class(config: Any, name: str) -> Any:
    """The transformers class the config's ``architectures`` names.

    Raises
    ------
    DniaError
        When the config names none, or one transformers does not have.
    """
    transformers = import_transformers()
    names = list(getattr(config, "architectures", None) or [])
    for arch in names:
        cls = getattr(transformers, arch, None)
        if cls is not None:
            return cls
    raise DniaError(
        f"{BACKEND}:{name}: its config names "
        + (f"the architecture(s) {', '.join(names)}, which" if names else "no architecture, and")
        + f" transformers {transformers.__version__} cannot build"
    )


def open_audio_model(
    name: str,
    *,
    device: str = "cpu",
    dtype: str = "float32",
    cache: str | os.PathLike | None = None,
) -> tuple[Any, Any, Any, Any]:
    """Resolve ``hf-audio:name`` and read its processor and config, without the weights.

    Returns
    -------
    (processor, config, model class, resolved)

    Raises
    ------
    DniaError
        For a bad dtype or device, a name that resolves to nothing, or a
        model without an audio processor.
    """
    check_dtype(dtype)
    # The name first: a mistyped one fails in seconds, before torch and transformers load.
    try:
        resolved = resolve(name, cache=cache)
    except DniaError as exc:
        raise _renamed(exc, name) from None
    torch_device(device)
    transformers = import_transformers()
    try:
        processor = transformers.AutoProcessor.from_pretrained(resolved.location)
        config = transformers.AutoConfig.from_pretrained(resolved.location)
    except (OSError, ValueError, KeyError) as exc:
        raise DniaError(
            f"{BACKEND}:{name}: cannot load its processor and config: {first_line(exc)}"
        ) from exc
    if getattr(processor, "feature_extractor", None) is None:
        raise DniaError(
            f"{BACKEND}:{name}: not an audio model: its processor "
            f"({type(processor).__name__}) has no feature extractor; score a text model "
            f"with hf:{name}"
        )
    return processor, config, model_class(config, name), resolved


class HfAudioScorer(LetterSampling, LazyWeights, Scorer):
    """Next-token log-probabilities of ``" A"`` .. ``" E"`` from a model that hears the clip.

    Parameters
    ----------
    model, processor:
        The transformers model (in eval mode, on its device) and its processor.
    name:
        The model's name for identity and messages (a folder, a Hub name).
    revision:
        What identifies the weights (:func:`dnia.eval.scorers.hf.models.resolve`).
    dtype:
        The model's dtype; default read from the weights.
    batch_size:
        The most items per forward pass.
    loader, config:
        Instead of ``model`` (``None``): a zero-argument function returning
        the model, called on the first prompt to score, and the model's config
        (its context length); ``dtype`` is then required.
    """

    hears_audio = True

    def __init__(
        self,
        model: Any,
        processor: Any,
        *,
        name: str,
        revision: str = "",
        dtype: str | None = None,
        batch_size: int = 8,
        attn_implementation: str | None = None,
        loader: Any = None,
        config: Any = None,
    ) -> None:
        self.processor = processor
        self.tokenizer = processor.tokenizer
        self.name = name
        self.spec = f"{BACKEND}:{name}"
        self.revision = revision
        self.attn_implementation = attn_implementation
        self.batch_size = check_batch_size(batch_size)
        try:
            self.letter_ids = letter_token_ids(self.tokenizer, name)
        except DniaError as exc:
            raise _renamed(exc, name) from None
        self.placeholder = audio_placeholder(processor, name)
        extractor = processor.feature_extractor
        self.sampling_rate = int(extractor.sampling_rate)
        n_samples = getattr(extractor, "n_samples", None)
        self.window_s: float | None = (
            n_samples / self.sampling_rate if isinstance(n_samples, int) and n_samples else None
        )
        self._pad_id = pad_token_id(self.tokenizer)
        text_config = getattr(config, "text_config", config)
        self.max_tokens: int | None = context_length(text_config)
        self._keep: Any = None
        self._init_weights(model, dtype, loader)

    @classmethod
    def from_pretrained(
        cls,
        name: str,
        *,
        device: str = "cpu",
        dtype: str = "float32",
        threads: int | None = None,
        attn_implementation: str | None = None,
        cache: str | os.PathLike | None = None,
        batch_size: int = 8,
    ) -> Self:
        """Open ``hf-audio:name`` (:func:`open_audio_model`); the weights load on the first prompt."""
        check_batch_size(batch_size)
        check_threads(threads)
        processor, config, klass, resolved = open_audio_model(
            name, device=device, dtype=dtype, cache=cache
        )

        def load() -> Any:
            return load_weights(
                name,
                resolved.location,
                device=device,
                dtype=dtype,
                threads=threads,
                attn_implementation=attn_implementation,
                model_class=klass,
                backend=BACKEND,
            )

        return cls(
            None,
            processor,
            name=name,
            revision=resolved.revision,
            dtype=dtype,
            batch_size=batch_size,
            attn_implementation=attn_implementation,
            loader=load,
            config=config,
        )

    def _bound(self, model: Any) -> None:
        config = getattr(model, "config", None)
        self.max_tokens = context_length(getattr(config, "text_config", config))
        self._keep = _logits_keeper(model)

    def identity(self) -> dict[str, Any]:
        """Backend, model, revision, dtype, letter ids, and how the audio is heard."""
        ident: dict[str, Any] = {
            "backend": BACKEND,
            "model": self.name,
            "revision": self.revision,
            "dtype": self.dtype,
            "letter_token_ids": list(self.letter_ids),
            "sampling_rate": self.sampling_rate,
            "audio_placeholder": self.placeholder,
            "window_s": self.window_s,
        }
        if self.attn_implementation:
            ident["attn_implementation"] = self.attn_implementation
        return ident

    # -- inputs -------------------------------------------------------------------------------

    def text_of(self, item: PromptItem) -> str:
        """The prompt text the model reads: the placeholder where the audio goes."""
        if item.audio:
            before, after = item.around_audio()
            text = before + self.placeholder + after
        else:
            text = item.prompt
        text = text.rstrip()
        if not text:
            raise DniaError(f"{self.spec}: cannot score an empty prompt ({item.clip_id})")
        return text

    def encode(self, item: PromptItem) -> dict[str, Any]:
        """The processor's tensors for one item (batch of one): ids, mask, and audio features."""
        text = self.text_of(item)
        kwargs: dict[str, Any] = {"text": [text], "return_tensors": "pt"}
        if item.audio:
            clip = hear(item, self.spec, rate=self.sampling_rate, window_s=self.window_s)
            kwargs.update(audio=[clip.samples], sampling_rate=self.sampling_rate)
        enc = dict(self.processor(**kwargs))
        if item.audio and "input_features" not in enc:
            raise DniaError(f"{self.spec}: its processor gave no audio features for {item.clip_id}")
        n = int(enc["input_ids"].shape[1])
        if self.max_tokens is not None and n > self.max_tokens:
            raise DniaError(
                f"{self.spec}: the prompt of {item.clip_id} ({item.mode}) is {n} tokens with its "
                f"audio, longer than the model's context of {self.max_tokens} tokens"
            )
        return enc

    # -- the forward passes -------------------------------------------------------------------

    @property
    def device(self) -> Any:
        return next(self.model.parameters()).device

    def _collate(self, encs: Sequence[dict[str, Any]]) -> tuple[dict[str, Any], list[int]]:
        """One batch: token ids right-padded, audio features stacked; the last real positions."""
        torch = import_torch()
        width = max(int(e["input_ids"].shape[1]) for e in encs)
        ids = torch.full((len(encs), width), self._pad_id, dtype=torch.long)
        mask = torch.zeros((len(encs), width), dtype=torch.long)
        last = []
        for row, e in enumerate(encs):
            n = int(e["input_ids"].shape[1])
            ids[row, :n] = e["input_ids"][0]
            mask[row, :n] = e["attention_mask"][0]
            last.append(n - 1)
        batch: dict[str, Any] = {"input_ids": ids, "attention_mask": mask}
        if "input_features" in encs[0]:
            batch["input_features"] = torch.cat([e["input_features"] for e in encs])
            batch["feature_attention_mask"] = torch.cat([e["feature_attention_mask"] for e in encs])
        dev = self.device
        out = {k: v.to(dev) for k, v in batch.items()}
        if "input_features" in out:
            out["input_features"] = out["input_features"].to(getattr(torch, self.dtype))
        return out, last

    def _batch_logits(self, encs: Sequence[dict[str, Any]]) -> Any:
        """Float32 next-token logits (B, V) at the last real position of each item."""
        torch = import_torch()
        batch, last = self._collate(encs)
        keep = sorted(set(last))
        if self._keep is not None:
            with self._keep(torch.tensor(keep, dtype=torch.long, device=self.device)):
                logits = self.model(**batch, use_cache=False).logits
            cols = [keep.index(i) for i in last]
        else:
            logits = self.model(**batch, use_cache=False).logits
            cols = last
        rows = torch.arange(len(encs), device=logits.device)
        return logits[rows, torch.tensor(cols, device=logits.device)].float()

    def last_logits(self, items: Sequence[PromptItem]) -> Any:
        """Float32 next-token logits after each item's prompt (and audio), ``(len(items), vocab)``."""
        torch = import_torch()
        encs = [self.encode(item) for item in items]
        if not encs:
            return torch.empty((0, 0))
        self.load()
        out: list[Any] = [None] * len(encs)
        groups: dict[bool, list[int]] = {}
        for i, e in enumerate(encs):
            groups.setdefault("input_features" in e, []).append(i)
        with torch.inference_mode():
            for indices in groups.values():
                order = sorted(
                    indices, key=lambda i: int(encs[i]["input_ids"].shape[1]), reverse=True
                )
                lengths = [int(encs[i]["input_ids"].shape[1]) for i in order]
                for chunk in pack_batches(lengths, self.batch_size):
                    rows = [order[j] for j in chunk]
                    for i, row in zip(rows, self._batch_logits([encs[i] for i in rows])):
                        out[i] = row
        return torch.stack(out)

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five natural-log probabilities (A..E) per item, in order."""
        torch = import_torch()
        if not items:
            return []
        logits = self.last_logits(items)
        lp = torch.log_softmax(logits, -1)[:, torch.tensor(self.letter_ids)].cpu()
        out = []
        for item, row in zip(items, lp):
            values = [float(x) for x in row]
            if not all(v == v and v != float("inf") for v in values):
                raise DniaError(
                    f"{self.spec}: non-finite log-probabilities {values} for {item.clip_id} "
                    f"({item.mode}); the model or dtype {self.dtype} overflowed"
                )
            out.append(values)
        return out


def _logits_keeper(model: Any) -> Any:
    """A context manager factory that makes ``model``'s inner language model compute the
    logits at some positions only (``logits_to_keep``), or ``None`` where it cannot.

    The outer multimodal forward passes no ``logits_to_keep`` through, so a
    forward pre-hook on the inner model (``model.language_model``) adds it.
    """
    inner = getattr(model, "language_model", None)
    forward = getattr(inner, "forward", None)
    if forward is None or "logits_to_keep" not in inspect.signature(forward).parameters:
        log.info("%s: the logits are computed at every position (no logits_to_keep)", type(model))
        return None

    @contextlib.contextmanager
    def keep(positions: Any):
        def hook(_module: Any, args: Any, kwargs: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
            return args, {**kwargs, "logits_to_keep": positions}

        handle = inner.register_forward_pre_hook(hook, with_kwargs=True)
        try:
            yield
        finally:
            handle.remove()

    return keep
