"""Pressure scripts: what the glove's five sensors read, one 5-tuple per message.

A script is a list of ``Pressures`` (thumb..pinky, 0..255), message ``k`` being
sent ``k`` firmware periods after the start. The generators here are
deterministic given their arguments (and seed); the emulator plays them and the
tests compare what a link decodes against them.

Text scripts
------------

Users can write scripts as text, one keyframe per line::

    # A grasp, three times. '#' starts a comment; blank lines are ignored.
    # t_ms  thumb index middle ring pinky
    0       12  10  8   9   11
    repeat 3
    0       12  10  8   9   11
    150     255 255 180 90  40
    600     12  10  8   9   11
    end
    1900    0   0   0   0   0

* ``t_ms p1 p2 p3 p4 p5``: from ``t_ms`` milliseconds on, the sensors read
  these pressures (integers 0..255). Times count from the start of the
  enclosing block (the file, or one repetition of a ``repeat`` body) and never
  go back.
* ``repeat N`` ... ``end``: play the body ``N`` times back to back. One
  repetition lasts until its last line's time (so the body above spans 600 ms,
  the block 1800 ms, and the repeated first line takes over from the last one).
  A block starts where the item before it ended; blocks nest.
* The firmware samples the sensors once per period: message ``k`` carries the
  line in force at ``k * period`` (on a tie the later line wins; before the
  first line, the first line's values). Lines spaced exactly one period apart
  are therefore one message each (what ``dump_script`` writes). The script
  ends with the first message at or after its last line's (or block's) time,
  so the last line is always sent. Times are compared with 1 µs tolerance.

Errors raise ``ValueError`` naming the file and line.
"""

from __future__ import annotations

import bisect
import math
import os
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from hrc.capture import LINKTYPE_USER0, open_capture
from hrc.fingers import N_FINGERS
from hrc.glove.framer import GloveFramer
from hrc.glove.message import NOMINAL_PERIOD_S, GloveFrame, Pressures

# Sampling tolerance, ms: dumped times are rounded to 0.1 µs, well inside it.
_EPS_MS: Final = 1e-3


def _pressures(values: Iterable[int]) -> Pressures:
    p = tuple(values)
    if len(p) != N_FINGERS or not all(isinstance(v, int) and 0 <= v <= 255 for v in p):
        raise ValueError(f"need {N_FINGERS} integer pressures in 0..255, got {p!r}")
    return p  # type: ignore[return-value]


def _clamp(x: float) -> int:
    return min(255, max(0, round(x)))


# -- generators ---------------------------------------------------------------


def static(p: Sequence[int], n: int) -> list[Pressures]:
    """``n`` messages of the same pressures."""
    return [_pressures(p)] * n


def ramp(start: Sequence[int], stop: Sequence[int], n: int) -> list[Pressures]:
    """``n`` messages going linearly from ``start`` to ``stop`` (both included)."""
    a, b = _pressures(start), _pressures(stop)
    if n <= 1:
        return [a] * n
    return [
        _pressures(_clamp(x + (y - x) * k / (n - 1)) for x, y in zip(a, b, strict=True))
        for k in range(n)
    ]


def sweep_all_values(n_per_value: int = 1) -> list[Pressures]:
    """Every value 0..255 on every finger, 255 included, ``n_per_value`` messages each.

    Fingers are offset by 51 from each other, so a message mixes low and high
    values and 255 appears in every finger position at some point.
    """
    return [
        _pressures((v + 51 * f) % 256 for f in range(N_FINGERS))
        for v in range(256)
        for _ in range(n_per_value)
    ]


def _smoothstep(x: float) -> float:
    x = min(1.0, max(0.0, x))
    return x * x * (3 - 2 * x)


