"""``castsim router``: a Zenoh router hosted in Python, for machines without zenohd.

Services then run in client mode and connect to it (``--mode client --connect
tcp/127.0.0.1:7447``). Runs until SIGINT/SIGTERM; exit code 0.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Sequence

from castsim.protocol.session import (DEFAULT_ROUTER_ENDPOINT, ZenohSettings, _existing_file, endpoint as _endpoint,
                                      add_security_arguments, open_session, security_from_args)
from castsim.services.stop_grace import first_signal

__all__ = ["add_parser", "main", "run_router"]

_DESCRIPTION = ("A Zenoh router hosted in Python, for machines without zenohd: services in client mode "
                "connect to it (-m client -e tcp/HOST:7447). Runs until SIGINT/SIGTERM; exit code 0.")


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-l", "--listen", action="append", type=_endpoint, default=None, metavar="ENDPOINT",
                        help=f"endpoint to listen on (repeatable; default {DEFAULT_ROUTER_ENDPOINT})")
    parser.add_argument("-e", "--connect", action="append", type=_endpoint, default=None, metavar="ENDPOINT",
                        help="another router to connect to (repeatable)")
    parser.add_argument("-c", "--config", "--zenoh-config", dest="zenoh_config", default=None, metavar="FILE",
                        type=_existing_file,
                        help="zenoh JSON5 config file (the same file works for zenohd -c), applied first; "
                             "the flags override it")
    add_security_arguments(parser)


def run_router(args: argparse.Namespace) -> int:
    try:
        settings = ZenohSettings(mode="router", listen=tuple(args.listen or (DEFAULT_ROUTER_ENDPOINT,)),
                                 connect=tuple(args.connect or ()), config_file=args.zenoh_config,
                                 **security_from_args(args))
        settings.check_security()
    except ValueError as exc:
        print(f"castsim router: {exc}", file=sys.stderr, flush=True)
        return 1
    stop = threading.Event()
    got: list[str] = []

    @first_signal  # a second signal would land inside this one's Event.set
    def on_signal(signum, _frame):
        got.append(signal.Signals(signum).name)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        session = open_session(settings)
    except Exception as exc:
        print(f"castsim router: cannot start on {', '.join(settings.listen)}: {exc}", file=sys.stderr, flush=True)
        for sig, old in previous.items():
            signal.signal(sig, old)
        return 1
    try:
        print(f"castsim router: listening on {', '.join(settings.listen)} (zid {session.zid()})",
              file=sys.stderr, flush=True)
        while not stop.wait(0.5):
            pass
        print(f"castsim router: stopping on {got[0] if got else 'request'}", file=sys.stderr, flush=True)
        return 0
    finally:
        session.close()
        for sig, old in previous.items():
            signal.signal(sig, old)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """``castsim router``; sets ``func(args) -> exit code``."""
    parser = subparsers.add_parser("router", help="run a Zenoh router (for services in client mode)",
                                   description=_DESCRIPTION)
    _add_arguments(parser)
    parser.set_defaults(func=run_router)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="castsim router", description=_DESCRIPTION)
    _add_arguments(parser)
    return run_router(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
