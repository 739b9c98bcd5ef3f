"""A small progress bar on stderr: one line per epoch, redrawn in place on a terminal.

Written here rather than taken from tqdm: it is twenty lines, and training
should not pull in a dependency for it.
"""

from __future__ import annotations

import sys
from typing import TextIO

from hrc.learn.history import EpochRecord


class ProgressBar:
    """``start_epoch`` / ``update`` per batch / ``end_epoch`` with the epoch's record."""

    def __init__(self, epochs: int, stream: TextIO | None = None, width: int = 24) -> None:
        self.epochs = epochs
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._epoch = 0
        self._total = 1
        self._done = 0
        self._loss_sum = 0.0

    def start_epoch(self, epoch: int, n_updates: int) -> None:
        self._epoch, self._total, self._done, self._loss_sum = epoch, max(1, n_updates), 0, 0.0

    def update(self, loss: float) -> None:
        self._done += 1
        self._loss_sum += loss
        if self._tty:  # redrawing a pipe or a log file would only fill it with lines
            self.stream.write("\r" + self._line(f"loss {self._loss_sum / self._done:.4f}"))
            self.stream.flush()

    def end_epoch(self, record: EpochRecord, *, best: bool) -> None:
        self._done = self._total
        val = "" if record.val_loss is None else f" val {record.val_loss:.4f}"
        acc = "" if record.val_accuracy is None else f" val acc {record.val_accuracy:.3f}"
        mark = " *" if best else ""
        text = f"loss {record.train_loss:.4f}{val}{acc} {record.seconds:.1f}s{mark}"
        self.stream.write(("\r" if self._tty else "") + self._line(text) + "\n")
        self.stream.flush()

    def _line(self, text: str) -> str:
        filled = round(self.width * self._done / self._total)
        bar = "#" * filled + "." * (self.width - filled)
        n = len(str(self.epochs))
        return f"epoch {self._epoch:>{n}}/{self.epochs} [{bar}] {text}"
