"""Secret links: tokens from :mod:`secrets`, stored only as their sha256."""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets

#: Bytes of randomness in a token (``secrets.token_urlsafe`` gives 4/3 as many characters).
TOKEN_BYTES = 24
#: What a token looks like in a URL; anything else is refused before the database is asked.
TOKEN_PATTERN = re.compile(r"[A-Za-z0-9_-]{16,128}")


def new_token() -> str:
    """A fresh URL-safe secret (192 bits)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def hash_token(token: str) -> str:
    """The sha256 (hex) of ``token``: what the database keeps instead of the token."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def well_formed(token: str) -> bool:
    """Whether ``token`` could be one of ours (length and alphabet)."""
    return bool(TOKEN_PATTERN.fullmatch(token))


def form_token(secret: str, token_hash: str) -> str:
    """The anti-forgery token a page of the listener ``token_hash`` sends back with each POST.

    An HMAC of the listener's token hash under the study's secret: pages of
    one listener cannot forge another's, and a cross-site page knows neither.
    """
    return hmac.new(secret.encode(), token_hash.encode(), hashlib.sha256).hexdigest()


def same(a: str, b: str) -> bool:
    """Constant-time string comparison."""
    return hmac.compare_digest(a.encode(), b.encode())
