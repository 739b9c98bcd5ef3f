"""Nesting depth of decoded msgpack bodies (SPEC.md section 5.2)."""

from __future__ import annotations


def nesting_depth(obj: object, limit: int) -> int:
    """Depth of ``obj`` (a scalar is 1), or the first depth found beyond ``limit``.

    Iterative: a hostile body must not be able to exhaust the Python stack.
    """
    deepest = 0
    stack: list[tuple[object, int]] = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if d > limit:
            return d
        deepest = max(deepest, d)
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values())
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o)
    return deepest
