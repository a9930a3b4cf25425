"""``dnia annotate``: run a listening study and collect human label distributions.

``invite``, ``annotators``, ``serve``, ``export`` and ``stats``; every one
takes ``--db URL`` (default SQLite at ``ROOT/votes/votes.sqlite``).  The
store, the web app and the statistics are imported inside the commands, so
``dnia annotate --help`` needs none of the ``annotate`` extra.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from dnia.cli.common import handle_errors, root_argument
from dnia.cli.guard import DatabaseUrl
from dnia.errors import DependencyError, DniaError, NothingToDoError

_DB_HELP = (
    "The vote database as an SQLAlchemy URL: sqlite:///PATH, or postgresql://USER@HOST/DB for a "
    "study served from several machines.  [default: SQLite at ROOT/votes/votes.sqlite]"
)

db_option = click.option("--db", "db", type=DatabaseUrl(), default=None, help=_DB_HELP)


def _store(root: str, db: str | None, *, create: bool, read_only: bool = False) -> Any:
    """The vote store of ``root`` (the root checked first); ``read_only`` never creates,
    upgrades or writes anything (``annotators`` without ``--revoke``, ``stats``, ``export``)."""
    from dnia.root import open_root  # deferred: keeps --help light

    open_root(root)
    try:
        from dnia.annotate.store import VoteStore  # deferred: sqlalchemy
    except ImportError as exc:
        raise DependencyError(
            f"dnia annotate needs the annotate extra ({exc.name} is missing): "
            "pip install 'dnia[annotate]'"
        ) from None
    return VoteStore.for_root(root, db, create=create, read_only=read_only)


@click.group("annotate", context_settings={"help_option_names": ["-h", "--help"]})
def annotate_group() -> None:
    """Run a listening study in the browser and collect votes per clip.

    \b
    dnia annotate invite ROOT NAME      register a listener, print their link
    dnia annotate serve ROOT            the web app (prints the admin link)
    dnia annotate annotators ROOT       listeners and their progress (--revoke NAME)
    dnia annotate export ROOT --out F   the votes CSV (clip_id,annotator,choice,...)
    dnia annotate stats ROOT            votes per clip, Krippendorff's alpha, Fleiss' kappa,
                                        entropy, majority vs the release, Dawid-Skene reliability

    Votes go to ROOT/votes/votes.sqlite unless --db names another database;
    load_dataset, dnia export and dnia eval then take label_distribution from them.
    """


@annotate_group.command("invite")
@root_argument
@click.argument("name")
@click.option(
    "--base-url",
    default="http://127.0.0.1:8080",
    show_default=True,
    help="Where listeners reach 'dnia annotate serve'; the link is BASE_URL/a/TOKEN.",
)
@db_option
@handle_errors
def invite(root: str, name: str, base_url: str, db: str | None) -> None:
    """Register the listener NAME and print their personal link.

    The token is random (192 bits) and stored only as its sha256: the link is
    shown once, here.  NAME is what the votes CSV calls this listener.
    """
    store = _store(root, db, create=True)
    try:
        token = store.invite(name)
    finally:
        store.close()
    click.echo(f"{base_url.rstrip('/')}/a/{token}")


@annotate_group.command("annotators")
@root_argument
@click.option(
    "--revoke", "revoke", metavar="NAME", help="Stop NAME's link working (their votes stay)."
)
@db_option
@handle_errors
def annotators(root: str, revoke: str | None, db: str | None) -> None:
    """List the listeners with their progress, or revoke one's link."""
    from dnia.annotate.votes_csv import iso_utc  # deferred: keeps --help light

    store = _store(root, db, create=False, read_only=revoke is None)
    try:
        if revoke is not None:
            store.revoke(revoke)
            click.echo(f"revoked {revoke}")
            return
        rows = store.annotators()
    finally:
        store.close()
    if not rows:
        raise NothingToDoError("no listener is invited yet (dnia annotate invite ROOT NAME)")
    width = max(len(r["name"]) for r in rows)
    click.echo(f"{'name':<{width}}  votes  unheard  timed out  last vote (UTC)           link")
    for r in rows:
        state = "revoked" if r["revoked_at"] else "active"
        last = iso_utc(r["last_vote_at"]) or "-"
        click.echo(
            f"{r['name']:<{width}}  {r['votes']:>5}  {r['unheard']:>7}  {r['timeouts']:>9}  "
            f"{last:<24}  {state}"
        )


