"""What ``hrc-human status`` / ``hrc-robot status`` print (docs/operations.md).

Both print one JSON object. The default is the flat form scripts already read:
``uptime_s`` and every counter, in rank order (health, security, loss, the
rest; zero-valued counters last). ``--json`` prints the answer itself: whether
it is complete, how many parts it came in, which never arrived, and every
counter with its value, zeros included. An answer with parts missing is
printed as far as it arrived and then fails (exit 2) with one line saying so.
"""

from __future__ import annotations

from typing import Any

from hrc.cli.common import print_json
from hrc.human.status_client import StatusAnswer, StatusIncompleteError, incomplete_message
from hrc.wire.status_parts import OMITTED


def status_document(answer: StatusAnswer) -> dict[str, Any]:
    """The ``--json`` form."""
    counters = dict(answer.status.counters)
    omitted = counters.pop(OMITTED, 0)
    return {
        "uptime_s": answer.status.uptime_s,
        "complete": answer.complete,
        "parts": answer.parts,
        "missing_parts": list(answer.missing),
        "counters_omitted": omitted,
        "counters": counters,
    }


def show_status(answer: StatusAnswer, *, as_json: bool, host: str, port: int) -> int:
    """Print ``answer``; raises ``StatusIncompleteError`` (exit 2) after printing an
    incomplete one."""
    if as_json:
        print_json(status_document(answer))
    else:
        print_json({"uptime_s": answer.status.uptime_s, **answer.status.counters})
    if answer.missing:
        raise StatusIncompleteError(incomplete_message(host, port, answer), answer)
    return 0


__all__ = ["show_status", "status_document"]
