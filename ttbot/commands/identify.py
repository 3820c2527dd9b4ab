"""`ttbot identify`: fit the ball model (flight, spin decay, table bounce) to recorded flights.

    ttbot identify --events rallies.jsonl --tracks tracks.jsonl --out ball.toml [--holdout-player P]

writes the identified `PhysicsConfig` fields as TOML (the file the world and the predictor load:
`--ball FILE` where a command takes it, or replace prediction/models/ball.toml to make it the
default) and a card beside it (`ball.card.json`: the data files and their hashes, the command, the
residuals per part on the training and validation splits). See `prediction.identify`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add `identify` to `sub`."""
    p = sub.add_parser("identify", help="fit the ball's flight and bounce model to recorded flights")
    p.add_argument("--events", default="", help="rally events, JSON Lines (prediction/recorded.py)")
    p.add_argument("--tracks", default="", help="sampled tracks with measured spin, JSON Lines")
    p.add_argument("--out", required=True, help="TOML file to write (a .card.json is written beside it)")
    p.add_argument(
        "--holdout-player", default="", help="validate on this player's rallies (default: 1/5 by hash)"
    )
    p.add_argument(
        "--event-weight", type=float, default=1.0, help="weight of the events against the tracks (default 1)"
    )
    p.add_argument("--json", action="store_true", help="print the report as one JSON object (last line)")
    p.set_defaults(func=_identify)


def _sha(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _identify(args: argparse.Namespace) -> int:
    from prediction.identify import identify, to_toml
    from prediction.identify_data import track_segment
    from prediction.recorded import read_events
    from prediction.track_eval import read_tracks
    from ttbot.errors import InputError

    if not (args.events or args.tracks):
        raise InputError("identify: give --events FILE, --tracks FILE or both")
    if not args.event_weight > 0:
        raise InputError(f"--event-weight must be > 0, got {args.event_weight}")
    t0 = time.perf_counter()
    events = read_events(args.events) if args.events else []
    tracks = read_tracks(args.tracks) if args.tracks else []
    segments = [
        s
        for tr in tracks
        if tr.spin is not None and (s := track_segment(tr.t, tr.pos, tr.spin, f"line {tr.source_line}"))
    ]
    result = identify(
        events, segments, holdout_player=args.holdout_player or None, event_weight=args.event_weight
    )
    out = Path(args.out)
    command = "ttbot " + shlex.join(sys.argv[1:]) if sys.argv[1:2] == ["identify"] else "ttbot identify"
    sources = {
        name: {"file": Path(f).name, "sha256_16": _sha(f)}
        for name, f in (("events", args.events), ("tracks", args.tracks))
        if f
    }
    card = {
        "command": command,
        "sources": sources,
        **result.report,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    header = (
        f"Ball model identified by `{command}`\n"
        f"from {', '.join(s['file'] for s in sources.values())}; residuals in {out.stem}.card.json.\n"
        "Equations: prediction/physics.py; fields: prediction/coefficients.py (PhysicsConfig)."
    )
    out.write_text(to_toml(result.config, header))
    out.with_suffix(".card.json").write_text(json.dumps(card, indent=1) + "\n")
    _print(result.report, out)
    if args.json:
        print(json.dumps(card))
    return 0


def _print(r: dict, out: Path) -> None:
    s = r["split"]
    print(f"validation: {s['holdout']}: {s['event_flights_val']} event flights, {s['tracks_val']} tracks")
    print("flight (drag, lift)           train      val   reference(val)")
    for key, label in (
        ("bounce_xy_cm_median", "next bounce xy median [cm]"),
        ("track_rms_mm_median", "track rms median [mm]"),
    ):
        tr, va = r["flight"]["train"].get(key), r["flight"]["val"].get(key)
        ref = r["flight"]["val"].get("reference_" + key, "")
        print(f"  {label:28s} {tr!s:>6s}   {va!s:>6s}   {ref!s:>6s}")
    for kind, row in r["flight"]["val"].get("by_first_event", {}).items():
        ref, got = row["reference_bounce_xy_cm_median"], row["bounce_xy_cm_median"]
        print(f"  val, from {kind:10s} n={row['n']:<4d} {got!s:>6s} cm (reference {ref} cm)")
    print(f"spin decay                    {r['spin_decay']['per_s']:.4f} 1/s")
    b0, b = r["bounce"]["before_fit_val"], r["bounce"]["val"]
    print(
        f"bounce, val (before fit -> after): velocity {b0.get('vel_mps_median')} -> {b.get('vel_mps_median')}"
        " m/s;"
        f" surface spin {b0.get('surface_spin_mps_median')} -> {b.get('surface_spin_mps_median')} m/s"
    )
    for k, v in r["published"].items():
        lo, hi = v["published"]
        print(f"  {k:18s} {v['value']:.3f}  published {lo}-{hi}{'' if v['inside'] else '  OUTSIDE'}")
    if lag := r.get("event_state_lag"):
        w, raw = lag["val_with_lag"], lag["val_states_as_recorded"]
        t_id = r["flight"]["val"].get("bounce_time_ms_median")
        under = r["flight"]["val"].get("under_net")
        print(
            f"event state lag (a check of the event data, not in the ball): velocities fit best as measured "
            f"{lag['lag_ms']} ms after the event, with C_D {lag['drag_coefficient']:.3f}; val next bounce "
            f"{w.get('bounce_xy_cm_median')} cm, bounce time bias {w.get('bounce_time_ms_median')} ms, "
            f"tracks {w.get('track_rms_mm_median')} mm, {w.get('under_net')} under the net "
            f"(identified ball: {t_id} ms, {under} under the net); that ball flown from the states as "
            f"recorded {raw.get('bounce_xy_cm_median')} cm"
        )
    print(f"wrote {out} and {out.with_suffix('.card.json')}")
