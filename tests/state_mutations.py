"""Mutations of an exported participant state (`castsim.protocol.state` envelope), for
the state fuzz (tests/unit/services/test_state_import_fuzz.py, tests/integration/test_state_fuzz.py).

`mutations(envelope, schema, dims)` yields ``(field, label, envelope bytes)`` for every
field of the schema: numbers out of bounds, negative, NaN, ±inf, huge (beyond int64 and
float range as msgpack allows), 2**30 (the pivot that crashed the rod), wrong type, and
for arrays wrong values, lengths, shapes, dtypes, byte counts and layouts; plus the field
deleted, and set when the export left it out. The envelope stays otherwise valid, so a
refusal must name that field.
"""
from __future__ import annotations

import copy
from typing import Any, Iterator, Mapping

import msgpack
import numpy as np

BIG = 2 ** 30
#: scalar values: every one is wrong for some kind (or in no range at all)
SCALARS: dict[str, Any] = {
    "nan": float("nan"), "inf": float("inf"), "-inf": float("-inf"), "1e308": 1e308, "-1e308": -1e308,
    "2**30": BIG, "-1": -1, "-2**31": -2 ** 31, "2**63-1": 2 ** 63 - 1, "-2**63": -2 ** 63,
    "2**64-1": 2 ** 64 - 1, "2**53+1": 2 ** 53 + 1, "1.5": 1.5, "0": 0, "1e-308": 1e-308, "true": True,
    "str": "x", "nil": None, "bin": b"\x00" * 8, "list": [1.0], "map": {"a": 1},
}
#: fill values of a whole array (float64 entries)
FILLS = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf, "1e308": 1e308, "-1e308": -1e308,
         "2**30": float(BIG), "-2**31": -2.0 ** 31, "1e20": 1e20, "-1": -1.0, "0": 0.0, "1.5": 1.5}


def _array(arr: np.ndarray) -> dict[str, Any]:
    arr = np.ascontiguousarray(arr, dtype="<f8")
    return {"dtype": "<f8", "shape": list(arr.shape), "data": arr.tobytes()}


def _shape_of(spec, dims: Mapping[str, int]) -> tuple[int, ...]:
    return tuple(dims.get(d, 3) if isinstance(d, str) else d for d in spec.shape)


def _array_values(good: dict[str, Any]) -> Iterator[tuple[str, Any]]:
    arr = np.frombuffer(good["data"], "<f8").reshape(good["shape"])
    n = arr.size
    for label, v in FILLS.items():
        yield f"all {label}", _array(np.full(arr.shape, v))
    if n:
        one = arr.copy().ravel()
        one[n // 2] = np.nan
        yield "one NaN", _array(one.reshape(arr.shape))
        one[n // 2] = 1e308
        yield "one 1e308", _array(one.reshape(arr.shape))
    flat = arr.ravel()
    yield "one short", _array(flat[:-1] if n else np.zeros(0))
    yield "one long", _array(np.append(flat, 0.0))
    yield "empty", _array(np.zeros(0))
    yield "2-D", _array(flat.reshape(-1, 1) if n else np.zeros((0, 1)))
    yield "0-D", _array(np.array(1.0))
    yield "10x long", _array(np.tile(flat, 10) if n else np.zeros(10))
    for label, change in (
        ("shape huge", {"shape": [2 ** 40]}), ("shape -1", {"shape": [-1]}), ("shape str", {"shape": ["n"]}),
        ("shape 9 dims", {"shape": [1] * 9}), ("shape not a list", {"shape": 3}),
        ("data short", {"data": good["data"][:-8]}), ("data long", {"data": good["data"] + b"\0" * 8}),
        ("data str", {"data": "abc"}), ("data empty", {"data": b""}),
        ("dtype <i4", {"dtype": "<i4"}), ("dtype <f4", {"dtype": "<f4"}), ("dtype >f8", {"dtype": ">f8"}),
        ("dtype object", {"dtype": "|O"}), ("dtype int", {"dtype": 8}),
        ("extra key", {"order": "F"}),
    ):
        yield label, {**good, **change}
    yield "no data", {k: v for k, v in good.items() if k != "data"}
    yield "int32 bytes", {"dtype": "<f8", "shape": good["shape"],
                          "data": np.full(max(n, 1) * 2, BIG, dtype="<i4").tobytes()[:len(good["data"])]}
    for label, v in (("a float", 1.0), ("a str", "x"), ("a list", [1.0, 2.0]), ("nil", None), ("raw bin", b"\0" * 8)):
        yield label, v


def mutations(envelope: bytes, schema, dims: Mapping[str, int]) -> Iterator[tuple[str, str, bytes]]:
    """(field, label, mutated envelope bytes) for every field of ``schema`` (see module)."""
    env = msgpack.unpackb(envelope, raw=False)
    fields = env["fields"]
    for fname, spec in schema.fields.items():
        if spec.kind in ("array", "int_array"):
            good = fields.get(fname) or _array(np.zeros(_shape_of(spec, dims)))
            values = _array_values(good)
        else:
            values = iter(SCALARS.items())
        for label, value in values:
            bad = copy.deepcopy(env)
            bad["fields"][fname] = value
            yield fname, label, msgpack.packb(bad, use_bin_type=True)
        bad = copy.deepcopy(env)
        if fname in fields:
            del bad["fields"][fname]
            yield fname, "deleted", msgpack.packb(bad, use_bin_type=True)
