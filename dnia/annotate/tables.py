"""The vote store's SQL tables (SQLAlchemy Core), the same on SQLite and PostgreSQL.

``annotators``
    One row per invited listener: ``name`` (the invite NAME, unique),
    ``token_hash`` (sha256 of their link's token; the token itself is never
    stored), ``seed`` (their clip and option order), ``created_at``,
    ``revoked_at`` (null while the link works), ``current_clip`` (the clip
    last served to them, which they may vote on even if it has since reached
    its cap).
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
``study``
    Key-value pairs: the admin token's hash, the anti-forgery secret, the
    instructions text.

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
    String,
    Table,
    Text,
    UniqueConstraint,
)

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
    UniqueConstraint("annotator_id", "clip_id", name="one_vote_per_annotator_and_clip"),
)

STUDY = Table(
    "study",
    METADATA,
    Column("key", String(100), primary_key=True),
    Column("value", Text, nullable=False),
)
