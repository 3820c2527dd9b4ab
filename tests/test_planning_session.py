"""Tests of planning.session: HitSession sends a swing once, nothing while it is kept or none is found,
a re-plan when the ball moves, and forgets the last ball's plans at the next."""

from __future__ import annotations

import numpy as np
import pytest
from predictions import physics_prediction as predict

import robots
from planning.session import HitSession
from prediction.types import BallPrediction

SPEC = robots.load("kr6")
TARGET = (0.9, 0.0)


def incoming(y: float = 0.0) -> BallPrediction:
    """A ball released at (1.2, y, 0.25) m at t = 0 toward the robot that bounces near x = -0.8 m."""
    return predict(np.array([1.2, y, 0.25]), np.array([-5.5, 0.0, 1.5]), np.zeros(3), 0.0)


@pytest.fixture()
def session() -> HitSession:
    return HitSession(SPEC, target=TARGET)


def test_a_swing_is_sent_once_and_a_moved_ball_gets_a_new_one(session: HitSession) -> None:
    """The first plan is sent; the same prediction 5 ms later keeps it (nothing to send); a ball that
    moved 3 cm sideways gets a new swing, planned from the first one's commanded state."""
    sent = session.step(incoming(), session.commanded_state(0.0))
    assert sent is not None and session.running is not None and session.running.trajectory is sent
    assert session.plan_ms > 0 and session.plan_cpu_ms >= 0
    assert session.step(incoming(), session.commanded_state(0.005)) is None
    assert session.last is not None and session.last.diagnostics.reason == "kept"
    state = session.commanded_state(0.01)
    assert np.allclose(state.q, sent.sample(0.01)[0]) and np.allclose(state.dq, sent.sample(0.01)[1])
    moved = session.step(incoming(y=0.03), state)
    assert moved is not None and moved is not sent and session.running.trajectory is moved


def test_no_swing_sends_nothing_and_the_arm_stays_ready(session: HitSession) -> None:
    """A ball passing 1.5 m to the side gets no plan: nothing to send, no running plan, and the
    commanded state is still the ready pose at rest."""
    wide = predict(np.array([1.2, 1.0, 0.25]), np.array([-5.5, 0.6, 1.5]), np.zeros(3), 0.0)
    assert session.step(wide, session.commanded_state(0.0)) is None
    assert session.running is None and session.last is not None and not session.last.ok
    state = session.commanded_state(0.01)
    assert np.array_equal(state.q, SPEC.q_ready) and not state.dq.any() and not state.ddq.any()


def test_contact_passed_at_the_running_plans_hit_time(session: HitSession) -> None:
    """Before a plan no contact has passed; with one, it has from its hit time on."""
    assert not session.contact_passed(10.0)
    session.step(incoming(), session.commanded_state(0.0))
    assert session.running is not None
    hit_t = session.running.diagnostics.hit_t
    assert not session.contact_passed(hit_t - 1e-3) and session.contact_passed(hit_t)


def test_the_next_ball_forgets_the_last_ones_plan() -> None:
    """`new_ball` forgets the running plan (the next ball is planned anew, from the ready pose), keeps
    the target unless given one, and makes a new planner on the same region."""
    session = HitSession(SPEC, target=TARGET)
    first = session.step(incoming(), session.commanded_state(0.0))
    planner = session.planner
    session.new_ball()
    assert session.running is None and session.last is None and session.target == TARGET
    assert session.planner is not planner and session.planner.region is planner.region
    assert session.planner.active is None
    again = session.step(incoming(), session.commanded_state(0.0))
    assert again is not None and again is not first
    assert session.last is not None and session.last.diagnostics.reason == "planned"
    session.new_ball((1.0, 0.2))
    assert session.target == (1.0, 0.2)
