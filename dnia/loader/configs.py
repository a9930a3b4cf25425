"""The loader's configs and splits, the data set's card facts, its warnings and keyword arguments."""

from __future__ import annotations

#: Every config, in the order :func:`list_configs` gives them; the first is the default.
CONFIGS: tuple[str, ...] = ("clips", "words", "segments", "frames", "cues", "prompts")
DEFAULT_CONFIG = "clips"
#: The name of the embedded sample.
SAMPLE_NAME = "dnia-sample"
#: Names that mean "the DNIA release, wherever it is on this machine".
DATASET_NAMES: tuple[str, ...] = ("dnia", "DNIA", "beyond-text/DNIA-dataset")
#: The split every row is in when the root has no splits table.
LONE_SPLIT = "train"
#: Order splits are listed in (others follow, sorted).
SPLIT_ORDER: tuple[str, ...] = ("train", "validation", "test")
#: Prompt modes of the ``prompts`` config that need no model output.
TEXT_ONLY_MODES: tuple[str, ...] = ("transcript",)

HOMEPAGE = "https://github.com/beyond-text/DNIA-dataset"
LICENSE = "apache-2.0"
DESCRIPTION = (
    "DNIA (Disfluent Navigational Instruction Audio): 500 spoken navigation instructions, "
    "each tagged LU (language uncertainty) or VU (vocal-tone uncertainty), with five "
    "next-step options A-E and a human-chosen label ('Beyond Text', TMLR 2024)."
)
CITATION = """@article{sun2024beyondtext,
  title   = {Beyond Text: Utilizing Vocal Cues to Improve Decision Making in {LLMs} for Robot Navigation Tasks},
  author  = {Sun, Xingpeng and Meng, Haoming and Chakraborty, Souradip and Bedi, Amrit Singh and Bera, Aniket},
  journal = {Transactions on Machine Learning Research},
  issn    = {2835-8856},
  year    = {2024},
  url     = {https://openreview.net/forum?id=ojWtq4n7Ag}
}"""

#: Keyword arguments :func:`load_dataset` accepts besides its named parameters.
KWARGS: dict[str, str] = {
    "cache_dir": "folder for the Arrow cache (default: dnia.paths.cache_dir() / 'datasets')",
    "keep_in_memory": "read the tables into memory instead of memory-mapping them",
    "download_mode": "'force_redownload' rebuilds the cache; 'reuse_dataset_if_exists' (default)",
    "num_proc": "processes that measure the audio when the cache is built (default 1)",
    "streaming": "return an IterableDataset(Dict) over the same tables",
    "embed_audio": "store each clip's audio bytes in the table instead of its path",
    "votes_path": "a votes CSV (clip_id,annotator,choice) for the label distributions "
    "(default: the root's own votes/, where it has some)",
    "rho": "how votes become label_distribution: 'votes' (normalised counts, the default) "
    "or 'dawid-skene' (the Dawid-Skene posterior)",
    "keep_unheard": "count the votes cast before the clip could have been heard too "
    "(left out by default, with a warning saying how many)",
    "prompt_modes": "the prompt modes of the prompts config (default: those that need no model)",
}


class DniaWarning(UserWarning):
    """Base class of the warnings :func:`load_dataset` gives."""


class MissingAudioWarning(DniaWarning):
    """Some clips have no audio file; their ``audio`` and audio facts are null."""


class MissingDerivedWarning(DniaWarning):
    """A derived table is absent, so its columns are left out."""


def list_configs(path: str = "dnia") -> list[str]:
    """The configs of DNIA, default first (like ``datasets.get_dataset_config_names``).

    Every config is listed whatever a root holds; loading ``words``,
    ``segments``, ``frames`` or ``cues`` needs ``dnia precompute-cues`` first.
    """
    return list(CONFIGS)
