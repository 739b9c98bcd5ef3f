"""A one-line count on stderr for long CLI work (redrawn on a terminal; one line
per step in a log, so a pipe is never flooded with carriage returns)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO


class CountProgress:
    def __init__(self, what: str, stream: TextIO | None = None, width: int = 24) -> None:
        self.what = what
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int, item: Path | str = "") -> None:
        filled = round(self.width * done / max(total, 1))
        bar = "#" * filled + "." * (self.width - filled)
        name = Path(item).name if item else ""
        line = f"{self.what} {done:>{len(str(total))}}/{total} [{bar}] {name}"
        if self._tty:
            self.stream.write("\r" + line + (" " * 8) + ("\n" if done >= total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
