"""How far the listeners agree: the figures ``dnia annotate stats`` reports.

From vote rows ``(clip_id, annotator, choice)``:

* Krippendorff's alpha, nominal, over every clip and over the LU and VU clips
  separately (the ``krippendorff`` package, from each clip's counts of A..E);
* Fleiss' kappa (statsmodels) on the clips that share the most common vote
  count, since Fleiss' kappa needs every subject rated equally often;
* the Shannon entropy of each clip's votes, in bits (0 = unanimous,
  log2(5) = 2.32 = spread evenly over the five options);
* how often the clip's vote majority is the release's label;
* each annotator's vote count and Dawid-Skene reliability
  (:mod:`dnia.annotate.dawid_skene`).

A figure that is undefined (too few pairable votes, every vote the same
option) is ``None``, never NaN.  ``krippendorff``, statsmodels and numpy are
imported when a figure is computed, so importing this module stays fast.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from dnia.annotate.dawid_skene import check_votes, dawid_skene
from dnia.errors import DniaError
from dnia.labels import Vote
from dnia.vocabulary import LETTERS, UNCERTAINTY_TYPES

#: How many of the highest-entropy clips :meth:`AgreementStats.lines` names.
TOP_ENTROPY = 5


@dataclass(frozen=True)
class AgreementStats:
    """Agreement figures for one set of votes.

    Attributes
    ----------
    n_votes, n_clips, n_annotators:
        Counts of vote rows, distinct voted clips and distinct annotators.
    votes_per_clip:
        clip -> number of votes.
    alpha:
        ``"all"``, ``"LU"``, ``"VU"`` -> Krippendorff's alpha (nominal,
        unitless, -1..1), ``None`` where undefined.
    fleiss:
        ``{"kappa": float | None, "clips": int, "votes_per_clip": int | None}``:
        Fleiss' kappa on the clips with the most common vote count.
    entropy_bits:
        clip -> Shannon entropy of its vote counts, bits.
    mean_entropy_bits:
        Mean of ``entropy_bits`` over the clips (bits), ``None`` with no clips.
    majority:
        ``{"agree", "compared", "ties", "rate"}``: of the clips with a release
        label, how many have a unique vote majority (``compared``), how many of
        those equal the label (``agree``), how many are tied (``ties``), and
        ``agree / compared`` (``None`` when nothing was compared).
    annotators:
        annotator -> ``{"votes": int, "reliability": float | None}``
        (Dawid-Skene probability, 0..1, that their vote is the true option).
    timeouts:
        clip -> presentations that timed out without a vote.
    notes:
        Lines saying which votes were left out of these figures and why
        (:meth:`dnia.labels.VoteTally.notes`), as given.
    """

    n_votes: int
    n_clips: int
    n_annotators: int
    votes_per_clip: dict[str, int]
    alpha: dict[str, float | None]
    fleiss: dict[str, object]
    entropy_bits: dict[str, float]
    mean_entropy_bits: float | None
    majority: dict[str, object]
    annotators: dict[str, dict[str, object]]
    timeouts: dict[str, int]
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """All fields as JSON-safe Python (a NaN or infinity becomes ``None``)."""
        return _json_safe(asdict(self))

    def lines(self) -> list[str]:
        """A short human-readable report, one figure per line, for the CLI."""
        if self.n_votes == 0:
            out = ["votes: none"]
        else:
            out = [
                _votes_line(self),
                "Krippendorff's alpha (nominal): "
                + ", ".join(f"{k} {_fmt(v)}" for k, v in self.alpha.items()),
                _fleiss_line(self.fleiss),
                _entropy_line(self.entropy_bits, self.mean_entropy_bits),
                _majority_line(self.majority),
                _reliability_line(self.annotators),
            ]
        if self.timeouts:
            total = sum(self.timeouts.values())
            out.append(f"timeouts: {total} timed-out presentations on {len(self.timeouts)} clips")
        return out + list(self.notes)


def _json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None``, containers rebuilt."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _fmt(value: object, digits: int = 3) -> str:
    """A figure for a report line: ``n/a`` for ``None``."""
    return "n/a" if value is None else f"{value:.{digits}f}"


def _votes_line(s: AgreementStats) -> str:
    """``votes: N from A annotators on C clips (votes per clip: min .., median .., max ..)``."""
    per = sorted(s.votes_per_clip.values())
    return (
        f"votes: {s.n_votes} from {s.n_annotators} annotators on {s.n_clips} clips "
        f"(votes per clip: min {per[0]}, median {statistics.median(per):g}, max {per[-1]})"
    )


def _fleiss_line(fleiss: Mapping[str, object]) -> str:
    """``Fleiss' kappa: K on C clips with V votes each``."""
    if not fleiss["clips"]:
        return "Fleiss' kappa: n/a (no clip has 2 or more votes)"
    return (
        f"Fleiss' kappa: {_fmt(fleiss['kappa'])} on {fleiss['clips']} clips "
        f"with {fleiss['votes_per_clip']} votes each"
    )


