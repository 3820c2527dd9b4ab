"""The `ttbot` command line.

Each family of commands lives in one module of `ttbot.commands` that exposes
`register(sub, bench)`: `sub` is the top-level subparser set, `bench` the
subparsers of `ttbot bench`. Handlers import their heavy libraries lazily so
that `ttbot --help` stays fast. A handler returns an exit code; a
`TTBotError` becomes a one-line message on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from ttbot import __version__
from ttbot.errors import TTBotError

COMMAND_MODULES = ("sim", "robots", "perception", "prediction", "identify", "planning", "trials")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ttbot",
        description="Table-tennis robot arm controller: perception, prediction, planning, MuJoCo trials.",
    )
    parser.add_argument("--version", action="version", version=f"ttbot {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench_parser = sub.add_parser("bench", help="benchmarks that print their figures")
    bench = bench_parser.add_subparsers(dest="bench", metavar="WHAT", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"ttbot.commands.{name}").register(sub, bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco: offscreen rendering on a CPU
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except TTBotError as exc:
        print(f"ttbot: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
