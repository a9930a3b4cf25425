"""The ``whisperx`` aligner: ``whisperx.align`` with a wav2vec2 CTC model.

``align`` gives whisperx the release transcription as one segment spanning
the clip (``[0, duration]``) and lets its CTC forced alignment time every
character; the words it returns are mapped back onto the release words
(:func:`dnia.align.words.map_to_release`), so a word whisperx leaves without
a time (several releases give none to digits and symbols) is kept with
status ``"missing"`` and a note.  With ``retranscribe=True`` it runs the
usual whisperx pipeline instead: ``whisperx.load_model`` transcribes (its
bundled pyannote VAD, the Whisper model of ``model``, default the offline
tiny.en), ``whisperx.align`` times whisperx's own words, and those times are
mapped onto the release words (a release word the transcription lacks is
``"missing"``); ``transcript`` holds what was heard.

Audio is passed as 16 kHz float32 arrays (``whisperx.load_audio`` shells out
to an ``ffmpeg`` binary).  The sentence splitter whisperx loads is made to
work offline by :mod:`dnia.align.punkt`.

Models: ``align_model`` None is whisperx's English default, the torchaudio
bundle ``WAV2VEC2_ASR_BASE_960H``, read from torch's hub cache
(``<torch hub>/checkpoints/wav2vec2_fairseq_base_ls960_asr_ls960.pth``) and
downloaded from download.pytorch.org only when the hub is not switched off
(``HF_HUB_OFFLINE``).  It may also be another torchaudio bundle name, a
local folder holding a Hugging Face ``Wav2Vec2ForCTC`` and its
``Wav2Vec2Processor``, or a Hub name (taken from the Hugging Face cache).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import warnings
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dnia.align.base import AlignedWord, Aligner, Alignment
from dnia.align.punkt import ensure_punkt
from dnia.align.settings import (
    check_compute_type,
    check_device,
    check_positive,
    default_compute_type,
    default_threads,
)
from dnia.align.signal import INPUT_RULES, MODEL_RATE, align_input, duration_s, to_model_rate
from dnia.align.whisper_models import (
    hub_downloads_allowed,
    load_error,
    resolve_whisper_model,
    snapshot_revision,
)
from dnia.align.words import ALIGNED, BackendWord, map_to_release, missing_notes
from dnia.errors import DependencyError, DniaError

#: whisperx's default English alignment model (a torchaudio pipeline bundle).
DEFAULT_ALIGN_MODEL = "WAV2VEC2_ASR_BASE_960H"
_PROVIDE = (
    "give --align-model /path/to/wav2vec2 (a folder with a Hugging Face Wav2Vec2ForCTC "
    "and its processor) or put the checkpoint there"
)


#: Loggers whose INFO lines whisperx's model loading and VAD print on every clip.
_CHATTY_LOGGERS = ("whisperx", "lightning", "lightning.pytorch", "pytorch_lightning", "pyannote")


@contextlib.contextmanager
def quiet() -> Iterator[io.StringIO]:
    """Hide whisperx's prints, warnings and INFO logs; yields what was printed on stdout."""
    sink = io.StringIO()
    loggers = [logging.getLogger(n) for n in _CHATTY_LOGGERS]
    levels = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(max(lg.level, logging.WARNING))
        with contextlib.redirect_stdout(sink), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield sink
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _quiet_import_whisperx() -> Any:
    """Import whisperx's alignment module (torch, transformers), hiding import-time warnings."""
    try:
        with quiet():
            import whisperx  # deferred: whisperx
            import whisperx.alignment  # deferred: torch, torchaudio, transformers, nltk
    except ImportError as exc:
        raise DependencyError(
            f"the whisperx aligner needs whisperx ({exc.name} is not installed); "
            "pip install dnia[asr]"
        ) from None
    return whisperx


def torchaudio_checkpoint(bundle_name: str, model_dir: str | None) -> Path | None:
    """Where torch's hub keeps the checkpoint of a torchaudio wav2vec2 bundle (None: not one)."""
    import torch  # deferred: torch
    import torchaudio  # deferred: torchaudio

    if bundle_name not in torchaudio.pipelines.__all__:
        return None
    bundle = getattr(torchaudio.pipelines, bundle_name)
    file = getattr(bundle, "_path", None)
    if not file:
        return None
    folder = Path(model_dir) if model_dir else Path(torch.hub.get_dir()) / "checkpoints"
    return folder / Path(str(file)).name


