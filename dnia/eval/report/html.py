"""``report.html``: one self-contained page to read the report and listen to the clips.

The page (inline CSS and JavaScript, no network, no CDN: it opens from
``file://`` anywhere) holds

* the lines on what it could not show (no root, no audio: :mod:`~dnia.eval.report.html_clips`);
* two plots as inline SVG: the winning rate per model and mode (All, VU, LU,
  with the bootstrap 95 % intervals) and the choice distribution per mode
  beside the human labels;
* every table of ``report.md``, converted from its Markdown (:func:`markdown_html`);
* a filterable list of the clips (group LU/VU, model, mode, "model disagrees
  with the listeners", a text search): each with its audio player (a link
  relative to the report's folder), transcription, options, cue block, the
  human label and rho* against each model's rho as bars, and each model's
  reasoning and attack paraphrase where the mode had them.

The clips travel as JSON inside the page and are drawn by its script, 50 at
a time.  The template is ``report_template.html`` beside this module.
"""

from __future__ import annotations

import html
import json
import re
from importlib import resources
from string import Template

from dnia.eval.report.compute import REPORT_GROUPS, ReportData
from dnia.eval.report.html_clips import ClipEntries
from dnia.vocabulary import LETTERS

TEMPLATE = "report_template.html"
#: The bars' colours of the plots: All, VU, LU; and A..E of the choice distribution.
GROUP_COLOURS = {"All": "#4c6a8a", "VU": "#e07b53", "LU": "#5a9bd8"}
LETTER_COLOURS = ("#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1")
NO_AUDIO = "No audio player for this clip (see the notes at the top of the page)."


