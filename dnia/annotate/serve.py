"""Run the listening study's web app with uvicorn (``dnia annotate serve``)."""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Callable

from dnia.annotate.app import create_app
from dnia.annotate.store import VoteStore
from dnia.annotate.study import Study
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

    A new admin token is made at each start (the old link stops working).
    """
    import uvicorn  # deferred: only the server needs it

    check_port_free(host, port)
    token = store.rotate_admin_token()
    shown = f"[{host}]" if ":" in host else host
    base = f"http://{shown}:{port}"
    say(f"serving {len(study.records)} clips of {study.root} at {base}/ (votes: {store.shown})")
    say(f"admin page: {base}/admin/{token}")
    if not is_loopback(host):
        say(
            f"warning: --host {host} serves the study to every machine that can reach this one; "
            "the links are the only protection and travel unencrypted (put it behind HTTPS)"
        )
    app = create_app(study, store)
    config = uvicorn.Config(app, host=host, port=port, log_level="warning", access_log=False)
    uvicorn.Server(config).run()
