"""``dnia plot``: one clip's waveform, per-second loudness and pitch, cues and segments.

The figure (matplotlib, Agg backend, no display needed) has five panels on
one time axis, seconds from the clip's start:

1. the waveform, with the sub-instructions as numbered spans (long ones in
   orange) and their text listed under the figure;
2. the per-second loudness (mean frame RMS, one step per second);
3. its consecutive-second changes ``|delta|`` at the time Algorithm 1
   reports them, with the threshold theta_l, the candidates and the cue;
4. the pitch tracker's F0 contour (dots; Praat's by default) and the
   per-second pitch (steps);
5. the pitch changes with theta_p, candidates and cue.

The first and last ``edge_exclusion_s`` seconds, where changes are ignored,
are shaded grey in every panel.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dnia.audio.decode import read_mono
from dnia.cues.clip import series_from_rows
from dnia.cues.detect import Change, candidates
from dnia.cues.features import FeatureSettings, SecondSeries, pitch_track
from dnia.cues.trackers import get_pitch_tracker
from dnia.errors import DniaError, StaleTableError
from dnia.fsutil import atomic_open
from dnia.root import Root, open_root

_CUE = "#d62728"
_CAND = "#ff9896"
_LONG = "#ff7f0e"
_SPAN = ("#c6dbef", "#e5eef8")


def _envelope(
    x: np.ndarray, sr: int, points: int = 4000
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Min/max envelope of ``x`` on ``points`` bins (fast to draw)."""
    n = x.size
    if n <= 2 * points:
        t = np.arange(n) / sr
        return t, x, x
    edges = np.linspace(0, n, points + 1).astype(np.int64)
    lo = np.minimum.reduceat(x, edges[:-1])
    hi = np.maximum.reduceat(x, edges[:-1])
    t = (edges[:-1] + edges[1:]) / 2 / sr
    return t, lo, hi


def _steps(ax: Any, series: SecondSeries, values: np.ndarray, **kw: Any) -> None:
    for t, v in zip(series.t, values):
        if math.isfinite(v):
            ax.hlines(v, t - 1.0, t, **kw)
            kw.pop("label", None)


def _changes(
    ax: Any,
    series: SecondSeries,
    values: np.ndarray,
    threshold: float,
    edge: float,
    cue: Change | None,
    unit: str,
) -> None:
    diffs = np.abs(np.diff(values))
    ts = series.t[1:]
    ok = np.isfinite(diffs)
    counted = (series.t[:-1] - 1.0 >= edge - 1e-9) & (ts <= series.duration_s - edge + 1e-9)
    sel = ok & ~counted
    ax.bar(
        ts[sel],
        diffs[sel],
        width=0.5,
        color="#e0e0e0",
        hatch="///",
        edgecolor="#9e9e9e",
        lw=0.5,
        label="ignored (a second in the edges)",
    )
    sel = ok & counted
    ax.bar(ts[sel], diffs[sel], width=0.5, color="#9e9e9e", label="|change| from the second before")
    cands = candidates(series.t, values, threshold, duration_s=series.duration_s, edge_s=edge)
    if cands:
        ax.bar(
            [c.time for c in cands],
            [c.delta for c in cands],
            width=0.5,
            color=_CAND,
            label="candidate (above the threshold)",
        )
    if cue is not None:
        ax.bar(
            [cue.time],
            [cue.delta],
            width=0.5,
            color=_CUE,
            label=f"cue: {cue.direction} {cue.delta:.3g} {unit} at {cue.time:.0f} s",
        )
    ax.axhline(
        threshold,
        color="black",
        linestyle="--",
        linewidth=1,
        label=f"threshold {threshold:g} {unit}",
    )
    top = max([threshold, *diffs[ok].tolist()]) if ok.any() else threshold
    ax.set_ylim(0, top * 1.15)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)


