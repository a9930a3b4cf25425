"""The dataset card of an export reports the listeners' agreement, computed from the votes."""

from __future__ import annotations

from pathlib import Path

from dnia.annotate.stats import krippendorff_alpha
from dnia.export import export
from tests.annotate.study_roots import cast_votes, sample_root
from tests.annotate.test_loader_votes import PLAN


def test_the_card_holds_the_agreement_figures_of_the_roots_votes(
    tmp_path: Path, private_cache: Path
) -> None:
    root = sample_root(tmp_path / "root")
    cast_votes(root, PLAN)
    out = tmp_path / "hf"
    export(root, "hf", out)
    card = (out / "README.md").read_text(encoding="utf-8")
    votes = [(c, who, x) for who, clips in PLAN.items() for c, x in clips.items()]
    alpha = krippendorff_alpha(votes)
    assert alpha is not None
    assert "Listeners' votes: 10 on 2 clips (5.0 per clip on average)." in card
    assert f"Krippendorff's alpha (nominal): {alpha:.3f} overall" in card
    assert "Fleiss' kappa:" in card and "on the 2 clips with 5 votes each" in card
    assert "`votes` holds listeners' vote counts on 2 of 10 rows" in card


def test_a_card_without_votes_says_there_are_none(tmp_path: Path, private_cache: Path) -> None:
    root = sample_root(tmp_path / "root")
    out = tmp_path / "hf"
    export(root, "hf", out)
    card = (out / "README.md").read_text(encoding="utf-8")
    assert "Listeners' votes: none in this export, so no agreement figures" in card