def _entropy_line(entropy: Mapping[str, float], mean: float | None) -> str:
    """``vote entropy: mean .. bits; highest: clip e, ...``."""
    top = sorted(entropy.items(), key=lambda kv: (-kv[1], kv[0]))[:TOP_ENTROPY]
    named = ", ".join(f"{clip} {bits:.2f}" for clip, bits in top)
    return f"vote entropy: mean {_fmt(mean)} bits; highest: {named}"


def _majority_line(majority: Mapping[str, object]) -> str:
    """``majority vote = release label: agree/compared (rate%); T ties``."""
    rate = majority["rate"]
    pct = "n/a" if rate is None else f"{100 * float(rate):.1f}%"  # type: ignore[arg-type]
    return (
        f"majority vote = release label: {majority['agree']}/{majority['compared']} clips "
        f"({pct}); {majority['ties']} tied"
    )


def _reliability_line(annotators: Mapping[str, Mapping[str, object]]) -> str:
    """``reliability (Dawid-Skene): min .. (name), median .., max .. (name)``."""
    known = sorted(
        (float(a["reliability"]), name)  # type: ignore[arg-type]
        for name, a in annotators.items()
        if a["reliability"] is not None
    )
    if not known:
        return "reliability (Dawid-Skene): n/a (not fitted: --no-reliability, or fewer than 2 annotators)"
    median = statistics.median(r for r, _ in known)
    return (
        f"reliability (Dawid-Skene): min {known[0][0]:.3f} ({known[0][1]}), "
        f"median {median:.3f}, max {known[-1][0]:.3f} ({known[-1][1]})"
    )


def vote_counts(votes: Sequence[Vote]) -> dict[str, list[int]]:
    """Each clip's vote counts over A..E.

    Parameters
    ----------
    votes:
        ``(clip_id, annotator, choice)`` rows, choice a letter A-E.

    Returns
    -------
    dict
        clip_id -> 5 counts (votes) in A..E order, clips in first-seen order.

    Raises
    ------
    DniaError
        A choice is not a letter A-E.
    """
    index: dict[str, int] = {letter: i for i, letter in enumerate(LETTERS)}
    out: dict[str, list[int]] = {}
    for clip, _annotator, choice in check_votes(votes):
        out.setdefault(clip, [0] * len(LETTERS))[index[choice]] += 1
    return out


def entropy_bits(counts: Sequence[int]) -> float:
    """Shannon entropy of a vote-count vector, in bits.

    Parameters
    ----------
    counts:
        Non-negative vote counts, at least one of them positive.

    Returns
    -------
    float
        ``-sum p log2 p`` over the non-zero proportions ``p`` (bits); 0 for a
        unanimous vote, ``log2(k)`` for votes spread evenly over ``k`` options.
    """
    if any(c < 0 for c in counts):
        raise DniaError(f"vote counts must be non-negative, got {list(counts)}")
    total = sum(counts)
    if total <= 0:
        raise DniaError(f"entropy needs at least one vote, got counts {list(counts)}")
    return max(0.0, -sum(c / total * math.log2(c / total) for c in counts if c > 0))