def grab_release(n: int, seed: int = 0, *, period_s: float = NOMINAL_PERIOD_S) -> list[Pressures]:
    """Grasps as a hand makes them: rest, a smooth rise, a hold, a release.

    A seed is one person: their strength scales every grasp and each finger's
    share of it (thumb, index and middle press hardest). Strong grasps saturate
    the sensor at 255 on some fingers, so holds of 255 occur. Fingers start a
    few ms apart, the hold drifts slowly, and every sample has ±2 noise.
    """
    rng = random.Random(seed)
    person = rng.uniform(0.7, 1.3)
    gains = [g * rng.uniform(0.85, 1.15) for g in (1.0, 1.0, 0.9, 0.7, 0.5)]
    base = [rng.uniform(3.0, 15.0) for _ in range(N_FINGERS)]

    def steps(lo_s: float, hi_s: float) -> int:
        return max(1, round(rng.uniform(lo_s, hi_s) / period_s))

    signal: list[list[float]] = []
    while len(signal) < n:
        signal.extend([list(base) for _ in range(steps(0.2, 0.8))])
        grip = rng.uniform(0.5, 1.4) * person
        amp = [grip * g * 260.0 for g in gains]
        rise, hold, release = steps(0.12, 0.35), steps(0.3, 1.2), steps(0.08, 0.25)
        delay = [rng.randrange(4) for _ in range(N_FINGERS)]
        drift_hz = rng.uniform(0.5, 2.0)
        length = rise + hold + release + max(delay)
        for j in range(length):
            row = []
            for f in range(N_FINGERS):
                x = j - delay[f]
                if x < rise:
                    env = _smoothstep(x / rise)
                elif x < rise + hold:
                    env = 1.0 + 0.02 * math.sin(2 * math.pi * drift_hz * (x - rise) * period_s)
                else:
                    env = 1.0 - _smoothstep((x - rise - hold) / release)
                row.append(base[f] + amp[f] * env)
            signal.append(row)
    return [_pressures(_clamp(v + rng.randint(-2, 2)) for v in row) for row in signal[:n]]


def random_walk(n: int, seed: int = 0, *, p255: float = 0.01, step: int = 8) -> list[Pressures]:
    """Each finger walks by up to ``step`` per message, clamped to 0..255.

    With probability ``p255`` (per finger and message) a finger jumps to 255 and
    walks down from there: 255 payload, the framer's hard case, is common.
    """
    if not 0.0 <= p255 <= 1.0:
        raise ValueError(f"p255 must be a probability, got {p255}")
    rng = random.Random(seed)
    v = [rng.randrange(256) for _ in range(N_FINGERS)]
    out: list[Pressures] = []
    for _ in range(n):
        for f in range(N_FINGERS):
            v[f] = 255 if rng.random() < p255 else _clamp(v[f] + rng.randint(-step, step))
        out.append(_pressures(v))
    return out


# -- captures -----------------------------------------------------------------


def capture_frames(path: str | os.PathLike[str]) -> list[GloveFrame]:
    """Decode a glove capture (its link-type-147 records) with ``GloveFramer``.

    Frame times are the records' timestamps in seconds.
    """
    framer = GloveFramer()
    frames: list[GloveFrame] = []
    with open_capture(path) as reader:
        for record in reader:
            if record.linktype == LINKTYPE_USER0:
                frames += framer.feed(record.data, record.t_ns / 1e9)
    frames += framer.flush()
    return frames


def from_capture(path: str | os.PathLike[str]) -> list[Pressures]:
    """The pressures a glove capture decodes to, as a script."""
    return [f.pressures for f in capture_frames(path)]


# -- text scripts -------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Key:
    line: int
    t_ms: float
    pressures: Pressures


@dataclass(frozen=True, slots=True)
class _Repeat:
    line: int
    count: int
    body: list[_Key | _Repeat]


