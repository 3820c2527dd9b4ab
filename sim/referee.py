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
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from prediction.table import FLOOR_Z_M


class Outcome(StrEnum):
    """A trial's outcome (the module docstring), its value the name the reports and files carry."""

    RETURNED = "returned"
    HIT_NET = "hit_net"
    HIT_OUT = "hit_out"
    MISSED = "missed"
    INVALID_INCOMING = "invalid_incoming"


HIT_OUTCOMES = (Outcome.RETURNED, Outcome.HIT_NET, Outcome.HIT_OUT)  # a hit: any racket contact


class EventKind(StrEnum):
    """The kind of a ball's event (the module docstring), its value the name the messages and files
    carry."""

    BOUNCE_ROBOT = "bounce_robot"
    BOUNCE_OPPONENT = "bounce_opponent"
    NET = "net"
    RACKET = "racket"
    ARM = "arm"
    FLOOR = "floor"
    OUT = "out"


# the ball meets the table or the floor, or leaves the volume: each ends one of its flights
_LANDINGS = (EventKind.BOUNCE_ROBOT, EventKind.BOUNCE_OPPONENT, EventKind.FLOOR, EventKind.OUT)
PLAY_VOLUME_M = ((-5.0, 5.0), (-4.0, 4.0), (FLOOR_Z_M - 0.1, 6.0))  # x, y, z bounds [m]


@dataclass(frozen=True)
class TrialEvent:
    """One event of a ball's life: time [s], kind, ball-contact position [m] (world frame)."""

    t: float
    kind: EventKind
    pos: tuple[float, float, float]


def classify(geom_name: str, contact_pos: NDArray[np.float64]) -> EventKind:
    """The event kind for a ball contact with geom `geom_name` at `contact_pos` [m]."""
    if geom_name == "table":
        return EventKind.BOUNCE_ROBOT if contact_pos[0] < 0 else EventKind.BOUNCE_OPPONENT
    if geom_name in ("net", "floor"):
        return EventKind(geom_name)
    if geom_name.startswith("racket"):
        return EventKind.RACKET
    return EventKind.ARM


class Referee:
    """Watches the ball's contacts step by step and decides the outcome.

    Call `observe(t, contacts, ball_pos)` after every physics step with the
    ball's current contacts (`World.ball_contacts()`); read `events`,
    `outcome` (None while the rally is live) and `hit_time`.
    """

    def __init__(self) -> None:
        self.events: list[TrialEvent] = []
        self.outcome: Outcome | None = None
        self._touching: set[EventKind] = set()

    @property
    def done(self) -> bool:
        """Whether the outcome is decided."""
        return self.outcome is not None

    @property
    def serve(self) -> bool:
        """Whether the ball is a serve: its first table bounce, before any racket contact, was on the
        opponent's half (False while it has not bounced)."""
        for e in self.events:
            if e.kind in (EventKind.RACKET, EventKind.BOUNCE_ROBOT, EventKind.FLOOR, EventKind.OUT):
                return False
            if e.kind == EventKind.BOUNCE_OPPONENT:
                return True
        return False

    @property
    def hit_time(self) -> float | None:
        """Time of the first racket contact [s], if any."""
        return next((e.t for e in self.events if e.kind == EventKind.RACKET), None)

    def observe(self, t: float, contacts: list[tuple[str, NDArray[np.float64]]], ball_pos: ArrayLike) -> None:
        """Record the contacts that began this step and update the outcome."""
        now: dict[EventKind, NDArray[np.float64]] = {}
        for name, pos in contacts:
            now.setdefault(classify(name, pos), pos)
        new = [(k, p) for k, p in now.items() if k not in self._touching]
        self._touching = set(now)
        p = np.asarray(ball_pos, dtype=np.float64)
        if any(not lo <= v <= hi for v, (lo, hi) in zip(p, PLAY_VOLUME_M, strict=True)):
            new.append((EventKind.OUT, p))
        for kind, pos in new:
            if self.outcome is None:
                self.events.append(TrialEvent(t, kind, (float(pos[0]), float(pos[1]), float(pos[2]))))
                self.outcome = self._decide()

    def time_out(self) -> None:
        """Close the trial when the time limit passes with the rally undecided."""
        if self.outcome is None:
            hit = self.hit_time is not None
            legal = any(e.kind == EventKind.BOUNCE_ROBOT for e in self.events)
            self.outcome = Outcome.HIT_OUT if hit else (Outcome.MISSED if legal else Outcome.INVALID_INCOMING)

    def _decide(self) -> Outcome | None:
        kinds = [e.kind for e in self.events]
        # incoming phase: everything before the first racket contact
        first_hit = kinds.index(EventKind.RACKET) if EventKind.RACKET in kinds else None
        incoming = kinds if first_hit is None else kinds[:first_hit]
        bounces = [k for k in incoming if k in _LANDINGS]
        own = int(self.serve)  # a serve's bounce on its own half comes first
        if own and len(bounces) > 1:
            if (
                bounces[1] != EventKind.BOUNCE_ROBOT
                or EventKind.NET in incoming[: incoming.index(EventKind.BOUNCE_ROBOT)]
            ):
                return Outcome.INVALID_INCOMING  # a fault, or a let
        if first_hit is None:
            if len(bounces) <= own:
                return Outcome.MISSED if EventKind.ARM in incoming else None
            if bounces[own] != EventKind.BOUNCE_ROBOT:
                return Outcome.INVALID_INCOMING
            return Outcome.MISSED if len(bounces) > own + 1 or EventKind.ARM in incoming else None
        if len(bounces) <= own or bounces[own] != EventKind.BOUNCE_ROBOT:
            # touched before its legal bounce: a volley if it was heading for the robot's half
            return Outcome.MISSED
        after = kinds[first_hit + 1 :]
        for k in after:
            if k == EventKind.BOUNCE_OPPONENT:
                return Outcome.RETURNED
            if k in (EventKind.BOUNCE_ROBOT, EventKind.FLOOR, EventKind.OUT, EventKind.ARM):
                return Outcome.HIT_NET if EventKind.NET in after[: after.index(k)] else Outcome.HIT_OUT
        return None
