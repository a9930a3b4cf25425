"""Local Hugging Face models (``hf:``, ``hf-audio:``): scorer, generator, loading, model aliases, audio.

The speed machinery the scorer uses (prefix tree, tree passes, reserved
cache, grouped attention, CPU memory settings) is in :mod:`dnia.eval.scorers.hf.fast`.
"""
