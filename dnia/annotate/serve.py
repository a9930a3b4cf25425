"""Run the listening study's web app with uvicorn (``dnia annotate serve``)."""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from dnia.annotate.app import create_app
from dnia.annotate.serve_lock import serve_lock
from dnia.annotate.store import VoteStore
from dnia.annotate.study import Study
from dnia.annotate.web import LOG
from dnia.errors import DniaError


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (``127.0.0.1``, ``::1``, ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_port_free(host: str, port: int) -> None:
    """Raise a one-line :class:`DniaError` when ``host:port`` cannot be bound."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            raise DniaError(f"cannot listen on {host}:{port} ({exc.strerror or exc})") from None


def serve(
    study: Study,
    store: VoteStore,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    say: Callable[[str], None] = print,
) -> None:
    """Serve ``study`` until interrupted; print the admin link first.

    Each server has its own admin token, made at its start (its previous
    link stops working) and removed when it stops with Ctrl-C, so several servers
    sharing one PostgreSQL database each have a working admin link.  A
    second server on the same root or SQLite database is refused while this
    one runs (:mod:`dnia.annotate.serve_lock`), before anything is changed.
    """
    with serve_lock(study.root, store.url, host=host, port=port):
        _serve(study, store, host=host, port=port, say=say)


def _serve(
    study: Study, store: VoteStore, *, host: str, port: int, say: Callable[[str], None]
) -> None:
    """:func:`serve`, the locks held: this server's admin token made, and removed at the end."""
    check_port_free(host, port)
    server = server_key(host, port)
    token = store.rotate_admin_token(server)
    try:
        _run(study, store, host=host, port=port, say=say, token=token)
    finally:
        with contextlib.suppress(DniaError):  # a database gone at the end keeps the row
            store.forget_admin_token(server)


def server_key(host: str, port: int) -> str:
    """What tells this server from the others on one database: ``MACHINE HOST:PORT``.

    A restart on the same machine and address replaces its admin token; a
    server elsewhere (another machine, another port) keeps its own.
    """
    return f"{socket.gethostname()} {host}:{port}"


def _run(
    study: Study,
    store: VoteStore,
    *,
    host: str,
    port: int,
    say: Callable[[str], None],
    token: str,
) -> None:
    """Print the links and run uvicorn until interrupted."""
    import uvicorn  # deferred: only the server needs it

    shown = f"[{host}]" if ":" in host else host
    base = f"http://{shown}:{port}"
    say(f"serving {len(study.records)} clips of {study.root} at {base}/ (votes: {store.shown})")
    say(f"admin page: {base}/admin/{token}")
    if not is_loopback(host):
        say(
            f"warning: --host {host} serves the study to every machine that can reach this one; "
            "the links are the only protection and travel unencrypted (put it behind HTTPS)"
        )
    _log_to_stderr()
    app = create_app(study, store)
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False)
    with _stopped_by_signal():
        uvicorn.Server(config).run()
    say(f"stopped serving {study.root}; the votes are in {store.shown}")


@contextlib.contextmanager
def _stopped_by_signal() -> Iterator[None]:
    """Ctrl-C (SIGINT) or a service manager's SIGTERM stop the server as success (exit 0).

    uvicorn catches both, shuts down (the app's lifespan closes the store and
    the figures worker) and raises the signal again; here both become a
    ``KeyboardInterrupt`` that ends the server's run, at startup too.
    """

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _log_to_stderr() -> None:
    """Print what the app refuses because of the study's own state (:data:`LOG`): one line each."""
    if not any(getattr(h, "dnia", False) for h in LOG.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("dnia annotate serve: %(message)s"))
        handler.dnia = True  # type: ignore[attr-defined]
        LOG.addHandler(handler)
    LOG.setLevel(logging.WARNING)
    LOG.propagate = False