def _alpha_from_counts(counts: Sequence[Sequence[int]]) -> float | None:
    """Nominal Krippendorff's alpha from per-clip A..E counts; ``None`` where undefined."""
    pairable = [list(row) for row in counts if sum(row) >= 2]
    if sum(sum(row) for row in pairable) < 2:
        return None
    import krippendorff  # deferred: krippendorff pulls in numpy
    import numpy as np  # deferred: numpy is only needed for a figure

    matrix = np.asarray(pairable, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = float(
            krippendorff.alpha(
                value_counts=matrix,
                value_domain=list(LETTERS),
                level_of_measurement="nominal",
            )
        )
    return value if math.isfinite(value) else None


def krippendorff_alpha(votes: Sequence[Vote]) -> float | None:
    """Krippendorff's alpha, nominal, of the votes (clips are units, letters are values).

    Parameters
    ----------
    votes:
        ``(clip_id, annotator, choice)`` rows, choice a letter A-E.

    Returns
    -------
    float or None
        Alpha (unitless, 1 = perfect agreement, 0 = chance); ``None`` when it
        is undefined: fewer than two pairable values (votes on clips that
        have 2 or more), or no disagreement expected (every vote the same).
    """
    return _alpha_from_counts(list(vote_counts(votes).values()))


def _fleiss_from_counts(counts: Sequence[Sequence[int]]) -> tuple[float | None, int, int | None]:
    """:func:`fleiss_kappa_equal` from per-clip A..E counts."""
    totals = Counter(sum(row) for row in counts if sum(row) >= 2)
    if not totals:
        return None, 0, None
    n = max(totals, key=lambda total: (totals[total], total))
    table = [list(row) for row in counts if sum(row) == n]
    import numpy as np  # deferred: numpy is only needed for a figure
    from statsmodels.stats.inter_rater import fleiss_kappa  # deferred: statsmodels is heavy

    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = float(fleiss_kappa(np.asarray(table, dtype=float), method="fleiss"))
    return (kappa if math.isfinite(kappa) else None), len(table), n


def fleiss_kappa_equal(votes: Sequence[Vote]) -> tuple[float | None, int, int | None]:
    """Fleiss' kappa on the clips with the most common vote count.

    Parameters
    ----------
    votes:
        ``(clip_id, annotator, choice)`` rows, choice a letter A-E.

    Returns
    -------
    tuple
        ``(kappa, clips, count)``: Fleiss' kappa (unitless; ``None`` when
        undefined), the number of clips it used, and their vote count: the
        most common count among clips with 2 or more votes, the larger on a
        tie (``None`` when no clip has 2 votes).
    """
    return _fleiss_from_counts(list(vote_counts(votes).values()))


def _majority(counts: Mapping[str, Sequence[int]], release: Mapping[str, str | None]) -> dict:
    """The ``majority`` figure of :class:`AgreementStats`."""
    agree = compared = ties = 0
    for clip, row in counts.items():
        label = release.get(clip)
        if label is None:
            continue
        if label not in LETTERS:
            raise DniaError(f"clip {clip!r}: release label {label!r} is not one of A-E")
        top = max(row)
        if row.count(top) > 1:
            ties += 1
            continue
        compared += 1
        agree += LETTERS[row.index(top)] == label
    rate = agree / compared if compared else None
    return {"agree": agree, "compared": compared, "ties": ties, "rate": rate}


def _alpha_by_group(
    counts: Mapping[str, Sequence[int]], uncertainty: Mapping[str, str | None]
) -> dict[str, float | None]:
    """Alpha over all clips and over each uncertainty type's clips."""
    for clip in counts:
        tag = uncertainty.get(clip)
        if tag is not None and tag not in UNCERTAINTY_TYPES:
            raise DniaError(f"clip {clip!r}: uncertainty {tag!r} is not one of LU, VU")
    out = {"all": _alpha_from_counts(list(counts.values()))}
    for tag in UNCERTAINTY_TYPES:
        out[tag] = _alpha_from_counts([c for k, c in counts.items() if uncertainty.get(k) == tag])
    return out


def _annotators(rows: Sequence[Vote], with_reliability: bool) -> dict[str, dict[str, object]]:
    """annotator -> vote count and Dawid-Skene reliability (``None`` when not fitted)."""
    per = Counter(annotator for _clip, annotator, _choice in rows)
    reliability: Mapping[str, float] = {}
    if with_reliability and len(per) >= 2:
        reliability = dawid_skene(rows).reliability
    return {
        name: {"votes": per[name], "reliability": reliability.get(name)} for name in sorted(per)
    }


def _timeouts(timeouts: Mapping[str, int] | None) -> dict[str, int]:
    """The timeouts, checked: clip -> non-negative count, zero counts dropped."""
    out: dict[str, int] = {}
    for clip, n in (timeouts or {}).items():
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise DniaError(
                f"clip {clip!r}: timeout count must be a non-negative integer, got {n!r}"
            )
        if n:
            out[str(clip)] = n
    return out


def count_agreement(
    counts: Mapping[str, Sequence[int]],
    *,
    uncertainty: Mapping[str, str | None],
    release: Mapping[str, str | None],
) -> dict[str, Any]:
    """The figures that need only each clip's vote counts (what a dataset card holds).

    Parameters
    ----------
    counts:
        clip -> votes for A..E.
    uncertainty, release:
        As :func:`agreement_stats`.

    Returns
    -------
    dict
        ``n_votes``, ``n_clips``, ``alpha`` (all/LU/VU), ``fleiss`` (as
        :class:`AgreementStats`), ``mean_entropy_bits``, ``majority``.
    """
    counts = {clip: [int(c) for c in row] for clip, row in counts.items() if sum(row) > 0}
    kappa, fleiss_clips, fleiss_n = _fleiss_from_counts(list(counts.values()))
    entropy = [entropy_bits(row) for row in counts.values()]
    return {
        "n_votes": sum(sum(row) for row in counts.values()),
        "n_clips": len(counts),
        "alpha": _alpha_by_group(counts, uncertainty),
        "fleiss": {"kappa": kappa, "clips": fleiss_clips, "votes_per_clip": fleiss_n},
        "mean_entropy_bits": statistics.fmean(entropy) if entropy else None,
        "majority": _majority(counts, release),
    }


def agreement_stats(
    votes: Sequence[Vote],
    *,
    uncertainty: Mapping[str, str | None],
    release: Mapping[str, str | None],
    timeouts: Mapping[str, int] | None = None,
    with_reliability: bool = True,
    notes: Sequence[str] = (),
) -> AgreementStats:
    """Every agreement figure of the votes.

    Parameters
    ----------
    votes:
        ``(clip_id, annotator, choice)`` rows, choice a letter A-E.
    uncertainty:
        clip -> ``"LU"``, ``"VU"`` or ``None``; selects the clips of the
        per-type alphas (a clip missing here is in neither).
    release:
        clip -> the release's label letter, or ``None`` for an unlabelled clip
        (not compared with the vote majority).
    timeouts:
        clip -> presentations that timed out, reported as given.
    with_reliability:
        Fit Dawid-Skene for each annotator's reliability (needs 2 or more
        annotators; otherwise reliability is ``None``).

    Returns
    -------
    AgreementStats
        The figures; with no votes, every figure that needs votes is ``None``.
    """
    rows = check_votes(votes)
    counts = vote_counts(rows)
    entropy = {clip: entropy_bits(row) for clip, row in counts.items()}
    kappa, fleiss_clips, fleiss_n = _fleiss_from_counts(list(counts.values()))
    annotators = _annotators(rows, with_reliability)
    return AgreementStats(
        n_votes=len(rows),
        n_clips=len(counts),
        n_annotators=len(annotators),
        votes_per_clip={clip: sum(row) for clip, row in counts.items()},
        alpha=_alpha_by_group(counts, uncertainty),
        fleiss={"kappa": kappa, "clips": fleiss_clips, "votes_per_clip": fleiss_n},
        entropy_bits=entropy,
        mean_entropy_bits=statistics.fmean(entropy.values()) if entropy else None,
        majority=_majority(counts, release),
        annotators=annotators,
        timeouts=_timeouts(timeouts),
        notes=list(notes),
    )