def _inline(text: str) -> str:
    """One line of report.md as HTML: escaped, with `code` spans and **bold**."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]*)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table(lines: list[str]) -> str:
    """A Markdown pipe table (header, separator, rows) as an HTML table."""
    head = "".join(f"<th>{_inline(c)}</th>" for c in _cells(lines[0]))
    body = [
        "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in _cells(line)) + "</tr>"
        for line in lines[2:]
    ]
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def markdown_html(text: str) -> str:
    """The Markdown of ``report.md`` as HTML: headings, paragraphs, lists and pipe tables.

    Only what :mod:`~dnia.eval.report.markdown` writes is understood; other
    text is kept as escaped paragraphs.  The top heading is dropped (the
    page has its own title).
    """
    parts: list[str] = []
    for block in re.split(r"\n\s*\n", text.strip()):
        lines = [ln for ln in block.splitlines() if ln.strip()]
        if not lines:
            continue
        if lines[0].startswith("#"):
            level = len(lines[0]) - len(lines[0].lstrip("#"))
            if level > 1:
                tag = f"h{min(level, 4)}"
                parts.append(f"<{tag}>{_inline(lines[0].lstrip('#').strip())}</{tag}>")
            lines = lines[1:]
            if not lines:
                continue
        if all(ln.lstrip().startswith("|") for ln in lines) and len(lines) >= 2:
            parts.append(_table(lines))
        elif all(ln.lstrip().startswith(("- ", "* ")) for ln in lines):
            items = "".join(f"<li>{_inline(ln.lstrip()[2:])}</li>" for ln in lines)
            parts.append(f"<ul>{items}</ul>")
        else:
            parts.append(f"<p>{_inline(' '.join(ln.strip() for ln in lines))}</p>")
    return "\n".join(parts)


def _svg_text(x: float, y: float, text: str, anchor: str = "start", size: int = 11) -> str:
    return (
        f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}">'
        f"{html.escape(text)}</text>"
    )


def winning_rate_svg(data: ReportData, width: int = 760) -> str:
    """Horizontal bars: the winning rate of each model and mode, per group, with 95 % intervals."""
    rows = [(m, mode) for m in data.models for mode in data.modes[m]]
    left, right, bar, gap = 300, 40, 7, 8
    row_h = bar * len(REPORT_GROUPS) + gap
    height = 40 + row_h * len(rows)
    plot_w = width - left - right
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'role="img" aria-label="Winning rate per model and mode">'
    ]
    for pct in (0, 25, 50, 75, 100):
        x = left + plot_w * pct / 100
        out.append(f'<line x1="{x:.1f}" y1="22" x2="{x:.1f}" y2="{height - 10}" stroke="#dde1e6"/>')
        out.append(_svg_text(x, 16, f"{pct}%", "middle"))
    for i, (model, mode) in enumerate(rows):
        y0 = 26 + i * row_h
        name = f"{model} {mode}" if len(data.models) > 1 else mode
        out.append(_svg_text(left - 6, y0 + row_h / 2, name[:48], "end"))
        for j, group in enumerate(REPORT_GROUPS):
            cell = data.cell(model, mode, group)
            if cell is None:
                continue
            y = y0 + j * bar
            w = plot_w * cell.winning_rate
            out.append(
                f'<rect x="{left}" y="{y}" width="{w:.1f}" height="{bar - 1}" '
                f'fill="{GROUP_COLOURS[group]}"><title>{html.escape(model)} {html.escape(mode)} '
                f"{group}: {100 * cell.winning_rate:.2f}% [{100 * cell.ci_low:.1f}, "
                f"{100 * cell.ci_high:.1f}], n={cell.n}</title></rect>"
            )
            lo, hi = left + plot_w * cell.ci_low, left + plot_w * cell.ci_high
            mid = y + (bar - 1) / 2
            out.append(
                f'<line x1="{lo:.1f}" y1="{mid:.1f}" x2="{hi:.1f}" y2="{mid:.1f}" stroke="#222"/>'
            )
    out.append(_legend(list(GROUP_COLOURS.items()), left, height - 2))
    out.append("</svg>")
    return "".join(out)


def _legend(items: list[tuple[str, str]], x: float, y: float) -> str:
    parts = []
    for name, colour in items:
        parts.append(f'<rect x="{x:.1f}" y="{y - 8:.1f}" width="10" height="8" fill="{colour}"/>')
        parts.append(_svg_text(x + 13, y, name))
        x += 20 + 7 * len(name)
    return "".join(parts)


def choice_svg(data: ReportData, width: int = 760) -> str:
    """Stacked bars: how often each mode's pick was A..E, beside the human labels (all clips)."""
    rows: list[tuple[str, list[int]]] = [("human labels", [data.human["All"][x] for x in LETTERS])]
    for model in data.models:
        for mode in data.modes[model]:
            cell = data.cell(model, mode, "All")
            if cell is not None:
                name = f"{model} {mode}" if len(data.models) > 1 else mode
                rows.append((name, [getattr(cell, x) for x in LETTERS]))
    left, right, bar = 300, 40, 14
    height = 40 + (bar + 4) * len(rows)
    plot_w = width - left - right
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'role="img" aria-label="Choice distribution per mode">'
    ]
    for i, (name, counts) in enumerate(rows):
        y = 12 + i * (bar + 4)
        out.append(_svg_text(left - 6, y + bar - 3, name[:48], "end"))
        total, x = sum(counts) or 1, float(left)
        for letter, n, colour in zip(LETTERS, counts, LETTER_COLOURS):
            w = plot_w * n / total
            out.append(
                f'<rect x="{x:.1f}" y="{y}" width="{w:.1f}" height="{bar}" fill="{colour}">'
                f"<title>{html.escape(name)}: {letter} {n} of {total}</title></rect>"
            )
            x += w
    out.append(_legend(list(zip(LETTERS, LETTER_COLOURS)), left, height - 6))
    out.append("</svg>")
    return "".join(out)


def _options(values: list[str]) -> str:
    return "".join(f'<option value="{html.escape(v)}">{html.escape(v)}</option>' for v in values)


def page(data: ReportData, markdown_text: str, entries: ClipEntries, title: str) -> str:
    """The text of ``report.html``: notes, plots, the tables of ``markdown_text`` and the clips."""
    notes = ""
    if entries.notes:
        items = "".join(f"<li>{html.escape(n)}</li>" for n in entries.notes)
        notes = f'<section class="notes" id="notes"><ul>{items}</ul></section>'
    modes = list(dict.fromkeys(mode for m in data.models for mode in data.modes[m]))
    payload = {"letters": list(LETTERS), "clips": entries.clips, "no_audio": NO_AUDIO}
    # "<" escaped so that no text of a clip can close the script element
    blob = json.dumps(payload, ensure_ascii=False, allow_nan=False).replace("<", "\\u003c")
    plots = (
        "<h3>Winning rate (bars: All, VU, LU; lines: bootstrap 95 % intervals)</h3>"
        + winning_rate_svg(data)
        + "<h3>Choice distribution (top log-probability choice, all clips)</h3>"
        + choice_svg(data)
    )
    template = Template(resources.files(__package__).joinpath(TEMPLATE).read_text("utf-8"))
    return template.substitute(
        title=html.escape(title),
        notes=notes,
        plots=plots,
        tables=markdown_html(markdown_text),
        model_options=_options(list(data.models)),
        mode_options=_options(modes),
        data=blob,
    )
