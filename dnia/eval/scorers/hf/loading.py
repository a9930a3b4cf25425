"""Loading for the ``hf:`` backend: tokenizer, config and weights, dtype, device, revision.

``from_pretrained`` (:meth:`LazyWeights.from_pretrained`, shared by
:class:`dnia.eval.scorers.hf.scorer.HfScorer` and
:class:`dnia.eval.scorers.hf.generator.HfGenerator`): the model is resolved
(:func:`dnia.eval.scorers.hf.models.resolve`, which also gives the revision that
identifies the weights), its tokenizer and config are read and checked at
once (a bad name, folder, device or a model that is not a causal LM fails
before anything runs), but the weights are loaded on the first prompt to
score or generate.  The identity of a scorer needs no weights, so a finished
run re-run (every item already in the results) never loads them.

A model loaded on torch's SDPA attention with grouped query heads is
switched to :mod:`dnia.eval.scorers.hf.fast.grouped_attention` (the same
attention, without copying keys and values per query head).  Weights
loaded on the CPU also set glibc's allocator to keep freed memory for the
next forward pass (:mod:`dnia.eval.scorers.hf.fast.cpu_memory`; off with
``DNIA_KEEP_FREED_MEMORY=0``).

torch and transformers are imported only when a model is opened.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any, Self

from dnia.errors import DependencyError, DniaError
from dnia.eval.scorers.hf.deps import import_torch, import_transformers, quiet_transformers
from dnia.eval.scorers.hf.fast.cpu_memory import keep_freed_memory
from dnia.eval.scorers.hf.fast.grouped_attention import use_grouped_attention
from dnia.eval.scorers.hf.models import resolve

# The backend's logger, as before loading had a module of its own.
log = logging.getLogger("dnia.eval.scorers.hf.scorer")

#: The ``dtype=`` names the backend accepts.
DTYPES: tuple[str, ...] = ("float32", "bfloat16", "float16")


def check_dtype(dtype: str) -> str:
    """``dtype`` where it is one of :data:`DTYPES`, else a :class:`DniaError`."""
    if dtype not in DTYPES:
        raise DniaError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
    return dtype


def check_batch_size(batch_size: int) -> int:
    """``batch_size`` where it is a positive integer (prompts per pass), else a :class:`DniaError`."""
    if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
        raise DniaError(f"batch_size must be a positive integer, got {batch_size!r}")
    return batch_size


def check_threads(threads: int | None) -> int | None:
    """``threads`` where it is ``None`` or a positive integer (torch CPU threads)."""
    if threads is not None and (
        not isinstance(threads, int) or isinstance(threads, bool) or threads < 1
    ):
        raise DniaError(f"threads must be a positive integer, got {threads!r}")
    return threads


def torch_device(device: str) -> Any:
    """The ``torch.device`` named ``device``, checked to be available."""
    torch = import_torch()
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise DniaError(
            f"device {device!r} is not a torch device (cpu, cuda, cuda:1, mps)"
        ) from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise DependencyError(f"device {device!r} was asked for but torch sees no CUDA device")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise DependencyError(f"device {device!r} was asked for but torch sees no MPS device")
    return dev


def _load_error(name: str, exc: Exception, backend: str = "hf") -> DniaError:
    offline = os.environ.get("HF_HUB_OFFLINE") == "1"
    return DniaError(
        f"{backend}:{name}: cannot load the model: not a local model folder or .gguf file, "
        f"and not loadable from the Hugging Face Hub"
        + (" (HF_HUB_OFFLINE=1: only models already in the local cache load)" if offline else "")
        + f": {first_line(exc)}"
    )


def open_model(
    name: str,
    *,
    device: str = "cpu",
    dtype: str = "float32",
    cache: str | os.PathLike | None = None,
) -> tuple[Any, Any, Any]:
    """Resolve ``hf:name`` and read its tokenizer and config, without the weights.

    Returns
    -------
    (tokenizer, config, resolved)
        The tokenizer, the model's ``transformers`` config (checked to be a
        causal LM) and the :class:`dnia.eval.scorers.hf.models.ResolvedModel`.

    Raises
    ------
    DniaError
        For a bad dtype or device, a name that resolves to nothing, or a model
        that is not a causal language model.
    """
    check_dtype(dtype)
    # The name first: a mistyped one fails in seconds, before torch and transformers load.
    resolved = resolve(name, cache=cache)
    torch_device(device)
    transformers = import_transformers()
    try:
        with quiet_transformers():
            tokenizer = transformers.AutoTokenizer.from_pretrained(resolved.location)
            config = transformers.AutoConfig.from_pretrained(resolved.location)
    except OSError as exc:
        raise _load_error(name, exc) from exc
    except (ValueError, KeyError) as exc:
        raise DniaError(f"hf:{name}: not a model transformers can load: {exc}") from exc
    from transformers.models.auto.modeling_auto import (  # deferred: transformers
        MODEL_FOR_CAUSAL_LM_MAPPING_NAMES,
    )

    if getattr(config, "model_type", None) not in MODEL_FOR_CAUSAL_LM_MAPPING_NAMES:
        raise DniaError(
            f"hf:{name}: a {getattr(config, 'model_type', '?')!r} model is not a causal "
            f"language model transformers can load (AutoModelForCausalLM)"
        )
    return tokenizer, config, resolved


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type's name where it has none)."""
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def pad_token_id(tokenizer: Any) -> int:
    """The id a batch is padded with: the tokenizer's pad token, else its end of text, else 0."""
    return next(
        (int(i) for i in (tokenizer.pad_token_id, tokenizer.eos_token_id) if i is not None), 0
    )


