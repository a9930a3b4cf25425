"""The listener's routes: instructions, one clip at a time, the vote, the audio.

=================================  ====================================================
``GET  /a/TOKEN``                  the instructions (first visit) or straight on to the
                                   first clip without a vote (``resume``)
``GET  /a/TOKEN/instructions``     the instructions again
``GET  /a/TOKEN/next``             redirect (303) to the clip to judge next, or ``done``
``GET  /a/TOKEN/c/CLIP``           the clip page (the current clip or one already judged)
``GET  /a/TOKEN/audio/CLIP``       the clip's WAV file (HTTP Range requests answered 206;
                                   a file gone or swapped: 404/409, see
                                   :mod:`dnia.annotate.clip_audio`)
``POST /a/TOKEN/vote``             ``{clip_id, choice, listened_s, seconds_to_vote}``
``POST /a/TOKEN/timeout``          ``{clip_id, listened_s}``: the time ran out
``GET  /a/TOKEN/done``             nothing left to hear
=================================  ====================================================

A listener may open, hear and vote on only the clip last served to them
and the clips they have judged; every id is looked up in the study's
annotation, never used as a path.  A revoked or unknown link gets 403/404.

Which clip is served is chosen inside the store's write lock against each
clip's votes plus the other listeners' open assignments
(:mod:`dnia.annotate.slots`), so no clip is served to more listeners than
the votes-per-clip cap allows.  Each vote is stored with what it was cast on
(the hashes of the five option texts, of the transcription where it was
shown, of the instructions) and whether it could have been heard: a vote
that arrives sooner after the server first answered that listener's request
for the clip's audio than the clip lasts, less :data:`HEARD_TOLERANCE_S`,
or with no audio sent at all, is stored ``heard`` false with the reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import RedirectResponse, Response

from dnia.annotate import slots
from dnia.annotate.assign import next_clip, option_order
from dnia.annotate.clip_audio import AudioFolder, ClipAudioResponse, byte_range
from dnia.annotate.store import Annotator, ClipFull, Judged, Meaning, VoteStore
from dnia.annotate.study import Study
from dnia.annotate.tokens import form_token
from dnia.annotate.web import (
    Refused,
    answer,
    json_body,
    page,
    seconds_field,
    string_field,
)
from dnia.labels import choices_sha256, text_sha256
from dnia.vocabulary import LETTERS

#: Seconds a vote may arrive sooner than the clip lasts, counted from the server's first
#: answer to the listener's request for its audio, and still count as heard.
HEARD_TOLERANCE_S = 0.5


@dataclass
class Listener:
    """The routes of one study, bound to its store."""

    study: Study
    store: VoteStore
    secret: str
    #: The study's audio folder, opened once (:mod:`dnia.annotate.clip_audio`).
    files: AudioFolder
    #: The hash of the instructions as served (kept in the store's ``study`` table).
    instructions_sha256: str = field(default="")

    def __post_init__(self) -> None:
        text = "\n\n".join(self.study.settings.instruction_paragraphs())
        self.instructions_sha256 = text_sha256(text)
        self.store.keep_text("instructions", self.instructions_sha256, text)

    # --- who is asking ----------------------------------------------------------------

    def _person(self, token: str) -> Annotator:
        """The listener whose link holds ``token`` (404 unknown, 403 revoked)."""
        person = self.store.annotator(token)
        if person is None:
            raise Refused(404, "this link is not part of the study")
        if person.revoked:
            raise Refused(403, "this link has been revoked; ask the study's organiser")
        return person

    def _visit(self, token: str) -> tuple[Annotator, list[Judged]]:
        person = self._person(token)
        return person, self.store.judged(person.id)

    async def visit(self, request: Request) -> tuple[Annotator, list[Judged]]:
        """The listener asking and the clips they judged, in one trip to the database thread."""
        return await run_in_threadpool(self._visit, request.path_params["token"])

    @property
    def open_s(self) -> float | None:
        """Seconds an assignment stays open (:func:`dnia.annotate.slots.open_for_s`)."""
        return slots.open_for_s(self.study.settings.time_limit_s)

    def base(self, request: Request) -> str:
        return f"/a/{request.path_params['token']}"

    def known_clip(self, clip_id: Any) -> str:
        if not isinstance(clip_id, str) or clip_id not in self.study.records:
            raise Refused(404, f"no clip {str(clip_id)[:60]!r} in this study")
        return clip_id

    def may_open(self, person: Annotator, clip_id: str, judged: list[Judged]) -> bool:
        return clip_id == person.current_clip or any(j.clip_id == clip_id for j in judged)

    def _mine(self, token: str, clip_id: str) -> tuple[Annotator, bool, str | None]:
        """The listener, whether ``clip_id`` is theirs to hear or judge (409 if not), and
        whether they judged it before with which choice: two single-row queries."""
        person = self._person(token)
        seen, choice = self.store.judged_choice(person.id, clip_id)
        if not seen and clip_id != person.current_clip:
            raise Refused(409, f"clip {clip_id} was not served to you")
        return person, seen, choice

    # --- pages ------------------------------------------------------------------------

    async def home(self, request: Request) -> Response:
        person, judged = await self.visit(request)
        if judged:
            return RedirectResponse(f"{self.base(request)}/next", status_code=303)
        return self._instructions(request, person, 0)

    async def instructions(self, request: Request) -> Response:
        person, judged = await self.visit(request)
        return self._instructions(request, person, len(judged))

    def _instructions(self, request: Request, person: Annotator, done: int) -> Response:
        return page(
            "instructions.html",
            name=person.name,
            done=done,
            total=len(self.study.records),
            paragraphs=self.study.settings.instruction_paragraphs(),
            next_url=f"{self.base(request)}/next",
        )

    async def next(self, request: Request) -> Response:
        clip = await run_in_threadpool(self._assign, request.path_params["token"])
        where = f"/c/{clip}" if clip else "/done"
        return RedirectResponse(self.base(request) + where, status_code=303)

    def _assign(self, token: str) -> str | None:
        """The clip to serve the listener of ``token`` now (remembered as their current clip).

        Their current clip again while it is unjudged and their assignment
        of it is open or the clip has room; else the next by
        :func:`dnia.annotate.assign.next_clip` against votes plus the others'
        open assignments.  Chosen inside the store's write lock.
        """
        person = self._person(token)
        cap = self.study.settings.votes_per_clip
        open_s = self.open_s

        def choose(
            current: str | None, served_at: float | None, judged: set[str], load: dict[str, int]
        ) -> str | None:
            if current in self.study.records and current not in judged:
                held = slots.holds(served_at, current, current, now=time.time(), open_s=open_s)
                if held or cap is None or load.get(current, 0) < cap:
                    return current
            return next_clip(
                self.study.clip_ids,
                seed=person.seed,
                judged=judged,
                counts=load,
                votes_per_clip=cap,
            )

        return self.store.assign(person.id, choose, open_s=open_s)

    async def clip(self, request: Request) -> Response:
        clip_id = self.known_clip(request.path_params["clip_id"])
        person, judged = await self.visit(request)
        if not self.may_open(person, clip_id, judged):
            return RedirectResponse(f"{self.base(request)}/next", status_code=303)
        return self._clip_page(request, person, clip_id, judged)

    def _clip_page(
        self, request: Request, person: Annotator, clip_id: str, judged: list[Judged]
    ) -> Response:
        settings = self.study.settings
        record = self.study.records[clip_id]
        order = option_order(person.seed, clip_id, shuffle=settings.shuffle_options)
        mine = next((j for j in judged if j.clip_id == clip_id), None)
        heard = mine is not None and mine.choice is not None  # voted: no need to hear it again
        ids = [j.clip_id for j in judged]
        before = ids[: ids.index(clip_id)] if mine else ids
        base = self.base(request)
        back = f"{base}/c/{before[-1]}" if before else None
        data = {
            "clip_id": clip_id,
            "vote_url": f"{base}/vote",
            "timeout_url": f"{base}/timeout",
            "back_url": back,
            "form_token": form_token(self.secret, person.token_hash),
            "heard": heard,
            "time_limit_s": settings.time_limit_s,
            "confirm": settings.confirm,
        }
        return page(
            "clip.html",
            done=len(judged),
            total=len(self.study.records),
            audio_url=f"{base}/audio/{clip_id}",
            instructions_url=f"{base}/instructions",
            transcript=record.transcription if settings.transcript else None,
            options=[{"letter": x, "text": record.choices[LETTERS.index(x)]} for x in order],
            heard=heard,
            confirm=settings.confirm,
            current=mine.choice if mine else None,
            back_url=back,
            data=data,
        )

    async def done(self, request: Request) -> Response:
        person, judged = await self.visit(request)
        back = f"{self.base(request)}/c/{judged[-1].clip_id}" if judged else None
        return page(
            "done.html",
            name=person.name,
            done=len(judged),
            total=len(self.study.records),
            back_url=back,
        )

    async def audio(self, request: Request) -> Response:
        """The clip's audio (ranges too); the first GET that is answered is when it was sent."""
        clip_id = self.known_clip(request.path_params["clip_id"])
        try:
            person = await run_in_threadpool(
                self._listener_of, request.path_params["token"], clip_id
            )
        except Refused as exc:
            if exc.status != 409:
                raise
            raise Refused(403, f"clip {clip_id} is not yours to hear now") from None
        clip = await run_in_threadpool(self.files.open, clip_id, self.study.audio[clip_id])
        try:
            span = byte_range(request.headers.get("range"), clip.size)
            head = request.method == "HEAD"
            if not head:  # a HEAD sends no audio: it says nothing about listening
                await run_in_threadpool(self.store.serve_audio, person.id, clip_id)
        except BaseException:
            clip.close()
            raise
        return ClipAudioResponse(clip, span, head=head)  # type: ignore[return-value]

    def _listener_of(self, token: str, clip_id: str) -> Annotator:
        """The listener whose clip ``clip_id`` is to hear now (else :class:`Refused`)."""
        person, _, _ = self._mine(token, clip_id)
        return person

    # --- votes ------------------------------------------------------------------------

    def meaning(self, person: Annotator, clip_id: str, now: float) -> Meaning:
        """What a vote on ``clip_id`` is cast on, and whether it could have been heard by ``now``."""
        record = self.study.records[clip_id]
        shown = self.study.settings.transcript
        heard, why = self._heard(person, clip_id, now)
        return Meaning(
            choices_sha256=choices_sha256(record.choices),
            transcript_sha256=text_sha256(record.transcription) if shown else None,
            instructions_sha256=self.instructions_sha256 or None,
            heard=heard,
            heard_reason=why,
        )

    def _heard(self, person: Annotator, clip_id: str, now: float) -> tuple[bool | None, str | None]:
        """``heard`` and ``heard_reason`` of a vote arriving at ``now`` (module docstring)."""
        served = self.store.audio_served_at(person.id, clip_id)
        if served is None:
            return False, "no audio of this clip was sent to this listener before the vote"
        duration = self.study.durations.get(clip_id)
        if duration is None:
            return None, None
        after = now - served
        if after < duration - HEARD_TOLERANCE_S:
            return False, (
                f"voted {after:.2f} s after the audio was first sent; the clip lasts "
                f"{duration:.2f} s (tolerance {HEARD_TOLERANCE_S:g} s)"
            )
        return True, None

    async def vote(self, request: Request) -> Response:
        token = request.path_params["token"]
        person = await run_in_threadpool(self._person, token)
        body = await json_body(request, self.secret, person.token_hash)
        clip_id = self.known_clip(body.get("clip_id"))
        choice = string_field(body, "choice")
        if choice not in LETTERS:
            raise Refused(422, f"choice {choice[:10]!r}: expected one letter A-E")
        listened = seconds_field(body, "listened_s")
        to_vote = seconds_field(body, "seconds_to_vote")
        await run_in_threadpool(self._cast, token, clip_id, choice, listened, to_vote)
        return answer({"ok": True, "next": f"{self.base(request)}/next"})

    def _cast(
        self, token: str, clip_id: str, choice: str, listened: float | None, to_vote: float | None
    ) -> None:
        """Check the clip is the listener's to judge, then commit the vote."""
        person, _, _ = self._mine(token, clip_id)
        settings = self.study.settings
        try:
            self.store.cast(
                person.id,
                clip_id,
                choice,
                shown_order=option_order(person.seed, clip_id, shuffle=settings.shuffle_options),
                listened_s=listened,
                seconds_to_vote=to_vote,
                settings=settings.stored(),
                meaning=self.meaning(person, clip_id, time.time()),
                cap=settings.votes_per_clip,
                open_s=self.open_s,
            )
        except ClipFull as exc:
            raise Refused(409, str(exc)) from None

    async def timeout(self, request: Request) -> Response:
        token = request.path_params["token"]
        person = await run_in_threadpool(self._person, token)
        body = await json_body(request, self.secret, person.token_hash)
        clip_id = self.known_clip(body.get("clip_id"))
        listened = seconds_field(body, "listened_s")
        await run_in_threadpool(self._time_out, token, clip_id, listened)
        return answer({"ok": True, "next": f"{self.base(request)}/next"})

    def _time_out(self, token: str, clip_id: str, listened: float | None) -> None:
        person, _, _ = self._mine(token, clip_id)
        settings = self.study.settings
        self.store.time_out(
            person.id,
            clip_id,
            shown_order=option_order(person.seed, clip_id, shuffle=settings.shuffle_options),
            listened_s=listened,
            settings=settings.stored(),
        )