@annotate_group.command("serve")
@root_argument
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on.")
@click.option("--port", type=click.IntRange(1, 65535), default=8080, show_default=True)
@click.option(
    "--votes-per-clip",
    type=click.IntRange(min=0),
    default=20,
    show_default=True,
    help="K: the least-voted clips are served first, and a clip with K votes no more "
    "(the paper had 20 listeners); 0: no cap.",
)
@click.option(
    "--time-limit-s",
    type=click.FloatRange(min=0),
    default=60.0,
    show_default=True,
    help="Seconds per clip; a clip not voted in time is recorded as timed out and the next "
    "one loads (the paper: one minute); 0: no limit.",
)
@click.option(
    "--transcript/--no-transcript",
    default=False,
    show_default=True,
    help="Show the transcription under the player (the paper's listeners judged what they heard).",
)
@click.option(
    "--shuffle-options/--no-shuffle-options",
    default=True,
    show_default=True,
    help="Show A-D in an order shuffled per listener and clip (E, 'ask another person', last).",
)
@click.option(
    "--confirm/--no-confirm",
    default=True,
    show_default=True,
    help="A click or key 1-5 selects an option and Confirm (or Enter) casts the vote, as on "
    "the paper's page; --no-confirm: a choice casts the vote at once.  Stored with every vote.",
)
@click.option(
    "--instructions",
    "instructions",
    type=click.Path(dir_okay=False, exists=True),
    help="A text file with the first page's instructions (paragraphs split by blank lines; "
    "{time_limit} is replaced by the limit, {keys} by how to answer, keys included).  "
    "docs/instructions-cue-aware.txt is an example that points listeners at how things are "
    "said.  [default: neutral, as the paper's: careful listening, unbiased choice]",
)
@db_option
@handle_errors
def serve_command(
    root: str,
    host: str,
    port: int,
    votes_per_clip: int,
    time_limit_s: float,
    transcript: bool,
    shuffle_options: bool,
    confirm: bool,
    instructions: str | None,
    db: str | None,
) -> None:
    """Serve the listening study of ROOT until interrupted (Ctrl-C).

    Prints the admin page's link (a new token at each start).  Each listener
    opens the link 'dnia annotate invite' printed; each vote is committed to
    the database before the browser is answered.  Ctrl-C (or SIGTERM) stops
    it: one 'stopped serving' line, exit 0.
    """
    from dnia.annotate.serve import serve  # deferred: starlette, uvicorn
    from dnia.annotate.study import DEFAULT_INSTRUCTIONS, Study, StudySettings  # deferred

    text = DEFAULT_INSTRUCTIONS
    if instructions:
        text = Path(instructions).read_text(encoding="utf-8")
    settings = StudySettings(
        votes_per_clip=votes_per_clip or None,
        time_limit_s=time_limit_s or None,
        transcript=transcript,
        shuffle_options=shuffle_options,
        confirm=confirm,
        instructions=text,
    )
    study = Study.of_root(root, settings)
    store = _store(root, db, create=True)
    try:
        serve(study, store, host=host, port=port, say=click.echo)
    finally:
        store.close()


