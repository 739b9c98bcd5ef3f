"""Typed errors shared by every layer.

Codecs raise one error type per concern so that callers can count and log a
rejection without catching broad exceptions.
"""

from __future__ import annotations

from typing import ClassVar


class HrcError(Exception):
    """Base class of every error hrc raises on purpose.

    A command that ends with one prints its message as one line on stderr and
    exits with ``exit_code`` (the table in docs/troubleshooting.md).
    """

    exit_code: ClassVar[int] = 2


class NothingFoundError(HrcError):
    """The input was read without a defect but holds nothing the tool decodes
    (a capture without one hrc datagram): exit status 1, like ``grep``."""

    exit_code: ClassVar[int] = 1


class DecodeError(HrcError):
    """Bytes that do not decode: a bad datagram, capture record or message.

    ``reason`` is a short, stable, machine-friendly token (``"short"``,
    ``"bad_magic"``, ``"bad_trailer"``, ...) used as a counter name; the message
    says what was wrong for a human.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


class CaptureError(DecodeError):
    """A capture file that cannot be read (bad header, truncated record, ...)."""


class TransportError(HrcError):
    """A device or socket that cannot be opened or went away."""


class ConfigError(HrcError):
    """A configuration that cannot be used: unreadable, malformed or impossible.

    The message names the file (``source``) and the dotted key, for example
    ``daemons/human.toml: glove.backoff_max_s: must be >= backoff_initial_s``,
    so an operator can fix it without reading a traceback.
    """

    def __init__(self, problem: str, *, source: str = "", key: str = "") -> None:
        self.problem = problem
        self.source = source
        self.key = key
        super().__init__(": ".join(p for p in (source, key, problem) if p))