def load_weights(
    name: str,
    location: str,
    *,
    device: str = "cpu",
    dtype: str = "float32",
    threads: int | None = None,
    attn_implementation: str | None = None,
    model_class: Any = None,
    backend: str = "hf",
) -> Any:
    """The model at ``location`` (a resolved folder) in eval mode on ``device`` in ``dtype``.

    ``model_class`` is the transformers class to load (default
    ``AutoModelForCausalLM``); ``backend`` names the spec in messages.
    """
    check_dtype(dtype)
    torch = import_torch()
    if check_threads(threads) is not None:
        torch.set_num_threads(threads)
    dev = torch_device(device)
    transformers = import_transformers()
    kwargs: dict[str, Any] = {"dtype": getattr(torch, dtype)}
    if attn_implementation:
        kwargs["attn_implementation"] = attn_implementation
    klass = model_class or transformers.AutoModelForCausalLM
    try:
        model = klass.from_pretrained(location, **kwargs)
    except OSError as exc:
        raise _load_error(name, exc, backend) from exc
    except (ValueError, KeyError) as exc:
        what = "a causal language model" if model_class is None else f"a {klass.__name__}"
        raise DniaError(f"{backend}:{name}: not {what} transformers can load: {exc}") from exc
    model.to(dev)
    model.eval()
    use_grouped_attention(model)
    if dev.type == "cpu":
        keep_freed_memory()
    return model


def context_length(config: Any) -> int | None:
    """The model's context length from its config (tokens), where it declares one."""
    return next(
        (
            int(v)
            for v in (
                getattr(config, "max_position_embeddings", None),
                getattr(config, "n_positions", None),
            )
            if isinstance(v, int) and v > 0
        ),
        None,
    )


def open_lazily(
    name: str,
    *,
    device: str,
    dtype: str,
    threads: int | None,
    attn_implementation: str | None,
    cache: str | os.PathLike | None,
) -> tuple[Any, Any, Any, Callable[[], Any]]:
    """:func:`open_model`, and a zero-argument function that loads the weights (:func:`load_weights`).

    Returns
    -------
    (tokenizer, config, resolved, loader)
    """
    check_threads(threads)
    tokenizer, config, resolved = open_model(name, device=device, dtype=dtype, cache=cache)

    def load() -> Any:
        return load_weights(
            name,
            resolved.location,
            device=device,
            dtype=dtype,
            threads=threads,
            attn_implementation=attn_implementation,
        )

    return tokenizer, config, resolved, load


class LazyWeights:
    """A model given at once, or a loader called on first use (the ``model`` property).

    The base of the ``hf:`` scorer and generator; :meth:`from_pretrained`
    opens a model for either.
    """

    spec: str
    dtype: str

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
        **options: Any,
    ) -> Self:
        """Open ``hf:name`` (see :func:`open_model`); the weights load on the first prompt.

        Parameters
        ----------
        name:
            An alias, a ``.gguf`` file, a local folder or a Hub name.
        device, dtype, threads, attn_implementation:
            Where and how the weights load (:func:`load_weights`).
        cache:
            The cache root for converted models (:func:`dnia.eval.scorers.hf.models.resolve`).
        **options:
            The class's own options (``batch_size``; ``verify`` for the
            scorer), passed to its constructor; ``batch_size`` is checked
            before the model is opened.
        """
        if "batch_size" in options:
            check_batch_size(options["batch_size"])
        tokenizer, config, resolved, loader = open_lazily(
            name,
            device=device,
            dtype=dtype,
            threads=threads,
            attn_implementation=attn_implementation,
            cache=cache,
        )
        return cls(
            None,
            tokenizer,
            name=name,
            revision=resolved.revision,
            dtype=dtype,
            loader=loader,
            **cls._opened_with(config, attn_implementation),
            **options,
        )

    @classmethod
    def _opened_with(cls, config: Any, attn_implementation: str | None) -> dict[str, Any]:
        """What else :meth:`from_pretrained` gives the constructor (a subclass adds what it keeps)."""
        return {}

    def _init_weights(self, model: Any, dtype: str | None, loader: Any) -> None:
        self._model: Any = None
        self._loader = loader
        if model is None:
            if loader is None or dtype is None:
                raise ValueError(f"{type(self).__name__} needs a model, or a loader and its dtype")
            self.dtype = check_dtype(dtype)
        else:
            self._bind(model, dtype)

    def _bind(self, model: Any, dtype: str | None) -> None:
        actual = str(next(model.parameters()).dtype).removeprefix("torch.")
        if dtype is not None and check_dtype(dtype) != actual:
            raise DniaError(f"{self.spec}: dtype {dtype!r} was given for a {actual} model")
        self.dtype = check_dtype(actual)
        self._bound(model)
        self._model = model

    def _bound(self, model: Any) -> None:
        """What a subclass reads off the model once it is there."""

    def load(self) -> Any:
        """The causal LM, loading the weights now where a loader was given and not yet called."""
        if self._model is None:
            log.info("%s: loading the weights", self.spec)
            self._bind(self._loader(), self.dtype)
            self._loader = None
        return self._model

    @property
    def model(self) -> Any:
        """The causal LM (:meth:`load` on first use)."""
        return self.load()

    @property
    def loaded(self) -> bool:
        """Whether the weights are in memory."""
        return self._model is not None
