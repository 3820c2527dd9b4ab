"""Fly a ball alone in the MuJoCo world and record its trajectory and events."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from prediction.table import BALL_RADIUS_M
from sim.ball import Ball
from sim.referee import EventKind, Referee, TrialEvent
from sim.world import World, build_world
from sim.world_config import WorldConfig
from ttbot.errors import ConfigError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Flight:
    """A ball's recorded flight.

    Attributes:
        times: sample times since release [s], shape (K,).
        pos, vel, spin: centre [m], velocity [m/s], world-frame spin [rad/s], each (K, 3).
        events: the referee's events (t since release [s]).
        first_bounce_t: time of the first table contact since release [s] (NaN if none), interpolated to the
            instant the ball's bottom reaches the surface.
        first_bounce_pos: ball centre at that instant [m] (NaN if none).
        diverged: MuJoCo could not fly the ball and reset the simulation (`World.diverged`); the flight
            stops at that step.
    """

    times: FloatArray
    pos: FloatArray
    vel: FloatArray
    spin: FloatArray
    events: tuple[TrialEvent, ...]
    first_bounce_t: float
    first_bounce_pos: FloatArray
    diverged: bool


@lru_cache(maxsize=8)
def _cached_world(config: WorldConfig) -> World:
    return build_world(config)


def fly(
    ball: Ball,
    *,
    world: World | None = None,
    config: WorldConfig | None = None,
    duration_s: float = 1.5,
    sample_dt_s: float = 0.005,
    stop_at: str = "dead",
) -> Flight:
    """Fly `ball` alone (no arm) and sample it every `sample_dt_s` [s].

    Args:
        ball: the initial state.
        world: a world to fly in (its ball is reset); default a cached world of `config`.
        config: world parameters when `world` is None.
        duration_s: the longest flight [s].
        sample_dt_s: sampling period [s], a multiple of the timestep.
        stop_at: "dead" stops when the ball touches the floor or leaves the volume, "first_bounce" after
            the first table contact, "none" flies the whole duration.
    """
    if stop_at not in ("dead", "first_bounce", "none"):
        raise ConfigError(f"stop_at must be 'dead', 'first_bounce' or 'none', got {stop_at!r}")
    w = world or _cached_world(config or WorldConfig())
    dt = w.model.opt.timestep
    every = max(1, round(sample_dt_s / dt))
    w.data.time = 0.0
    w.set_ball(ball.pos, ball.vel, ball.spin)
    referee = Referee()
    samples = [w.ball_state()]
    qpos = w.data.qpos[w.ball_qpos_adr : w.ball_qpos_adr + 3]  # a live view into MuJoCo's state
    prev_pos = qpos.copy()
    bounce_t, bounce_pos = float("nan"), np.full(3, np.nan)
    for i in range(1, round(duration_s / dt) + 1):
        w.step()
        if w.diverged:
            break
        contacts = w.ball_contacts() if w.data.ncon else []
        if contacts or referee.events or not -5.0 < qpos[0] < 5.0 or qpos[2] > 5.9:
            referee.observe(w.t, contacts, qpos)
        if np.isnan(bounce_t) and any(name == "table" for name, _ in contacts):
            bounce_t, bounce_pos = _table_touch(w, prev_pos, qpos, dt)
        prev_pos[:] = qpos
        if i % every == 0:
            samples.append(w.ball_state())
        if _over(stop_at, bounce_t, referee):
            break
    return Flight(
        times=np.array([s.t for s in samples]),
        pos=np.array([s.pos for s in samples]),
        vel=np.array([s.vel for s in samples]),
        spin=np.array([s.spin for s in samples]),
        events=tuple(referee.events),
        first_bounce_t=bounce_t,
        first_bounce_pos=bounce_pos,
        diverged=w.diverged,
    )


def _table_touch(w: World, prev_pos: FloatArray, pos: FloatArray, dt: float) -> tuple[float, FloatArray]:
    """When [s] and where (ball centre [m]) the ball met the table in the step of `dt` [s] just taken
    from `prev_pos` to `pos` (centres [m]): the world's exact bounce if it made one in this step, else
    interpolated to the instant the ball's bottom reached the surface."""
    exact = w.last_table_bounce
    if exact is not None and exact[0] >= w.t - dt - 1e-12:
        return exact[0], exact[1].copy()
    z0, z1 = prev_pos[2] - BALL_RADIUS_M, pos[2] - BALL_RADIUS_M
    u = float(np.clip(z0 / (z0 - z1), 0.0, 1.0)) if z0 != z1 else 1.0
    return w.t - dt + u * dt, prev_pos + u * (pos - prev_pos)


def _over(stop_at: str, bounce_t: float, referee: Referee) -> bool:
    """Whether a flight flown until `stop_at` is over: after the first table contact ("first_bounce",
    `bounce_t` [s] known), or once the ball touched the floor or left the volume ("dead")."""
    if stop_at == "first_bounce" and not np.isnan(bounce_t):
        return True
    dead = (EventKind.FLOOR, EventKind.OUT)
    return stop_at == "dead" and bool(referee.events) and referee.events[-1].kind in dead


def first_bounce_record(ball: Ball, config: WorldConfig | None = None, horizon_s: float = 3.0) -> dict:
    """The `sim fly` / `rollout` contract for one ball: first table bounce or a reason."""
    flight = fly(ball, config=config, duration_s=horizon_s, sample_dt_s=0.01, stop_at="first_bounce")
    if flight.diverged:
        why = "MuJoCo cannot fly this ball: its acceleration diverged (mjWARN_BADQACC) and it reset the world"
        return {"bounce_t": None, "reason": why}
    if not np.isnan(flight.first_bounce_t):
        return {
            "bounce_t": round(flight.first_bounce_t, 6),
            "bounce_pos": [round(float(v), 6) for v in flight.first_bounce_pos],
        }
    reasons = {
        EventKind.FLOOR: "the ball reaches the floor without touching the table",
        EventKind.OUT: "the ball leaves the playing volume without touching the table",
        EventKind.NET: "the ball hits the net and never touches the table",
    }
    first = next((e.kind for e in flight.events if e.kind in reasons), None)
    reason = reasons[first] if first is not None else f"no table contact within {horizon_s} s"
    return {"bounce_t": None, "reason": reason}
