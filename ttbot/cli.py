"""The `ttbot` command line.

Each family of commands lives in one module of `ttbot.commands` that exposes
`register(sub, bench)`: `sub` is the top-level subparser set, `bench` the
subparsers of `ttbot bench`. Handlers import their heavy libraries lazily so
that `ttbot --help` stays fast. A handler returns an exit code; a
`TTBotError` becomes a one-line message on stderr and exit code 2; Ctrl-C, one line
and exit code 130.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from ttbot import __version__
from ttbot.errors import InputError, TTBotError

COMMAND_MODULES = (
    "sim",
    "robots",
    "perception",
    "prediction",
    "identify",
    "planning",
    "trials",
    "campaign",
    "deploy",
    "record",
)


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
    for leaf in _leaves(parser):
        if leaf.prog not in ("ttbot identify", "ttbot certs", "ttbot router"):  # those fly no ball
            leaf.add_argument(
                "--ball-model",
                default="",
                metavar="FILE",
                help="fly this ball model (a `ttbot identify` TOML) instead of the shipped one; "
                "the same as setting $TTBOT_BALL_MODEL",
            )
    return parser


def _leaves(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers of the commands that run something (those without subcommands of their own)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [parser]
    return [leaf for a in subs for child in a.choices.values() for leaf in _leaves(child)]


def use_ball_model(path: str) -> None:
    """Make the ball model file at `path` the default for this process and the ones it starts.

    `prediction.coefficients.DEFAULT` is read once, at import, from $TTBOT_BALL_MODEL: set before that,
    the variable takes effect everywhere; after it (a program that imported the predictor, then called
    `main`), only a file equal to the loaded ball is accepted. A bad file is a `ConfigError` naming it.
    """
    from ttbot.config import load

    env = "TTBOT_BALL_MODEL"  # prediction.coefficients.BALL_MODEL_ENV, not imported: that would load it
    if "prediction.coefficients" not in sys.modules:
        os.environ[env] = os.path.abspath(path)
        try:
            import prediction.coefficients  # noqa: F401  (loads DEFAULT from the file)
        except TTBotError as exc:
            del os.environ[env]
            raise InputError(f"--ball-model {path}: {exc}") from None
        return
    from prediction.coefficients import DEFAULT, PhysicsConfig

    try:
        ball = load(PhysicsConfig, path)
    except TTBotError as exc:
        raise InputError(f"--ball-model {path}: {exc}") from None
    if ball != DEFAULT:
        raise InputError(
            f"--ball-model {path}: this process already flies another ball model; set ${env} before it starts"
        )
    os.environ[env] = os.path.abspath(path)


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco: offscreen rendering on a CPU
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        if getattr(args, "ball_model", ""):
            use_ball_model(args.ball_model)
        return int(args.func(args) or 0)
    except TTBotError as exc:
        print(f"ttbot: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # the command has stopped what it started on the way up
        print("ttbot: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