@annotate_group.command("export", short_help="Write every vote as the votes CSV the loader reads.")
@root_argument
@click.option(
    "--out", "out", required=True, type=click.Path(dir_okay=False), help="The CSV to write."
)
@click.option("--force", is_flag=True, help="Replace --out if it exists.")
@db_option
@handle_errors
def export_votes(root: str, out: str, force: bool, db: str | None) -> None:
    """Write every vote as CSV: clip_id,annotator,choice,shown_order,listened_s,seconds_to_vote,voted_at,settings,
    then what it was cast on (choices_sha256, transcript_sha256, instructions_sha256), heard and
    heard_reason, discarded_at and discarded_reason.

    Every vote is written, heard or not; a note then says how many of them load_dataset,
    dnia export and dnia eval leave out (unheard, cast on other options, set aside).  Cells a
    spreadsheet would run as formulas get a
    leading ' (read back as written).  This is the votes CSV load_dataset(votes_path=...) and --votes read.  It may be
    ROOT/votes/votes.csv, which the loader reads where the root has no votes.sqlite.
    """
    from dnia.annotate.votes_csv import votes_csv_text  # deferred: keeps --help light
    from dnia.fsutil import atomic_write_text  # deferred: keeps --help light
    from dnia.lock import lock_if_inside  # deferred: keeps --help light
    from dnia.outputs import check_output  # deferred: keeps --help light
    from dnia.vote_files import CSV_NAME, VOTES_DIR  # deferred: keeps --help light

    path = check_output(
        out, option="--out", roots=[root], allowed=[Path(root) / VOTES_DIR / CSV_NAME]
    )
    if path.exists() and not force:
        raise DniaError(f"--out {out}: exists; pass --force to replace it")
    from dnia.annotate.admin import counted_votes  # deferred: numpy
    from dnia.labels import LEFT_OUT  # deferred: keeps --help light
    from dnia.root import open_root  # deferred: keeps --help light

    records = {r.clip_id: r for r in open_root(root).records()}
    store = _store(root, db, create=False, read_only=True)
    try:
        rows = list(store.rows())
        tally = counted_votes(records, store)
    finally:
        store.close()
    if not rows:
        raise NothingToDoError(f"{store.shown}: no votes yet; nothing written")
    with lock_if_inside(out, [root], "annotate export"):
        atomic_write_text(path, votes_csv_text(rows))
    clips = len({r["clip_id"] for r in rows})
    people = len({r["annotator"] for r in rows})
    click.echo(f"wrote {path}: {len(rows)} votes on {clips} clips by {people} listeners")
    n_out = sum(len(clips) for clips in tally.left_out.values())
    if n_out:  # written all the same (with heard and the hashes); the readers leave them out
        parts = "; ".join(f"{len(c)} {LEFT_OUT[w]}" for w, c in tally.left_out.items() if c)
        click.echo(
            f"note: load_dataset, dnia export and dnia eval leave {n_out} of these {len(rows)} "
            f"votes out: {parts}"
        )


@annotate_group.command("stats", short_help="How far the listeners agree so far.")
@root_argument
@click.option(
    "--json", "json_path", type=click.Path(dir_okay=False), help="Also write the figures as JSON."
)
@click.option(
    "--reliability/--no-reliability",
    default=True,
    show_default=True,
    help="Per-listener reliability from Dawid-Skene (crowd-kit).",
)
@db_option
@handle_errors
def stats(root: str, json_path: str | None, reliability: bool, db: str | None) -> None:
    """Agreement of the votes so far: votes per clip, Krippendorff's alpha (nominal; all, LU, VU),
    Fleiss' kappa (clips with equal vote counts), entropy per clip, the vote majority against
    the release label, and each listener's Dawid-Skene reliability."""
    from dnia.annotate.admin import study_stats  # deferred: numpy, krippendorff, statsmodels
    from dnia.fsutil import atomic_write_text  # deferred: keeps --help light
    from dnia.outputs import check_output  # deferred: keeps --help light
    from dnia.root import open_root  # deferred: keeps --help light

    if json_path:
        check_output(json_path, option="--json", roots=[root])
    records = {r.clip_id: r for r in open_root(root).records()}
    store = _store(root, db, create=False, read_only=True)
    try:
        figures = study_stats(records, store, with_reliability=reliability)
    finally:
        store.close()
    if figures.n_votes == 0:
        if not figures.notes:
            raise NothingToDoError(f"{store.shown}: no votes yet")
        why = figures.notes[0].split(": ", 1)[1]
        raise NothingToDoError(f"{store.shown}: no votes that count yet ({why})")
    for line in figures.lines():
        click.echo(line)
    if json_path:
        atomic_write_text(json_path, json.dumps(figures.to_dict(), indent=2, sort_keys=True) + "\n")
