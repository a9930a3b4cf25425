"""Fixtures of the download tests: a real HTTP server on 127.0.0.1, a payload."""

from __future__ import annotations

import hashlib
import socket

import numpy as np
import pytest

from tests.download.server import start


@pytest.fixture
def server(monkeypatch: pytest.MonkeyPatch):
    """A fresh server with no routes; requests to it never go through a proxy."""
    for var in ("NO_PROXY", "no_proxy"):
        monkeypatch.setenv(var, "127.0.0.1,localhost")
    state, httpd = start()
    yield state
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="session")
def payload() -> bytes:
    """700 kB of incompressible bytes (several transfer chunks)."""
    return np.random.default_rng(7).integers(0, 256, 700_000, dtype=np.uint8).tobytes()


@pytest.fixture(scope="session")
def payload_sha(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


@pytest.fixture
def closed_port() -> int:
    """A port on 127.0.0.1 that nothing listens on."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port