def _parse(text: str, source: str) -> list[_Key | _Repeat]:
    def fail(no: int, why: str) -> ValueError:
        return ValueError(f"{source}:{no}: {why}")

    # Stack of open blocks: (line of its 'repeat' or 0 for the file, count, items).
    stack: list[tuple[int, int, list[_Key | _Repeat]]] = [(0, 1, [])]
    for no, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        head = words[0].lower()
        if head == "repeat":
            if len(words) != 2 or not words[1].isdigit() or int(words[1]) < 1:
                raise fail(no, f"expected 'repeat N' with N >= 1, got {raw.strip()!r}")
            stack.append((no, int(words[1]), []))
        elif head == "end":
            if len(words) != 1:
                raise fail(no, f"'end' takes nothing, got {raw.strip()!r}")
            if len(stack) == 1:
                raise fail(no, "'end' without 'repeat'")
            line, count, body = stack.pop()
            if not body:
                raise fail(line, "empty repeat block")
            stack[-1][2].append(_Repeat(line, count, body))
        else:
            if len(words) != 1 + N_FINGERS:
                raise fail(no, f"expected 't_ms p1 p2 p3 p4 p5', got {raw.strip()!r}")
            try:
                t_ms = float(words[0])
            except ValueError:
                raise fail(no, f"time {words[0]!r} is not a number") from None
            if not (math.isfinite(t_ms) and t_ms >= 0):
                raise fail(no, f"time {words[0]!r} must be a finite number >= 0")
            try:
                values = [int(w) for w in words[1:]]
            except ValueError:
                raise fail(no, f"pressures must be integers, got {words[1:]!r}") from None
            if not all(0 <= v <= 255 for v in values):
                raise fail(no, f"pressures must be in 0..255, got {values}")
            stack[-1][2].append(_Key(no, t_ms, _pressures(values)))
    if len(stack) > 1:
        raise fail(stack[-1][0], "'repeat' without 'end'")
    if not stack[0][2]:
        raise ValueError(f"{source}: the script has no lines")
    return stack[0][2]


def _flatten(
    items: list[_Key | _Repeat], start: float, out: list[tuple[float, Pressures]], source: str
) -> float:
    """Append absolute keyframes to ``out``; return where the block ends (ms)."""
    cursor = start
    for item in items:
        if isinstance(item, _Key):
            t = start + item.t_ms
            if t < cursor - _EPS_MS:
                raise ValueError(
                    f"{source}:{item.line}: time {item.t_ms:g} ms is before the end of the"
                    f" previous line or block ({cursor - start:g} ms)"
                )
            out.append((t, item.pressures))
            cursor = max(cursor, t)
        else:
            first = len(out)
            duration = _flatten(item.body, cursor, out, source) - cursor
            if duration <= _EPS_MS:
                raise ValueError(f"{source}:{item.line}: a repetition must last more than 0 ms")
            body = [(t - cursor, p) for t, p in out[first:]]
            for r in range(1, item.count):
                out.extend((cursor + r * duration + t, p) for t, p in body)
            cursor += item.count * duration
    return cursor


def parse_script(
    text: str, *, period_s: float = NOMINAL_PERIOD_S, source: str = "<script>"
) -> list[Pressures]:
    """The messages a text script (module docstring) makes at ``period_s``."""
    if not period_s > 0:
        raise ValueError(f"period_s must be positive, got {period_s}")
    keys: list[tuple[float, Pressures]] = []
    end = _flatten(_parse(text, source), 0.0, keys, source)
    times = [t for t, _ in keys]
    period_ms = period_s * 1000.0
    # Up to the first sample at or after the end, so the last line is always sent.
    n = max(0, math.ceil((end - _EPS_MS) / period_ms)) + 1
    out: list[Pressures] = []
    for k in range(n):
        i = bisect.bisect_right(times, k * period_ms + _EPS_MS) - 1
        out.append(keys[max(i, 0)][1])
    return out


def load_script(
    path: str | os.PathLike[str], *, period_s: float = NOMINAL_PERIOD_S
) -> list[Pressures]:
    """Read a text script file (module docstring)."""
    p = Path(path)
    return parse_script(p.read_text(encoding="utf-8"), period_s=period_s, source=str(p))


def dump_script(pressures: Iterable[Sequence[int]], *, period_s: float = NOMINAL_PERIOD_S) -> str:
    """A text script with one line per message, which ``parse_script`` reads back."""
    lines = ["# t_ms thumb index middle ring pinky"]
    for k, p in enumerate(pressures):
        t = f"{k * period_s * 1000.0:.4f}".rstrip("0").rstrip(".")
        lines.append(" ".join((t, *map(str, _pressures(p)))))
    return "\n".join(lines) + "\n"