class WhisperXAligner(Aligner):
    """Forced alignment with ``whisperx.align`` (and optionally whisperx's transcription).

    Parameters
    ----------
    align_model:
        The wav2vec2 CTC model (see the module docstring); None is English
        ``WAV2VEC2_ASR_BASE_960H``.
    model:
        The Whisper model for ``retranscribe`` and ``transcribe``: a
        CTranslate2 folder or a name; None is the offline tiny.en.
    device:
        ``"cpu"`` or ``"cuda"``.
    compute_type:
        CTranslate2 compute type of the Whisper model (``"int8"`` on CPU,
        ``"float16"`` on CUDA by default).
    retranscribe:
        Time the release words through whisperx's own transcription rather
        than by aligning the release text itself.
    threads:
        CPU threads for torch and CTranslate2 (default ``OMP_NUM_THREADS``,
        else up to 4).
    batch_size:
        whisperx's transcription batch size.
    model_dir:
        Where torchaudio checkpoints and Hub downloads are kept (whisperx's
        ``model_dir``); default torch's hub cache and the Hugging Face cache.
    """

    name = "whisperx"
    cache_rules: ClassVar[dict[str, Any]] = dict(INPUT_RULES)

    def __init__(
        self,
        align_model: str | os.PathLike | None = None,
        *,
        model: str | os.PathLike | None = None,
        device: str = "cpu",
        compute_type: str | None = None,
        retranscribe: bool = False,
        threads: int | None = None,
        batch_size: int = 8,
        model_dir: str | os.PathLike | None = None,
    ) -> None:
        device = check_device(device)
        self.compute_type = check_compute_type(compute_type or default_compute_type(device))
        if threads is not None:
            check_positive("threads", threads)
        check_positive("batch_size", batch_size)
        self.device = device
        self.retranscribe = bool(retranscribe)
        self.threads = threads or default_threads()
        self.batch_size = batch_size
        self.model_dir = None if model_dir is None else os.fspath(model_dir)
        self.whisper_source = resolve_whisper_model(model)
        self._whisperx = _quiet_import_whisperx()
        import torch  # deferred: torch

        if threads is not None:
            torch.set_num_threads(threads)
        self.sentence_splitter = ensure_punkt("english")
        self.align_model_name, self.align_model_revision = self._load_align_model(align_model)
        self._asr: Any = None
        if self.retranscribe:
            self._load_asr()
        self.version = metadata.version("whisperx")

    # -- models ----------------------------------------------------------------------------

    def _load_align_model(self, align_model: str | os.PathLike | None) -> tuple[str, str | None]:
        name = DEFAULT_ALIGN_MODEL if align_model is None else os.fspath(align_model)
        path = Path(name).expanduser()
        revision: str | None = None
        checkpoint = None if path.is_dir() else torchaudio_checkpoint(name, self.model_dir)
        if checkpoint is not None:
            if not checkpoint.is_file() and not hub_downloads_allowed():
                raise DependencyError(
                    f"whisperx alignment model {name}: no checkpoint at {checkpoint} and "
                    "downloads are off (HF_HUB_OFFLINE; download.pytorch.org is where whisperx "
                    f"gets it); {_PROVIDE}"
                )
            revision = checkpoint.name
            where = str(checkpoint)
        elif path.is_dir():
            if not (path / "config.json").is_file():
                raise DependencyError(
                    f"whisperx alignment model {name}: {path} has no config.json (a Hugging "
                    f"Face Wav2Vec2ForCTC folder is expected); {_PROVIDE}"
                )
            name, revision, where = str(path), snapshot_revision(path), str(path)
        elif name.startswith((".", "/", "~")):
            raise DependencyError(f"whisperx alignment model {name}: no such folder; {_PROVIDE}")
        else:
            where = "the Hugging Face cache"
        try:
            with quiet() as sink:
                self._align_model, self._align_meta = self._whisperx.load_align_model(
                    "en",
                    self.device,
                    model_name=name,
                    model_dir=self.model_dir,
                    model_cache_only=not hub_downloads_allowed(),
                )
        except Exception as exc:  # whisperx wraps Hub/torch errors in ValueError
            printed = sink.getvalue().strip().splitlines()
            reason = printed[0] if printed else f"{type(exc).__name__}: {exc}"
            reason = reason.split(". ")[0].strip().rstrip(".")[:200]
            raise DependencyError(
                f"whisperx alignment model {name}: cannot load it from {where} "
                f"({reason}); {_PROVIDE}"
            ) from None
        return name, revision

    def _load_asr(self) -> Any:
        if self._asr is None:
            src = self.whisper_source
            try:
                with quiet():  # lightning sets its loggers' levels when imported
                    import whisperx.asr  # noqa: F401  # deferred: whisperx's ASR (lightning)
                with quiet():
                    self._asr = self._whisperx.load_model(
                        src.location,
                        self.device,
                        compute_type=self.compute_type,
                        language="en",
                        vad_method="pyannote",
                        local_files_only=src.local or not hub_downloads_allowed(),
                        threads=self.threads,
                    )
            except DniaError:
                raise
            except Exception as exc:
                raise load_error(src, exc) from None
        return self._asr

    # -- provenance ------------------------------------------------------------------------

    def provenance(self) -> dict[str, Any]:
        params: dict[str, Any] = {
            "mode": (
                "whisperx transcription aligned with whisperx.align, mapped onto release words"
                if self.retranscribe
                else "forced alignment of the release text with whisperx.align"
            ),
            "language": "en",
            "device": self.device,
            "sample_rate": MODEL_RATE,
            "retranscribe": self.retranscribe,
            "sentence_splitter": self.sentence_splitter,
            "interpolate_method": "nearest",
        }
        if self.retranscribe:
            params.update(
                {
                    "asr_model": self.whisper_source.name,
                    "asr_model_revision": self.whisper_source.revision,
                    "compute_type": self.compute_type,
                    "batch_size": self.batch_size,
                    "vad": "pyannote (bundled with whisperx)",
                }
            )
        return {
            "backend": self.name,
            "backend_version": self.version,
            "model": self.align_model_name,
            "model_revision": self.align_model_revision,
            "model_path": self.align_model_name if Path(self.align_model_name).is_dir() else None,
            "parameters": params,
        }

    def _alignment(self, words: list[AlignedWord], dur: float, **extra: Any) -> Alignment:
        return Alignment(
            words=words,
            backend=self.name,
            model=self.align_model_name,
            backend_version=self.version,
            model_revision=self.align_model_revision,
            duration_s=dur,
            **extra,
        )

    # -- running ---------------------------------------------------------------------------

    def _align_segments(self, segments: list[dict], x: np.ndarray) -> list[BackendWord]:
        """whisperx.align over ``segments``; its words in order, times in seconds (or None)."""
        if not segments:
            return []
        with quiet():
            result = self._whisperx.align(
                segments,
                self._align_model,
                self._align_meta,
                x,
                self.device,
                return_char_alignments=False,
            )
        out: list[BackendWord] = []
        for seg in result.get("segments", []):
            for w in seg.get("words", []):
                out.append(
                    BackendWord(
                        str(w.get("word", "")),
                        _num(w.get("start")),
                        _num(w.get("end")),
                        _num(w.get("score")),
                    )
                )
        return out

    def _whisperx_transcript(self, x: np.ndarray) -> tuple[list[dict], str]:
        asr = self._load_asr()
        with quiet():
            result = asr.transcribe(x, batch_size=self.batch_size, language="en")
        segments = [
            {"text": s["text"], "start": float(s["start"]), "end": float(s["end"])}
            for s in result.get("segments", [])
            if s.get("text", "").strip()
        ]
        return segments, " ".join(s["text"].strip() for s in segments)

    def align(self, audio: np.ndarray, sample_rate: int, text: str) -> Alignment:
        """Time the release words of ``text``; see the module docstring.

        Returns
        -------
        Alignment
            One word per release word, in order, times in seconds inside
            ``[0, duration_s]``; words whisperx gave no time are ``"missing"``
            with a note.
        """
        x, dur, words = align_input(audio, sample_rate, text)
        if not words:
            return self._alignment([], dur)
        transcript = None
        if self.retranscribe:
            segments, transcript = self._whisperx_transcript(x)
            why = "not in whisperx's transcription, or whisperx gave it no time"
        else:
            segments = [{"text": " ".join(words), "start": 0.0, "end": dur}]
            why = "whisperx gave it no time"
        aligned = map_to_release(words, self._align_segments(segments, x))
        _clamp_all(aligned, dur)
        return self._alignment(
            aligned, dur, transcript=transcript, notes=missing_notes(aligned, why)
        )

    def transcribe(self, audio: np.ndarray, sample_rate: int) -> Alignment:
        """whisperx's transcription with its aligned word times (whisperx's words, not release words)."""
        x = to_model_rate(audio, sample_rate)
        dur = duration_s(x, MODEL_RATE)
        segments, transcript = self._whisperx_transcript(x)
        words = [
            AlignedWord(w.text, w.start, w.end, w.score, ALIGNED)
            if w.start is not None and w.end is not None
            else AlignedWord(w.text, None, None, None, "missing")
            for w in self._align_segments(segments, x)
        ]
        _clamp_all(words, dur)
        return self._alignment(words, dur, transcript=transcript)


def _num(v: Any) -> float | None:
    """A finite float, or None (whisperx uses NaN and absent keys for 'no time')."""
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _clamp_all(words: list[AlignedWord], dur: float) -> None:
    """Times inside ``[0, dur]`` rounded to the millisecond, starts kept in order."""
    prev = 0.0
    for w in words:
        if w.start is None or w.end is None:
            continue
        w.start = round(min(max(w.start, prev, 0.0), dur), 3)
        w.end = round(min(max(w.end, w.start), dur), 3)
        prev = w.start
