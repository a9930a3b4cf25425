"""Audio: measurement (:mod:`dnia.audio.facts`), decoding (:mod:`dnia.audio.decode`)
and peak normalisation (:mod:`dnia.normalise`)."""

from dnia.audio.decode import decode, decode_audio_value, decode_batch
from dnia.audio.facts import AudioFacts, measure, measure_bytes

__all__ = ["AudioFacts", "decode", "decode_audio_value", "decode_batch", "measure", "measure_bytes"]
