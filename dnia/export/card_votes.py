"""The dataset card's sentence on the listeners' agreement, from an export's ``votes`` column."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pyarrow as pa

from dnia.export.built import uncertainty_names


def agreement_text(clips: pa.Table) -> str:
    """How far the listeners agree, from the ``votes`` column (:func:`dnia.annotate.stats.count_agreement`)."""
    ids = clips.column("clip_id").to_pylist()
    votes = clips.column("votes").to_pylist()
    counts = {c: v for c, v in zip(ids, votes) if v is not None and sum(v) > 0}
    if not counts:
        return (
            "Listeners' votes: none in this export, so no agreement figures; `dnia annotate` "
            "collects them."
        )
    try:
        from dnia.annotate.stats import count_agreement  # deferred: krippendorff, statsmodels
    except ImportError:  # pragma: no cover - the annotate extra is absent
        return "Listeners' votes: agreement figures need the annotate extra (pip install 'dnia[annotate]')."
    kinds = uncertainty_names(clips.column("uncertainty").to_pylist())
    answers = clips.column("answer").to_pylist()
    fig = count_agreement(
        counts, uncertainty=dict(zip(ids, kinds)), release=dict(zip(ids, answers))
    )
    return _agreement_sentence(fig)


def _figure(x: float | None) -> str:
    return "undefined" if x is None else f"{x:.3f}"


def _agreement_sentence(fig: Mapping[str, Any]) -> str:
    """The card's sentence of listener agreement figures."""
    alpha, fleiss, major = fig["alpha"], fig["fleiss"], fig["majority"]
    per_clip = fig["n_votes"] / fig["n_clips"]
    parts = [
        f"Listeners' votes: {fig['n_votes']} on {fig['n_clips']} clips "
        f"({per_clip:.1f} per clip on average).",
        f"Krippendorff's alpha (nominal): {_figure(alpha['all'])} overall, "
        f"{_figure(alpha['LU'])} on LU clips, {_figure(alpha['VU'])} on VU clips.",
    ]
    if fleiss["clips"]:
        parts.append(
            f"Fleiss' kappa: {_figure(fleiss['kappa'])} on the {fleiss['clips']} clips with "
            f"{fleiss['votes_per_clip']} votes each."
        )
    if fig["mean_entropy_bits"] is not None:
        parts.append(
            f"Mean entropy of a clip's votes: {fig['mean_entropy_bits']:.2f} bits "
            "(0 unanimous, 2.32 spread evenly)."
        )
    if major["compared"]:
        parts.append(
            f"The vote majority is the release's label on {major['agree']} of "
            f"{major['compared']} clips ({major['ties']} clips tied)."
        )
    return " ".join(parts)
