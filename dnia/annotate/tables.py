"""The vote store's SQL tables (SQLAlchemy Core), the same on SQLite and PostgreSQL.

These are the tables at the newest schema version, :data:`SCHEMA_VERSION`;
:mod:`dnia.annotate.migrations` upgrades a database written by an older
dnia to them in place (the version is kept in ``study``, key
``schema_version``; a database without that key is version 1).

``annotators``
    One row per invited listener: ``name`` (the invite NAME, unique),
    ``token_hash`` (sha256 of their link's token; the token itself is never
    stored), ``seed`` (their clip and option order), ``created_at``,
    ``revoked_at`` (null while the link works), ``current_clip`` (the clip
    last served to them, which they may vote on even if it has since reached
    its cap) and ``current_served_at`` (when it was last served: the start of
    their open assignment, which counts against the cap; v2).
``votes``
    One row per listener and clip (unique together; a retried or double
    submitted vote updates the row): ``choice`` (the release letter A-E;
    null for a presentation that timed out), ``timed_out``, ``shown_order``
    (the letters as shown, e.g. ``CADBE``), ``listened_s`` (seconds of audio
    played in one visit of the clip's page, the sum of the player's played
    ranges; a vote changed on a revisit keeps the largest visit's), ``seconds_to_vote``
    (from the clip's page loading to the vote), ``first_voted_at`` and
    ``voted_at`` (Unix seconds, UTC; the first and the latest vote),
    ``settings`` (the study's settings as JSON, stored with every vote).
    Since v2, what the vote was cast on and whether it could have been heard:

    * ``choices_sha256``: :func:`dnia.labels.choices_sha256` of the five
      option texts A..E shown;
    * ``transcript_sha256``: :func:`dnia.labels.text_sha256` of the
      transcription shown under the player (null where none was shown);
    * ``instructions_sha256``: :func:`dnia.labels.text_sha256` of the
      instructions as served (their text is in ``study``, key
      ``instructions:SHA256``);
    * ``heard`` and ``heard_reason``: false, with the reason, for a vote that
      came sooner after the clip's audio was first sent to the listener than
      the clip lasts (:data:`dnia.annotate.listener.HEARD_TOLERANCE_S`), or
      with no audio sent at all; a changed vote on a clip already heard
      stays heard;
    * ``discarded_at`` and ``discarded_reason``: set where ``dnia options`` or
      ``dnia transcribe --fill`` changed the clip with ``--discard-votes``
      (the vote stays, and no longer counts).

    A vote stored before v2 has these columns null: its options cannot be
    checked (:func:`dnia.labels.tally_votes` counts it, with a note) and
    ``heard`` null means "not checked".
``audio_served``
    When each listener's first request for a clip's audio was answered
    (``annotator_id``, ``clip_id``, ``first_served_at``; v2): what ``heard``
    is measured from, kept across restarts.
``study``
    Key-value pairs: the schema version, the admin token's hash, the
    anti-forgery secret, the texts of the instructions served.

Times are float seconds since the Unix epoch (UTC), which both databases
store exactly and sort the same way.
"""

from __future__ import annotations

from sqlalchemy import (
    Boolean,
    Column,
    Float,
    ForeignKey,
    Integer,
    MetaData,
    PrimaryKeyConstraint,
    String,
    Table,
    Text,
    UniqueConstraint,
)

#: The schema version these tables are (:mod:`dnia.annotate.migrations` lists the steps).
SCHEMA_VERSION = 2

#: The ``study`` key that holds the schema version.
VERSION_KEY = "schema_version"

METADATA = MetaData()

ANNOTATORS = Table(
    "annotators",
    METADATA,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("name", String(200), nullable=False, unique=True),
    Column("token_hash", String(64), nullable=False, unique=True),
    Column("seed", String(64), nullable=False),
    Column("created_at", Float, nullable=False),
    Column("revoked_at", Float, nullable=True),
    Column("current_clip", String(200), nullable=True),
    Column("current_served_at", Float, nullable=True),
)

VOTES = Table(
    "votes",
    METADATA,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("annotator_id", Integer, ForeignKey("annotators.id"), nullable=False),
    Column("clip_id", String(200), nullable=False),
    Column("choice", String(1), nullable=True),
    Column("timed_out", Boolean, nullable=False, default=False),
    Column("shown_order", String(5), nullable=False),
    Column("listened_s", Float, nullable=True),
    Column("seconds_to_vote", Float, nullable=True),
    Column("first_voted_at", Float, nullable=False),
    Column("voted_at", Float, nullable=False),
    Column("settings", Text, nullable=False),
    Column("choices_sha256", String(64), nullable=True),
    Column("transcript_sha256", String(64), nullable=True),
    Column("instructions_sha256", String(64), nullable=True),
    Column("heard", Boolean, nullable=True),
    Column("heard_reason", Text, nullable=True),
    Column("discarded_at", Float, nullable=True),
    Column("discarded_reason", Text, nullable=True),
    UniqueConstraint("annotator_id", "clip_id", name="one_vote_per_annotator_and_clip"),
)

AUDIO_SERVED = Table(
    "audio_served",
    METADATA,
    Column("annotator_id", Integer, ForeignKey("annotators.id"), nullable=False),
    Column("clip_id", String(200), nullable=False),
    Column("first_served_at", Float, nullable=False),
    PrimaryKeyConstraint("annotator_id", "clip_id", name="audio_served_once"),
)

STUDY = Table(
    "study",
    METADATA,
    Column("key", String(100), primary_key=True),
    Column("value", Text, nullable=False),
)

#: The columns of ``votes`` added after version 1, by name (what a v1 database lacks).
VOTE_COLUMNS_V2: tuple[str, ...] = (
    "choices_sha256",
    "transcript_sha256",
    "instructions_sha256",
    "heard",
    "heard_reason",
    "discarded_at",
    "discarded_reason",
)
