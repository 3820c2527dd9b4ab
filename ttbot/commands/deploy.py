"""`ttbot` commands of a deployment (`configs/zenoh/`): `ttbot certs` makes the identities, `ttbot router`
runs the router they all connect to (a Zenoh session in router mode: the pip package has no `zenohd`)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add `ttbot certs` and `ttbot router` to `sub` (no benchmarks)."""
    from ttbot.credentials import DEFAULT_HOSTS, IDENTITIES

    p = sub.add_parser("certs", help="make a CA and one mutual-TLS certificate per identity (needs openssl)")
    p.add_argument("--out", default="configs/zenoh/certs", help="folder (default configs/zenoh/certs)")
    p.add_argument(
        "--identity",
        action="append",
        default=[],
        help=f"certificate common name, repeatable (default: {', '.join(IDENTITIES)})",
    )
    p.add_argument(
        "--host",
        action="append",
        default=[],
        help=f"name or address the router is reached at, repeatable (always: {', '.join(DEFAULT_HOSTS)})",
    )
    p.add_argument("--days", type=int, default=365, help="validity [days] (default 365)")
    p.set_defaults(func=_certs)
    r = sub.add_parser("router", help="run a Zenoh router (access control, TLS) from a config file")
    r.add_argument("--zenoh-config", required=True, help="Zenoh JSON5 config (configs/zenoh/router.json5)")
    r.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: run)")
    r.set_defaults(func=_router)


def _certs(args: argparse.Namespace) -> int:
    from ttbot.credentials import DEFAULT_HOSTS, IDENTITIES, make_certificates

    identities = args.identity or IDENTITIES
    written = make_certificates(args.out, identities, hosts=[*DEFAULT_HOSTS, *args.host], days=args.days)
    print(f"certs: {len(written)} files in {args.out} for {', '.join(identities)}; keep *.key private")
    return 0


def _router(args: argparse.Namespace) -> int:
    import threading

    from ttbot.transport import open_session

    session = open_session(args.zenoh_config)
    try:
        print(f"router: serving {args.zenoh_config} (Ctrl-C stops it)", flush=True)
        threading.Event().wait(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0
