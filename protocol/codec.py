"""msgpack codec for the castsim messages, with strict validation.

Wire format (protocol version 1)
--------------------------------
One msgpack map per message: ``{"v": 1, "type": <TYPE>, <field>: <value>, ...}``, the
fields in dataclass order (so equal messages encode to equal bytes).

- int fields: msgpack int (a bool is not an int). float fields: msgpack float64; an int
  is accepted on decode. NaN/±inf are rejected everywhere except the fields documented
  as allowed NaN (``ErrorReply.t``, ``TipKinematics.butt_angle``; NaN only, not inf).
- bool fields: msgpack bool. str fields: msgpack str (UTF-8). bin fields
  (``Restore.state``): msgpack bin, at most ``FieldSpec.max_len`` bytes.
- numpy arrays: the map ``{"dtype": "<f8", "shape": [d0, d1, ...], "data": <bin>}``:
  always float64 little-endian, C order, ``len(data) == 8 * prod(shape)``. Any other
  dtype string is rejected. Shapes are checked per field (see ``SPECS`` and the field
  docs in ``castsim.protocol.messages``); symbolic dimensions (``m``) must agree within one
  message (``TipKinematics.sample_*``).
- mappings (``Configure.section/common``, ``Ack.info``): plain msgpack maps with str
  keys (nested maps too) whose values are nil, bool, int, float, str, arrays (lists)
  or maps, and in ``Ack.info`` also bin (an exported state); NaN is allowed inside them (free-form figures). On encode numpy scalars and
  arrays inside a mapping become plain numbers / nested lists.
- Optional fields (those with a default) may be omitted on the wire; decode fills in
  the default. Unknown fields are rejected.

Errors: `DecodeError` (not msgpack / not a map / trailing bytes), `VersionError`
(``v`` missing or not PROTOCOL_VERSION), `ValidationError` (everything else); each has
``.field`` (e.g. ``"TipKinematics.pos"``) and a message naming field, value and limit.
``encode`` applies the same checks, so a sender learns of a bad message first.
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
from dataclasses import dataclass
from typing import Any, Mapping

import msgpack
import numpy as np

from castsim.protocol.errors import DecodeError, ValidationError, VersionError
from castsim.protocol.messages import (
    MESSAGE_TYPES, PROTOCOL_VERSION, Ack, Checkpoint, Configure, ErrorReply, Finish,
    LineDiagnostics, Message, Restore, Shape, Status, Step, TipForce, TipKinematics,
)

__all__ = ["encode", "decode", "peek", "SPECS", "FieldSpec", "ARRAY_DTYPE", "ERROR_CODES",
           "MAX_STATE_BYTES"]

ARRAY_DTYPE = "<f8"
_BIG_ENDIAN = sys.byteorder == "big"
_F8 = np.dtype(ARRAY_DTYPE)
ERROR_CODES = ("decode", "validation", "version", "solver", "state", "timeout", "internal")
_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")
MAX_STATE_BYTES = 64 * 1024 * 1024  # an exported state (`castsim.protocol.state`); an FE rod of 10 000 elements ≈ 6 MB


@dataclass(frozen=True)
class FieldSpec:
    """How one field travels. kind: int | float | str | bool | bin | map | array.
    ``shapes``: allowed array shapes, ints or symbolic dims (str, equal within a
    message). ``nan_ok``: NaN allowed (floats). ``minimum``/``gt``: inclusive/exclusive
    lower bound. ``choices``/``pattern``: allowed strings. ``max_len``: bin bytes.
    ``bin_ok``: a map may hold bin values (``Ack.info["state"]``)."""

    kind: str
    shapes: tuple[tuple[int | str, ...], ...] = ()
    nan_ok: bool = False
    minimum: float | None = None
    gt: float | None = None
    choices: tuple[str, ...] = ()
    pattern: re.Pattern[str] | None = None
    max_len: int | None = None
    bin_ok: bool = False


_INT = FieldSpec("int")
_WINDOW = FieldSpec("int", minimum=0)
_ITER = FieldSpec("int", minimum=0)
_FLOAT = FieldSpec("float")
_STR = FieldSpec("str")
_MAP = FieldSpec("map")
_NAME = FieldSpec("str", pattern=_NAME_RE)
_V2 = FieldSpec("array", shapes=((2,),))
_V2_OR_EMPTY = FieldSpec("array", shapes=((2,), (0,)))
_M22_OR_EMPTY = FieldSpec("array", shapes=((2, 2), (0, 0)))

SPECS: dict[type[Message], dict[str, FieldSpec]] = {
    Configure: {
        "run": _NAME, "participant": _NAME, "t0": _FLOAT,
        "window": FieldSpec("float", gt=0.0), "section": _MAP, "common": _MAP,
    },
    Step: {
        "window": _WINDOW, "iteration": _ITER, "t0": _FLOAT, "dt": FieldSpec("float", gt=0.0),
        "use_jacobian": FieldSpec("bool"),
        "force0": _V2_OR_EMPTY, "force1": _V2_OR_EMPTY, "acc0": _V2_OR_EMPTY,
        "acc1": _V2_OR_EMPTY, "jacobian": _M22_OR_EMPTY, "windows": FieldSpec("int", minimum=1),
        "restore": FieldSpec("bool"), "checkpoint": FieldSpec("bool"),
    },
    Checkpoint: {"window": _WINDOW, "export": FieldSpec("bool")},
    Restore: {"window": _WINDOW, "state": FieldSpec("bin", max_len=MAX_STATE_BYTES)},
    Finish: {"reason": _STR},
    Ack: {
        "participant": _STR, "request": _STR, "window": _INT, "iteration": _INT,
        "t": _FLOAT, "info": FieldSpec("map", bin_ok=True, max_len=MAX_STATE_BYTES),
    },
    ErrorReply: {
        "participant": _STR, "code": FieldSpec("str", choices=ERROR_CODES), "field": _STR,
        "message": _STR, "window": _INT, "t": FieldSpec("float", nan_ok=True),
    },
    TipKinematics: {
        "window": _WINDOW, "iteration": _ITER, "t": _FLOAT,
        "pos": _V2, "vel": _V2, "acc": _V2, "butt_angle": FieldSpec("float", nan_ok=True),
        "sample_t": FieldSpec("array", shapes=(("m",),)),
        "sample_pos": FieldSpec("array", shapes=(("m", 2),)),
        "sample_vel": FieldSpec("array", shapes=(("m", 2),)),
        "sample_acc": FieldSpec("array", shapes=(("m", 2),)),
    },
    TipForce: {
        "window": _WINDOW, "iteration": _ITER, "t": _FLOAT,
        "force": _V2, "acc_ref": _V2, "jacobian": _M22_OR_EMPTY,
    },
    Shape: {
        "body": FieldSpec("str", choices=("rod", "line")), "window": _WINDOW, "t": _FLOAT,
        "positions": FieldSpec("array", shapes=(("n", 2),)),
    },
    LineDiagnostics: {
        "window": _WINDOW, "t": _FLOAT, "first_vel": _V2, "last_vel": _V2, "fly_vel": _V2,
        "kinetic": _FLOAT, "potential": _FLOAT, "work_tip": _FLOAT, "work_air": _FLOAT,
        "work_bend": _FLOAT,
        "compressed_fraction": FieldSpec("float", minimum=0.0),
        "fly_speed_max": FieldSpec("float", minimum=0.0),
    },
    Status: {
        "window": _WINDOW, "t": _FLOAT, "iterations": FieldSpec("int", minimum=0),
        "residual": _FLOAT, "wall_time": _FLOAT, "scheme": _STR,
    },
}

# The spec table must cover messages.py exactly (catches contract drift at import).
for _cls in MESSAGE_TYPES.values():
    _names = [f.name for f in dataclasses.fields(_cls)]
    assert _cls in SPECS and list(SPECS[_cls]) == _names, f"codec SPECS out of date for {_cls.__name__}"

# Fields added after protocol version 1 was fixed: left off the wire when they hold
# their default, so older peers (and the golden bytes) see the messages they know.
_OMIT_DEFAULT: dict[type[Message], tuple[tuple[str, Any], ...]] = {
    Step: (("windows", 1), ("restore", False), ("checkpoint", False)),
    Checkpoint: (("export", False),),
    Restore: (("state", b""),),
    LineDiagnostics: (("work_bend", 0.0), ("compressed_fraction", 0.0), ("fly_speed_max", 0.0)),
}


_FIELDS: dict[type[Message], tuple[dataclasses.Field, ...]] = {
    cls: tuple(dataclasses.fields(cls)) for cls in SPECS
}
_PLAN: dict[type[Message], tuple[tuple[str, str, FieldSpec], ...]] = {
    cls: tuple((f.name, f"{cls.__name__}.{f.name}", SPECS[cls][f.name]) for f in fs)
    for cls, fs in _FIELDS.items()
}
_REQUIRED: dict[type[Message], tuple[str, ...]] = {
    cls: tuple(
        f.name for f in fs
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    for cls, fs in _FIELDS.items()
}


# ------------------------------------------------------------------------ helpers
def _fmt_shape(shape: tuple) -> str:
    if len(shape) == 1:
        return f"({shape[0]},)"
    return "(" + ", ".join(str(d) for d in shape) + ")"


def _check_shape(name: str, spec: FieldSpec, shape: tuple[int, ...], dims: dict[str, tuple[int, str]]) -> None:
    if shape in spec.shapes:  # a fixed shape matches exactly (fast path)
        return
    for pattern in spec.shapes:
        if len(pattern) != len(shape):
            continue
        new: dict[str, int] = {}
        ok = True
        for want, got in zip(pattern, shape):
            if isinstance(want, int):
                ok = want == got
            else:
                bound = dims[want][0] if want in dims else new.get(want)
                if bound is None:
                    new[want] = got
                else:
                    ok = bound == got
            if not ok:
                break
        if ok:
            for sym, val in new.items():
                dims.setdefault(sym, (val, name.split(".")[-1]))
            return
    expected = " or ".join(_fmt_shape(p) for p in spec.shapes)
    syms = sorted({d for p in spec.shapes for d in p if isinstance(d, str) and d in dims})
    bound = "".join(f" with {s} = {dims[s][0]} (from {dims[s][1]})" for s in syms)
    raise ValidationError(f"{name}: expected shape {expected}{bound}, got {_fmt_shape(shape)}", name)


def _check_finite_array(name: str, arr: np.ndarray) -> None:
    if arr.size and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        idx = tuple(int(i) for i in bad)
        raise ValidationError(f"{name}: non-finite value {float(arr[idx])!r} at index {idx} (NaN/inf not allowed)", name)


def _check_finite_all(arrays: list[tuple[str, np.ndarray, bytes]]) -> None:
    """One vectorized NaN/inf test over all arrays of a message (then find the culprit)."""
    if not arrays:
        return
    raw = arrays[0][2] if len(arrays) == 1 else b"".join(a[2] for a in arrays)
    if raw and not np.isfinite(np.frombuffer(raw, dtype=_F8)).all():
        for name, arr, _ in arrays:
            _check_finite_array(name, arr)


def _check_number(name: str, spec: FieldSpec, value: float) -> None:
    if math.isnan(value):
        if not spec.nan_ok:
            raise ValidationError(f"{name}: NaN not allowed", name)
        return
    if math.isinf(value):
        raise ValidationError(f"{name}: {value} not allowed (must be finite)", name)
    if spec.minimum is not None and value < spec.minimum:
        raise ValidationError(f"{name}: {value!r} is below the minimum {spec.minimum!r}", name)
    if spec.gt is not None and value <= spec.gt:
        raise ValidationError(f"{name}: {value!r} must be > {spec.gt!r}", name)


def _check_str(name: str, spec: FieldSpec, value: str) -> None:
    if spec.choices and value not in spec.choices:
        raise ValidationError(f"{name}: {value!r} is not one of {', '.join(spec.choices)}", name)
    if spec.pattern is not None and not spec.pattern.fullmatch(value):
        raise ValidationError(f"{name}: {value!r} must match {spec.pattern.pattern}", name)


def _check_bin(name: str, spec: FieldSpec, value: bytes) -> None:
    if spec.max_len is not None and len(value) > spec.max_len:
        raise ValidationError(f"{name}: {len(value)} bytes exceed the limit of {spec.max_len}", name)


def _typename(value: Any) -> str:
    return type(value).__name__


def _plain(name: str, value: Any, depth: int = 0, bin_ok: bool = False) -> Any:
    """Mapping value -> plain msgpack/JSON-able data (encode side)."""
    if depth > 32:
        raise ValidationError(f"{name}: nested too deeply", name)
    if value is None or isinstance(value, (bool, str)):
        return value
    if bin_ok and isinstance(value, (bytes, bytearray)):
        if len(value) > MAX_STATE_BYTES:
            raise ValidationError(f"{name}: {len(value)} bytes exceed the limit of {MAX_STATE_BYTES}", name)
        return bytes(value)
    if isinstance(value, float):
        return float(value)
    if isinstance(value, int):
        return int(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValidationError(f"{name}: key {k!r} is not a str", name)
            out[k] = _plain(f"{name}.{k}", v, depth + 1, bin_ok)
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(f"{name}[{i}]", v, depth + 1, bin_ok) for i, v in enumerate(value)]
    raise ValidationError(f"{name}: value of type {_typename(value)} cannot travel in a mapping", name)


def _check_plain(name: str, value: Any, depth: int = 0, bin_ok: bool = False) -> None:
    """Validate a decoded mapping value (decode side)."""
    if depth > 32:
        raise ValidationError(f"{name}: nested too deeply", name)
    if value is None or isinstance(value, (bool, int, float, str)):
        return
    if bin_ok and isinstance(value, bytes):
        if len(value) > MAX_STATE_BYTES:
            raise ValidationError(f"{name}: {len(value)} bytes exceed the limit of {MAX_STATE_BYTES}", name)
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValidationError(f"{name}: key {k!r} is not a str", name)
            _check_plain(f"{name}.{k}", v, depth + 1, bin_ok)
        return
    if isinstance(value, list):
        for i, v in enumerate(value):
            _check_plain(f"{name}[{i}]", v, depth + 1, bin_ok)
        return
    raise ValidationError(f"{name}: value of type {_typename(value)} not allowed in a mapping", name)


# ------------------------------------------------------------------------- encode
def _encode_field(name: str, spec: FieldSpec, value: Any, dims: dict, arrays: list) -> Any:
    kind = spec.kind
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValidationError(f"{name}: expected int, got {_typename(value)} {value!r}", name)
        value = int(value)
        if spec.minimum is not None and value < spec.minimum:
            raise ValidationError(f"{name}: {value} is below the minimum {int(spec.minimum)}", name)
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValidationError(f"{name}: expected float, got {_typename(value)} {value!r}", name)
        value = float(value)
        _check_number(name, spec, value)
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ValidationError(f"{name}: expected str, got {_typename(value)} {value!r}", name)
        _check_str(name, spec, value)
        return value
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValidationError(f"{name}: expected bool, got {_typename(value)} {value!r}", name)
        return bool(value)
    if kind == "map":
        if not isinstance(value, Mapping):
            raise ValidationError(f"{name}: expected a mapping, got {_typename(value)}", name)
        return _plain(name, value, 0, spec.bin_ok)
    if kind == "bin":
        if not isinstance(value, (bytes, bytearray)):
            raise ValidationError(f"{name}: expected bytes, got {_typename(value)}", name)
        _check_bin(name, spec, value)
        return bytes(value)
    # array
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name}: expected a float64 array, got {_typename(value)} ({exc})", name) from None
    _check_shape(name, spec, arr.shape, dims)
    data = arr.tobytes()  # C order; float64 is "<f8" on the little-endian hosts we run on
    if _BIG_ENDIAN:
        data = arr.astype(ARRAY_DTYPE).tobytes()
    arrays.append((name, arr, data))
    return {"dtype": ARRAY_DTYPE, "shape": list(arr.shape), "data": data}


def _to_wire_checked(msg: Message) -> dict[str, Any]:
    """The validated wire map, field by field with the full checks (the reference path:
    it raises the error that names the first bad field)."""
    cls = type(msg)
    spec = SPECS.get(cls)
    if spec is None:
        raise ValidationError(f"type: {cls.__name__} is not a protocol message", "type")
    out: dict[str, Any] = {"v": PROTOCOL_VERSION, "type": cls.TYPE}
    dims: dict = {}
    arrays: list = []
    for fname, qual, fspec in _PLAN[cls]:
        out[fname] = _encode_field(qual, fspec, getattr(msg, fname), dims, arrays)
    _check_finite_all(arrays)
    return _omit_defaults(out, cls)


def to_wire(msg: Message) -> dict[str, Any]:
    """The validated wire map of ``msg`` (before msgpack packing)."""
    cls = type(msg)
    if cls in _fast.FAST and not _BIG_ENDIAN:
        try:
            return _omit_defaults(_fast.fast_to_wire(msg, cls), cls)
        except _fast.Slow:
            pass
    return _to_wire_checked(msg)


def _omit_defaults(out: dict[str, Any], cls: type[Message]) -> dict[str, Any]:
    for fname, default in _OMIT_DEFAULT.get(cls, ()):
        if fname in out and type(out[fname]) is type(default) and out[fname] == default:
            del out[fname]
    return out


def from_wire(obj: dict, expect: type[Message] | None = None) -> Message:
    """Validate an unpacked wire map and build the message."""
    if not _BIG_ENDIAN:
        try:
            return _fast.fast_from_wire(obj, expect)
        except _fast.Slow:
            pass
    return _from_wire_checked(obj, expect)


def encode(msg: Message) -> bytes:
    """Message -> msgpack bytes (validated; raises ValidationError)."""
    return msgpack.packb(to_wire(msg), use_bin_type=True)


# ------------------------------------------------------------------------- decode
def _decode_field(name: str, spec: FieldSpec, value: Any, dims: dict, arrays: list) -> Any:
    kind = spec.kind
    if kind == "int":
        if type(value) is not int:
            raise ValidationError(f"{name}: expected int, got {_typename(value)} {value!r}", name)
        if spec.minimum is not None and value < spec.minimum:
            raise ValidationError(f"{name}: {value} is below the minimum {int(spec.minimum)}", name)
        return value
    if kind == "float":
        if type(value) not in (int, float):
            raise ValidationError(f"{name}: expected float, got {_typename(value)} {value!r}", name)
        value = float(value)
        _check_number(name, spec, value)
        return value
    if kind == "str":
        if type(value) is not str:
            raise ValidationError(f"{name}: expected str, got {_typename(value)} {value!r}", name)
        _check_str(name, spec, value)
        return value
    if kind == "bool":
        if type(value) is not bool:
            raise ValidationError(f"{name}: expected bool, got {_typename(value)} {value!r}", name)
        return value
    if kind == "map":
        if type(value) is not dict:
            raise ValidationError(f"{name}: expected a map, got {_typename(value)}", name)
        _check_plain(name, value, 0, spec.bin_ok)
        return value
    if kind == "bin":
        if type(value) is not bytes:
            raise ValidationError(f"{name}: expected bin, got {_typename(value)}", name)
        _check_bin(name, spec, value)
        return value
    # array
    if type(value) is not dict:
        raise ValidationError(f"{name}: expected an array map {{dtype, shape, data}}, got {_typename(value)}", name)
    if len(value) != 3 or "dtype" not in value or "shape" not in value or "data" not in value:
        keys = set(value)
        missing = sorted(k for k in {"dtype", "shape", "data"} - keys if isinstance(k, str))
        extra = sorted(str(k) for k in keys - {"dtype", "shape", "data"})
        raise ValidationError(
            f"{name}: array map must have exactly dtype, shape, data"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; unknown {', '.join(extra)}" if extra else ""), name)
    dtype, shape, data = value["dtype"], value["shape"], value["data"]
    if dtype != ARRAY_DTYPE:
        raise ValidationError(f"{name}: expected dtype {ARRAY_DTYPE!r}, got {dtype!r}", name)
    if type(shape) is not list or not all(type(d) is int for d in shape):
        raise ValidationError(f"{name}: shape must be a list of non-negative ints, got {shape!r}", name)
    shape_t = tuple(shape)
    if shape_t not in spec.shapes:  # else: a fixed, known-good shape
        if any(d < 0 for d in shape):
            raise ValidationError(f"{name}: shape must be a list of non-negative ints, got {shape!r}", name)
        _check_shape(name, spec, shape_t, dims)
    if type(data) is not bytes:
        raise ValidationError(f"{name}: data must be bin, got {_typename(data)}", name)
    n = math.prod(shape_t)
    if len(data) != 8 * n:
        raise ValidationError(f"{name}: data has {len(data)} bytes, shape {_fmt_shape(shape_t)} needs {8 * n}", name)
    if not n:
        return np.zeros(shape_t)
    arr = np.frombuffer(bytearray(data), dtype=_F8)  # a writable copy
    if len(shape_t) != 1:
        arr = arr.reshape(shape_t)
    arrays.append((name, arr, data))
    return arr


def _unpack(data: Any) -> dict:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(f"expected bytes, got {_typename(data)}")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except msgpack.ExtraData as exc:
        raise DecodeError(f"trailing bytes after the message ({len(exc.extra)} bytes)") from None
    except Exception as exc:  # msgpack raises ValueError, FormatError, StackError, UnicodeDecodeError ...
        raise DecodeError(f"not a msgpack message: {exc}") from None
    if type(obj) is not dict:
        raise DecodeError(f"expected a msgpack map, got {_typename(obj)}")
    return obj


def _from_wire_checked(obj: dict, expect: type[Message] | None = None) -> Message:
    """Validate an unpacked wire map field by field and build the message (the reference
    path: it raises the error that names the first bad field)."""
    if "v" not in obj:
        raise VersionError(f"v: protocol version missing; this software speaks version {PROTOCOL_VERSION}", "v")
    v = obj["v"]
    if type(v) is not int or v != PROTOCOL_VERSION:
        raise VersionError(f"v: protocol version {v!r} received; this software speaks version {PROTOCOL_VERSION}", "v")
    if "type" not in obj:
        raise ValidationError("type: message type tag missing", "type")
    tag = obj["type"]
    cls = MESSAGE_TYPES.get(tag) if type(tag) is str else None
    if cls is None:
        raise ValidationError(f"type: unknown message type {tag!r} (known: {', '.join(MESSAGE_TYPES)})", "type")
    if expect is not None and cls is not expect:
        raise ValidationError(f"type: expected {expect.TYPE!r}, got {tag!r}", "type")
    spec = SPECS[cls]
    tname = cls.__name__
    for key in obj:
        if key not in spec and key not in ("v", "type"):
            fname = f"{tname}.{key}"
            raise ValidationError(f"{fname}: unknown field", fname if isinstance(key, str) else tname)
    for name in _REQUIRED[cls]:
        if name not in obj:
            raise ValidationError(f"{tname}.{name}: required field missing", f"{tname}.{name}")
    kwargs: dict[str, Any] = {}
    dims: dict = {}
    arrays: list = []
    for fname, qual, fspec in _PLAN[cls]:
        if fname in obj:
            kwargs[fname] = _decode_field(qual, fspec, obj[fname], dims, arrays)
    _check_finite_all(arrays)
    return cls(**kwargs)


def decode(data: bytes | bytearray | memoryview, expect: type[Message] | None = None) -> Message:
    """msgpack bytes -> Message; ``expect``: the only type accepted. Raises
    DecodeError, VersionError or ValidationError (all ProtocolError)."""
    return from_wire(_unpack(data), expect)


def peek(data: bytes | bytearray | memoryview) -> tuple[str, float | None]:
    """(type tag, sim time ``t`` (or ``t0``) in s if the message has one) without validating the
    fields; raises DecodeError when the bytes are not a map with a str type tag."""
    obj = _unpack(data)
    tag = obj.get("type")
    if type(tag) is not str:
        raise DecodeError(f"type: message type tag missing or not a str ({tag!r})", "type")
    t = obj.get("t", obj.get("t0"))  # Step/Configure carry t0
    if type(t) not in (int, float):
        return tag, None
    return tag, float(t)


# The fast path (its own module) builds its tables from the ones above.
from castsim.protocol import _codec_fast as _fast  # noqa: E402
