"""TOML parsing with a nesting bound: `loads` is `tomllib.loads` that refuses arrays and
inline tables nested deeper than `MAX_DEPTH` levels with a `tomllib.TOMLDecodeError`
(so every ``except TOMLDecodeError`` already handles it), never a RecursionError.

`tomllib` parses nested values recursively: about 300 levels of ``[[[...`` exhaust the
interpreter's stack (RecursionError) wherever it is called. A scenario needs 3 levels
(``rod.sections[i].key``); `MAX_DEPTH` leaves room for any value a key takes.
"""
from __future__ import annotations

import tomllib
from typing import Any

__all__ = ["MAX_DEPTH", "NESTED", "loads", "depth"]

MAX_DEPTH = 32   # levels of tables, arrays and inline tables below the document
NESTED = f"arrays or inline tables nested deeper than {MAX_DEPTH} levels"  # the error's text


def depth(value: Any) -> int:
    """Nesting levels of dicts and lists in ``value`` (a scalar: 0); iterative, no recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            items = v.values()
        elif isinstance(v, list):
            items = v
        else:
            continue
        deepest = max(deepest, d + 1)
        stack.extend((x, d + 1) for x in items)
    return deepest


def loads(text: str) -> dict[str, Any]:
    """``tomllib.loads(text)``; TOMLDecodeError too when values nest deeper than `MAX_DEPTH`."""
    try:
        data = tomllib.loads(text)
    except RecursionError:  # tomllib's recursive descent ran out of stack: far deeper than the bound
        raise tomllib.TOMLDecodeError(NESTED) from None
    if depth(data) > MAX_DEPTH + 1:   # + the document itself
        raise tomllib.TOMLDecodeError(NESTED)
    return data
