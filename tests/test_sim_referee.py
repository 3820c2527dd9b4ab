"""The referee turns contacts into ordered events and one outcome per trial."""

from __future__ import annotations

import numpy as np
import pytest

from sim.ball import Ball
from sim.flight import fly
from sim.referee import EventKind, Outcome, Referee

ROBOT, OPP = np.array([-0.5, 0.0, 0.0]), np.array([0.6, 0.0, 0.0])
RACKET = np.array([-1.6, 0.0, 0.2])
NET = np.array([0.0, 0.0, 0.1])
FLOOR = np.array([-2.0, 0.0, -0.76])


def play(*contacts: tuple[str, np.ndarray]) -> Referee:
    """Feed one contact per step, with a contact-free step between them."""
    ref = Referee()
    t = 0.0
    for name, pos in contacts:
        ref.observe(t, [(name, pos)], pos)
        ref.observe(t + 0.001, [], pos)
        t += 0.1
    return ref


@pytest.mark.parametrize(
    ("contacts", "outcome"),
    [
        ((("table", ROBOT), ("racket_face", RACKET), ("table", OPP)), Outcome.RETURNED),
        ((("table", ROBOT), ("racket_face", RACKET), ("net", NET), ("table", OPP)), Outcome.RETURNED),
        ((("table", ROBOT), ("racket_face", RACKET), ("net", NET), ("table", ROBOT)), Outcome.HIT_NET),
        ((("table", ROBOT), ("racket_face", RACKET), ("floor", FLOOR)), Outcome.HIT_OUT),
        ((("table", ROBOT), ("floor", FLOOR)), Outcome.MISSED),
        ((("table", ROBOT), ("table", ROBOT)), Outcome.MISSED),
        ((("table", ROBOT), ("link3", RACKET)), Outcome.MISSED),
        ((("racket_face", RACKET), ("table", OPP)), Outcome.MISSED),
        ((("floor", FLOOR),), Outcome.INVALID_INCOMING),
        # a rally ball's net cord that drops onto the robot's half is in play
        ((("net", NET), ("table", ROBOT), ("racket_face", RACKET), ("table", OPP)), Outcome.RETURNED),
    ],
)
def test_outcomes(contacts, outcome):
    """Each sequence of contacts gives the outcome DESIGN.md names."""
    ref = play(*contacts)
    assert ref.outcome is outcome and not ref.serve
    assert all(type(e.kind) is EventKind for e in ref.events)


@pytest.mark.parametrize(
    ("contacts", "outcome"),
    [
        ((("table", OPP), ("table", ROBOT), ("racket_face", RACKET), ("table", OPP)), Outcome.RETURNED),
        ((("table", OPP), ("table", ROBOT), ("floor", FLOOR)), Outcome.MISSED),
        ((("table", OPP), ("table", ROBOT), ("table", ROBOT)), Outcome.MISSED),
        ((("table", OPP), ("racket_face", RACKET), ("table", ROBOT)), Outcome.MISSED),  # a volley
        ((("table", OPP), ("net", NET), ("table", ROBOT)), Outcome.INVALID_INCOMING),  # a let
        ((("table", OPP), ("table", OPP)), Outcome.INVALID_INCOMING),  # two bounces on the server's half
        ((("table", OPP), ("net", NET), ("floor", FLOOR)), Outcome.INVALID_INCOMING),  # into the net
        ((("table", OPP), ("floor", FLOOR)), Outcome.INVALID_INCOMING),
    ],
)
def test_serves(contacts, outcome):
    """A ball whose first bounce is on the server's half is a serve: legal when its next bounce is on the
    robot's half with no net between (a let is not counted); then played as a rally ball is."""
    ref = play(*contacts)
    assert ref.serve and ref.outcome is outcome


def test_a_serve_is_undecided_until_its_second_bounce():
    """After the server's own bounce alone nothing is decided: the serve may still land legally."""
    ref = play(("table", OPP))
    assert ref.serve and ref.outcome is None
    ref.time_out()
    assert ref.outcome is Outcome.INVALID_INCOMING


def test_a_resting_contact_is_one_event():
    """A contact that lasts several steps is a single event (rising edge)."""
    ref = Referee()
    for i in range(5):
        ref.observe(i * 0.001, [("table", ROBOT)], ROBOT)
    assert [e.kind for e in ref.events] == [EventKind.BOUNCE_ROBOT]
    assert ref.outcome is None


def test_events_of_a_real_flight_are_ordered():
    """A ball flown in MuJoCo bounces on the robot's half, then reaches the floor: missed, in time order."""
    flight = fly(Ball(pos=[1.6, 0.0, 0.3], vel=[-7.0, 0.0, 1.2], spin=[0, 0, 0]))
    kinds = [e.kind for e in flight.events]
    assert kinds[:2] == [EventKind.BOUNCE_ROBOT, EventKind.FLOOR]
    times = [e.t for e in flight.events]
    assert times == sorted(times)


def test_time_out_closes_an_open_trial():
    """A rally still live at the time limit gets an outcome."""
    ref = play(("table", ROBOT))
    assert ref.outcome is None
    ref.time_out()
    assert ref.outcome is Outcome.MISSED
