"""Shared CLI plumbing: logging set-up, JSON lines, argument types, clean exits.

Exit statuses of every ``hrc-human`` / ``hrc-robot`` command (the table in
docs/troubleshooting.md): 0 done; 1 done, but the result is negative (a failed
check, nothing found to decode); 2 bad input or usage (one line on stderr);
70 an internal error (a bug: one line, ``HRC_DEBUG=1`` for the traceback);
130 interrupted (Ctrl-C). A closed stdout (``| head``) ends quietly with 0.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import traceback
from collections.abc import Sequence
from typing import Any, Final

from hrc import __version__
from hrc.errors import HrcError

EXIT_OK: Final[int] = 0
EXIT_NEGATIVE: Final[int] = 1
EXIT_BAD_INPUT: Final[int] = 2
#: sysexits' EX_SOFTWARE: distinct from every expected failure, so scripts can tell a bug.
EXIT_INTERNAL: Final[int] = 70
EXIT_INTERRUPTED: Final[int] = 130


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)")
    return p


def setup_logging(verbose: int) -> None:
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, separators=(", ", ": ")) + "\n")


def warn_truncated(prog: str, path: str, warning: str, kept: str) -> None:
    """The stderr line for a capture that ends mid-record (a full disk, a killed
    recorder); ``kept`` says what was read before it (``"120 records"``)."""
    print(
        f"{prog}: warning: {path}: {warning}: the capture ends mid-record (cut short, e.g. by"
        f" a full disk); everything before it was read ({kept})",
        file=sys.stderr,
    )


def _parse_port(text: str, *, allow_zero: bool) -> int:
    low = 0 if allow_zero else 1
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not low <= value <= 65535:
        zero = " (0: any)" if allow_zero else ""
        raise argparse.ArgumentTypeError(f"port {value} is not in {low}..65535{zero}")
    return value


def port(text: str) -> int:
    """argparse type of every ``--port`` / ``--*-port``: a UDP/TCP port, 1..65535."""
    return _parse_port(text, allow_zero=False)


def port_or_zero(text: str) -> int:
    """A port where 0 means "pick a free one" (or "any"): 0..65535."""
    return _parse_port(text, allow_zero=True)


def os_error_message(exc: OSError) -> str:
    """``strerror: filename`` without Python's ``[Errno N]`` noise."""
    what = exc.strerror or str(exc)
    name = exc.filename
    return f"{name}: {what}" if name is not None else what


def _say(prog: str, message: str) -> None:
    # One line: a multi-line message (a nested cause) is folded.
    text = " ".join(str(message).split()) or "(no message)"
    print(f"{prog}: {text}", file=sys.stderr)


def _quiet_stdout() -> None:
    # The reader went away: point stdout at /dev/null so the final flush is silent.
    with contextlib.suppress(OSError, ValueError):  # no real fd (pytest): nothing to do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def run_main(prog: str, parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse, run the subcommand, and end every way it can end with one line on
    stderr (if any) and a documented exit status (module docstring); never a
    traceback unless ``HRC_DEBUG=1``. Usage errors are argparse's (exit 2)."""
    try:
        args = parser.parse_args(argv)  # usage errors: SystemExit(2), argparse's line
        setup_logging(args.verbose)
        rc: int = args.func(args)
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_OK
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except HrcError as exc:
        _say(prog, str(exc))
        return exc.exit_code
    except OSError as exc:
        _say(prog, os_error_message(exc))
        return EXIT_BAD_INPUT
    except ValueError as exc:
        _say(prog, str(exc))
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - the backstop: a bug still ends in one line
        if os.environ.get("HRC_DEBUG", "") not in ("", "0"):
            traceback.print_exc()
        _say(
            prog,
            f"internal error: {type(exc).__name__}: {exc} (run with HRC_DEBUG=1 for the traceback)",
        )
        return EXIT_INTERNAL
    return rc
