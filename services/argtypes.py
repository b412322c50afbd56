"""argparse value types shared by the castsim commands (each raises
``argparse.ArgumentTypeError`` naming the value, so a wrong argument is a usage error, exit 2)."""
from __future__ import annotations

import argparse
import math
import os
import tomllib
from typing import Any, Callable, Mapping


def on_off(value: str) -> bool:
    """on/off (also true/false, yes/no, 1/0)."""
    v = value.lower()
    if v in ("on", "true", "yes", "1"):
        return True
    if v in ("off", "false", "no", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected on or off, got {value!r}")


def key_value(text: str) -> tuple[str, Any]:
    """KEY=VALUE with VALUE read as a TOML value (a bare word stays a string)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. line.dt=5e-4), got {text!r}")
    key, raw = text.split("=", 1)
    from castsim.services.toml_depth import MAX_DEPTH, depth

    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except RecursionError:  # tomllib recurses per level: [[[[... runs out of stack
        raise argparse.ArgumentTypeError(f"{key.strip()}: value nested deeper than {MAX_DEPTH} levels") from None
    except tomllib.TOMLDecodeError:
        value = raw  # a bare string, e.g. coupling.scheme=implicit
    if depth(value) > MAX_DEPTH:
        raise argparse.ArgumentTypeError(f"{key.strip()}: value nested deeper than {MAX_DEPTH} levels")
    return key.strip(), value


def positive_seconds(text: str) -> float:
    """A finite number of seconds > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def float_in(low: float, high: float, what: str) -> Callable[[str], float]:
    """A type for a finite number in (``low``, ``high``]; ``what`` names it with its unit in
    the error ("frames per simulated second")."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(v) and low < v <= high):
            raise argparse.ArgumentTypeError(f"{text} must be in ({low:g}, {high:g}] {what}")
        return v
    return parse


def run_id(text: str) -> str:
    """A run id as `castsim.protocol.keys.validate_run` accepts it."""
    from castsim.protocol.keys import validate_run
    try:
        return validate_run(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def nonneg_int(text: str) -> int:
    """A whole number >= 0."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} must be >= 0")
    return v


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be >= 1")
    return v


_BYTE_UNITS = {"": 1, "b": 1, "k": 1 << 10, "kib": 1 << 10, "m": 1 << 20, "mib": 1 << 20,
               "g": 1 << 30, "gib": 1 << 30}


def byte_size(text: str) -> int:
    """A size in bytes: a whole number, optionally with a binary unit (``512KiB``, ``8 MiB``,
    ``1G``; k/K, M, G are powers of 1024)."""
    t = text.strip()
    num = t.rstrip("KMGBikmgb ").strip()
    unit = t[len(num):].strip().lower()
    if len(t) > 32 or unit not in _BYTE_UNITS or not num.isdigit():
        raise argparse.ArgumentTypeError(f"expected a size in bytes such as 1048576, 512KiB or 8MiB, got {text!r}")
    return int(num) * _BYTE_UNITS[unit]


def env_byte_size(var: str, environ: Mapping[str, str] | None = None) -> int | None:
    """The `byte_size` in environment variable ``var`` (None when unset or blank);
    ValueError naming ``var`` when it is not a size."""
    text = (os.environ if environ is None else environ).get(var, "").strip()
    if not text:
        return None
    try:
        return byte_size(text)
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"{var}: {exc}") from None


def set_option(parser: argparse.ArgumentParser, flag: str, *, help: str | None = None,
               type: Callable[[str], Any] | None = None) -> None:
    """Give the option ``flag`` of an already built ``parser`` a command-specific help text
    and/or type (a service adds the shared participant flags, then says what they mean for
    it). KeyError when the parser has no such option."""
    for action in parser._actions:  # argparse has no public lookup by option string
        if flag in action.option_strings:
            if help is not None:
                action.help = help
            if type is not None:
                action.type = type
            return
    raise KeyError(flag)


def report_value_errors(parser: argparse.ArgumentParser, prog: str) -> None:
    """Wrap the parser's ``func(args)`` default so that a ValueError from reading the
    settings (e.g. an unreadable password or secret file) prints ``<prog>: error: ...``
    and returns 1 (a service's code for a bad setting) instead of a traceback."""
    func = parser.get_default("func")

    def guarded(args: argparse.Namespace) -> int:
        try:
            return func(args)
        except ValueError as exc:
            import sys

            print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
            return 1
    parser.set_defaults(func=guarded)


def add_output(parser: argparse.ArgumentParser, metavar: str, help: str, *, dest: str = "out",
               directory: bool = False, positional_help: str | None = None) -> None:
    """The output of a command that writes a file, ``-o/--out FILE`` (``-o/--out-dir DIR``
    when it writes into a directory), into ``dest``; the positional form is taken too
    (`outputs` resolves the two): hidden and deprecated, or shown with ``positional_help``."""
    parser.add_argument(f"{dest}_positional", nargs="?", default=None, metavar=metavar,
                        help=argparse.SUPPRESS if positional_help is None else positional_help)
    flag = "--out-dir" if directory else "--out"
    parser.add_argument("-o", flag, dest=dest, default=None, metavar=metavar, help=help)
    specs = dict(parser.get_default("output_specs") or {})
    specs[dest] = (parser, f"-o/{flag}", positional_help is None)
    parser.set_defaults(output_specs=specs)


def outputs(args: argparse.Namespace) -> None:
    """Resolve the outputs `add_output` declared: ``args.<dest>`` is the path given as -o or
    positionally (a deprecated positional prints a note on stderr); neither or both is a usage
    error (the parser's: usage, exit 2). Idempotent."""
    import sys

    for dest, (parser, flag, deprecated) in (getattr(args, "output_specs", None) or {}).items():
        given, old = getattr(args, dest), getattr(args, f"{dest}_positional", None)
        if old is not None and given is not None:
            parser.error(f"{flag} {given!r} and a positional output {old!r}: give the output once, as {flag}")
        if old is None and given is None:
            parser.error(f"the output is missing: give it as {flag}")
        if old is not None:
            if deprecated:
                print(f"{parser.prog}: note: the positional output is deprecated, write -o {old}", file=sys.stderr)
            setattr(args, dest, old)
            setattr(args, f"{dest}_positional", None)