def _mark_cue(
    ax: Any, series: SecondSeries, values: np.ndarray, cue: Change | None, what: str
) -> None:
    """The two seconds a cue compares: the later one drawn red, a line at the reported time."""
    if cue is None:
        return
    i = int(np.argmin(np.abs(series.t - cue.time)))
    if i >= 1 and math.isfinite(values[i]) and math.isfinite(values[i - 1]):
        ax.annotate(
            "",
            xy=(cue.time - 0.5, values[i]),
            xytext=(cue.time - 1.5, values[i - 1]),
            arrowprops={"arrowstyle": "->", "color": _CUE, "lw": 1.5},
        )
        ax.hlines(values[i], cue.time - 1.0, cue.time, color=_CUE, lw=3)
    ax.axvline(
        cue.time,
        color=_CUE,
        lw=1,
        linestyle=":",
        label=f"{what} cue: {cue.direction} at {cue.time:.3f} s",
    )


def _shade_edges(ax: Any, duration: float, edge: float) -> None:
    if edge > 0:
        ax.axvspan(0, min(edge, duration), color="#bdbdbd", alpha=0.35, lw=0)
        ax.axvspan(max(0.0, duration - edge), duration, color="#bdbdbd", alpha=0.35, lw=0)


def plot_clip(
    out_path: str | Path,
    *,
    clip_id: str,
    samples: np.ndarray | None,
    sample_rate: int | None,
    frames: Sequence[Mapping[str, Any]],
    segments: Sequence[Mapping[str, Any]],
    cues: Mapping[str, Any],
    duration_s: float,
    features: FeatureSettings | None = None,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Draw one clip's cues to a PNG file.

    Parameters
    ----------
    out_path:
        The PNG to write (atomically).
    clip_id:
        For the title.
    samples, sample_rate:
        Mono samples in [-1, 1), shape (frames,), and Hz; ``None`` draws no
        waveform nor F0 contour (a root without the audio).
    frames, segments, cues:
        The clip's rows of the ``frames``, ``segments`` and ``cues`` tables.
    duration_s:
        The clip's duration in seconds.
    features:
        Pitch tracker settings for the F0 contour.
    """
    import matplotlib  # deferred: matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # deferred: matplotlib

    if not frames:
        raise DniaError(f"{clip_id}: no frames rows to plot")
    series = series_from_rows(frames, duration_s)
    segs = sorted(segments, key=lambda s: s["segment_index"])
    edge = float(cues["edge_exclusion_s"])
    audio = (samples, int(sample_rate)) if samples is not None and sample_rate else None
    fig, axes = _figure(plt, _listing(segs, edge), dpi)
    ax_w, ax_l, ax_dl, ax_p, ax_dp = axes
    _draw_waveform(ax_w, segs, audio)
    ax_w.set_title(
        title or f"{clip_id}: waveform, per-second loudness and pitch, Algorithm 1 cues",
        fontsize=11,
        loc="left",
    )
    _draw_loudness(
        ax_l, ax_dl, series, float(cues["loudness_threshold"]), edge, _cue(cues, "loudness")
    )
    _draw_pitch(
        ax_p,
        ax_dp,
        series,
        audio,
        features,
        (float(cues["pitch_threshold_hz"]), edge, _cue(cues, "pitch")),
    )
    _style_axes(axes, duration_s, edge, matplotlib.ticker.MultipleLocator)
    out_path = Path(out_path)
    with atomic_open(out_path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    plt.close(fig)
    return out_path


def _cue(cues: Mapping[str, Any], kind: str) -> Change | None:
    """The ``loudness`` or ``pitch`` cue of a ``cues`` row (``None`` when there is none)."""
    t = cues.get(f"{kind}_time")
    if t is None:
        return None
    return Change(float(t), float(cues[f"{kind}_delta"]), str(cues[f"{kind}_direction"]))


def _listing(segs: Sequence[Mapping[str, Any]], edge: float) -> str:
    """The text under the figure: the sub-instructions, numbered, with their spans."""
    lines = [
        f"{i + 1:>2}. [{s['start']:.3f}, {s['end']:.3f}] ({s['duration_s']:.2f} s)"
        f"{'  LONG' if s['is_long'] else ''}  {s['text']}"
        for i, s in enumerate(segs)
    ]
    wrapped = [textwrap.fill(line, 150, subsequent_indent=" " * 8) for line in lines]
    return "\n".join(
        [
            f"Sub-instructions (orange: is_long).  Grey: the first and last {edge:g} s; "
            "a change involving a second there is ignored by Algorithm 1.",
            *wrapped,
        ]
    )


def _figure(plt: Any, listing: str, dpi: int) -> tuple[Any, list[Any]]:
    """The figure: five panels sharing the time axis, ``listing`` under them."""
    n_text = listing.count("\n") + 1
    panel_h = 9.0  # inches of the five panels
    text_h = 0.16 * n_text + 0.3
    fig = plt.figure(figsize=(13, panel_h + 0.9 + text_h), dpi=dpi)
    total = panel_h + 0.9 + text_h
    gs = fig.add_gridspec(
        5,
        1,
        height_ratios=[2.2, 1.5, 1.3, 1.7, 1.3],
        hspace=0.12,
        left=0.07,
        right=0.985,
        top=1 - 0.45 / total,
        bottom=(text_h + 0.45) / total,
    )
    axes = [fig.add_subplot(gs[0])]
    for i in range(1, 5):
        axes.append(fig.add_subplot(gs[i], sharex=axes[0]))
    fig.text(
        0.07, (text_h + 0.02) / total, listing, va="top", ha="left", fontsize=8, family="monospace"
    )
    return fig, axes


def _draw_waveform(
    ax: Any, segs: Sequence[Mapping[str, Any]], audio: tuple[np.ndarray, int] | None
) -> None:
    """Panel 1: the waveform (``audio``: samples and Hz, or none) and the segment spans."""
    for i, s in enumerate(segs):
        color = _LONG if s["is_long"] else _SPAN[i % 2]
        ax.axvspan(s["start"], s["end"], color=color, alpha=0.55 if s["is_long"] else 0.8, lw=0)
        ax.axvline(s["start"], color="#6baed6", lw=0.6)
        ax.text(
            (s["start"] + s["end"]) / 2,
            0.97,
            str(i + 1),
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="top",
            fontsize=8,
            fontweight="bold",
        )
    if audio is not None:
        samples, sample_rate = audio
        t, lo, hi = _envelope(np.asarray(samples, dtype=np.float32), sample_rate)
        ax.fill_between(t, lo, hi, color="#1f3b5c", lw=0.3)
        peak = float(np.max(np.abs(samples))) if np.size(samples) else 1.0
        ax.set_ylim(-1.08 * max(peak, 1e-3), 1.25 * max(peak, 1e-3))
    else:
        ax.text(0.5, 0.5, "audio not available", transform=ax.transAxes, ha="center")
    ax.set_ylabel("amplitude")


def _draw_loudness(
    ax: Any, ax_delta: Any, series: SecondSeries, threshold: float, edge: float, cue: Change | None
) -> None:
    """Panels 2 and 3: the per-second loudness, and its changes against ``threshold``."""
    _steps(ax, series, series.loudness, color="#2ca02c", lw=2, label="mean frame RMS per second")
    _mark_cue(ax, series, series.loudness, cue, "loudness")
    ax.set_ylabel("loudness\n(RMS)")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    _changes(ax_delta, series, series.loudness, threshold, edge, cue, "")
    ax_delta.set_ylabel("|Δ loudness|")


def _draw_pitch(
    ax: Any,
    ax_delta: Any,
    series: SecondSeries,
    audio: tuple[np.ndarray, int] | None,
    features: FeatureSettings | None,
    detection: tuple[float, float, Change | None],
) -> None:
    """Panels 4 and 5: the F0 contour and per-second pitch, and its changes.

    ``detection`` is the threshold (Hz), the edge (s) and the cue.
    """
    threshold, edge, cue = detection
    features = features or FeatureSettings()
    voicing = get_pitch_tracker(features.pitch_tracker).voicing
    if audio is not None:
        times, f0 = pitch_track(np.asarray(audio[0]), audio[1], features)
        what = (
            "Praat F0 (voiced frames)" if voicing else f"{features.pitch_tracker} F0 (all frames)"
        )
        ax.plot(times, f0, ".", ms=1.8, color="#9467bd", alpha=0.6, label=what)
    label = "mean voiced F0 per second" if voicing else "mean F0 estimate per second"
    _steps(ax, series, series.pitch_hz, color="#4b0082", lw=2, label=label)
    _mark_cue(ax, series, series.pitch_hz, cue, "pitch")
    ax.set_ylabel("pitch (Hz)")
    top = float(np.nanmax(series.pitch_hz, initial=0.0))  # piptrack's reach 4 kHz
    ax.set_ylim(0, max(features.pitch_ceiling_hz, top) * 1.05)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    _changes(ax_delta, series, series.pitch_hz, threshold, edge, cue, "Hz")
    ax_delta.set_ylabel("|Δ pitch| (Hz)")
    ax_delta.set_xlabel("time (s)")


def _style_axes(axes: list[Any], duration_s: float, edge: float, locator: Any) -> None:
    """The shared look: edges shaded, limits, grid, tick labels on the last panel only."""
    for ax in axes:
        _shade_edges(ax, duration_s, edge)
        ax.set_xlim(0, duration_s)
        ax.grid(axis="x", color="#eeeeee", lw=0.6)
        ax.tick_params(labelsize=8)
        ax.yaxis.label.set_size(9)
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    axes[-1].xaxis.set_major_locator(locator(1.0 if duration_s <= 40 else 5.0))


def plot_root_clip(root: Any, clip_id: str, out_path: str | Path, *, dpi: int = 120) -> Path:
    """Plot clip ``clip_id`` of a root from its derived tables (and its audio where present).

    Raises
    ------
    DniaError
        The tables are missing, the clip is not in them, or they are stale
        for its audio (:class:`~dnia.errors.StaleTableError`).
    """
    from dnia.store import read_table  # deferred: pyarrow via dnia.store

    root = root if isinstance(root, Root) else open_root(root)
    tables = {}
    for name in ("frames", "segments", "cues"):
        path = root.derived(name)
        if not path.is_file():
            raise DniaError(
                f"{path}: not found; compute it with 'dnia precompute-cues {root.path}'"
            )
        tables[name] = read_table(path, name)
    cues_rows = [r for r in tables["cues"][0].to_pylist() if r["clip_id"] == clip_id]
    if not cues_rows:
        known = [r["clip_id"] for r in tables["cues"][0].to_pylist()]
        few = ", ".join(known[:8]) + (" ..." if len(known) > 8 else "")
        raise DniaError(f"{clip_id}: not in {root.derived('cues')} (it holds {few or 'no clips'})")
    frames = [r for r in tables["frames"][0].to_pylist() if r["clip_id"] == clip_id]
    segments = [r for r in tables["segments"][0].to_pylist() if r["clip_id"] == clip_id]
    prov = tables["cues"][1]
    duration = (prov.get("durations_s") or {}).get(clip_id)
    if duration is None:
        duration = max((s["end"] for s in segments), default=max(r["t"] for r in frames))
    settings = _feature_settings(tables["frames"][1])
    samples = sr = None
    rec = next((r for r in root.records() if r.clip_id == clip_id), None)
    audio = root.audio_path(rec) if rec is not None else None
    if audio is not None and audio.is_file():
        samples, sr, sha, _ = read_mono(audio)
        recorded = (prov.get("audio_sha256") or {}).get(clip_id)
        if recorded is not None and recorded != sha:
            raise StaleTableError(
                f"{root.derived('cues')}: computed from other audio than {audio} now holds; "
                f"recompute with 'dnia precompute-cues {root.path}'"
            )
    return plot_clip(
        out_path,
        clip_id=clip_id,
        samples=samples,
        sample_rate=sr,
        frames=frames,
        segments=segments,
        cues=cues_rows[0],
        duration_s=float(duration),
        features=settings,
        dpi=dpi,
    )


def _feature_settings(frames_prov: Mapping[str, Any]) -> FeatureSettings:
    """The settings the frames were measured with (their tracker too), else the defaults."""
    try:
        return FeatureSettings.from_dict(frames_prov.get("parameters") or {})
    except (TypeError, ValueError):
        return FeatureSettings()
