"""Referee: the ordered events of a ball's life from MuJoCo contacts, and a trial's outcome.

Events (rising edges of ball contacts, plus leaving the playing volume):
`bounce_robot` (table, x < 0), `bounce_opponent` (table, x >= 0), `net`, `racket`
(a geom whose name starts with "racket"), `arm` (any other robot geom), `floor`,
`out` (beyond the playing volume).

A serve is an incoming ball whose first table bounce is on the opponent's (the
server's) half: legal when it then crosses to the robot's half and bounces there,
touching the net on neither the way nor between (a let is replayed, not counted).
Any other ball is a rally ball and must bounce on the robot's half first.

Outcomes (DESIGN.md "Trials and their outcome"):
- `invalid_incoming`: a rally ball whose first table bounce is not on the
  robot's half, a serve that does not bounce next on the robot's half or that
  touches the net (a let), or a ball that never bounces there before it dies;
- `missed`: a legal incoming ball that the racket never touches (a volley, a
  touch before the bounce, counts as missed too);
- `returned`: racket contact, then the first table bounce on the opponent's half
  (a net cord that goes over is good);
- `hit_net`: racket contact, the ball touches the net and does not reach the
  opponent's half;
- `hit_out`: racket contact, then the ball lands anywhere but the opponent's half.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prediction.table import FLOOR_Z_M

OUTCOMES = ("returned", "hit_net", "hit_out", "missed", "invalid_incoming")
PLAY_VOLUME_M = ((-5.0, 5.0), (-4.0, 4.0), (FLOOR_Z_M - 0.1, 6.0))  # x, y, z bounds [m]


@dataclass(frozen=True)
class TrialEvent:
    """One event of a ball's life: time [s], kind, ball-contact position [m] (world frame)."""

    t: float
    kind: str
    pos: tuple[float, float, float]


def classify(geom_name: str, contact_pos: NDArray[np.float64]) -> str:
    """The event kind for a ball contact with geom `geom_name` at `contact_pos` [m]."""
    if geom_name == "table":
        return "bounce_robot" if contact_pos[0] < 0 else "bounce_opponent"
    if geom_name in ("net", "floor"):
        return geom_name
    if geom_name.startswith("racket"):
        return "racket"
    return "arm"


class Referee:
    """Watches the ball's contacts step by step and decides the outcome.

    Call `observe(t, contacts, ball_pos)` after every physics step with the
    ball's current contacts (`World.ball_contacts()`); read `events`,
    `outcome` (None while the rally is live) and `hit_time`.
    """

    def __init__(self) -> None:
        self.events: list[TrialEvent] = []
        self.outcome: str | None = None
        self._touching: set[str] = set()

    @property
    def done(self) -> bool:
        """Whether the outcome is decided."""
        return self.outcome is not None

    @property
    def serve(self) -> bool:
        """Whether the ball is a serve: its first table bounce, before any racket contact, was on the
        opponent's half (False while it has not bounced)."""
        for e in self.events:
            if e.kind in ("racket", "bounce_robot", "floor", "out"):
                return False
            if e.kind == "bounce_opponent":
                return True
        return False

    @property
    def hit_time(self) -> float | None:
        """Time of the first racket contact [s], if any."""
        return next((e.t for e in self.events if e.kind == "racket"), None)

    def observe(self, t: float, contacts: list[tuple[str, NDArray[np.float64]]], ball_pos: ArrayLike) -> None:
        """Record the contacts that began this step and update the outcome."""
        now: dict[str, NDArray[np.float64]] = {}
        for name, pos in contacts:
            now.setdefault(classify(name, pos), pos)
        new = [(k, p) for k, p in now.items() if k not in self._touching]
        self._touching = set(now)
        p = np.asarray(ball_pos, dtype=np.float64)
        if any(not lo <= v <= hi for v, (lo, hi) in zip(p, PLAY_VOLUME_M, strict=True)):
            new.append(("out", p))
        for kind, pos in new:
            if self.outcome is None:
                self.events.append(TrialEvent(t, kind, (float(pos[0]), float(pos[1]), float(pos[2]))))
                self.outcome = self._decide()

    def time_out(self) -> None:
        """Close the trial when the time limit passes with the rally undecided."""
        if self.outcome is None:
            hit = self.hit_time is not None
            legal = any(e.kind == "bounce_robot" for e in self.events)
            self.outcome = "hit_out" if hit else ("missed" if legal else "invalid_incoming")

    def _decide(self) -> str | None:
        kinds = [e.kind for e in self.events]
        # incoming phase: everything before the first racket contact
        first_hit = kinds.index("racket") if "racket" in kinds else None
        incoming = kinds if first_hit is None else kinds[:first_hit]
        bounces = [k for k in incoming if k in ("bounce_robot", "bounce_opponent", "floor", "out")]
        own = int(self.serve)  # a serve's bounce on its own half comes first
        if own and len(bounces) > 1:
            if bounces[1] != "bounce_robot" or "net" in incoming[: incoming.index("bounce_robot")]:
                return "invalid_incoming"  # a fault, or a let
        if first_hit is None:
            if len(bounces) <= own:
                return "missed" if "arm" in incoming else None
            if bounces[own] != "bounce_robot":
                return "invalid_incoming"
            return "missed" if len(bounces) > own + 1 or "arm" in incoming else None
        if len(bounces) <= own or bounces[own] != "bounce_robot":
            # touched before its legal bounce: a volley if it was heading for the robot's half
            return "missed"
        after = kinds[first_hit + 1 :]
        for k in after:
            if k == "bounce_opponent":
                return "returned"
            if k in ("bounce_robot", "floor", "out", "arm"):
                return "hit_net" if "net" in after[: after.index(k)] else "hit_out"
        return None
