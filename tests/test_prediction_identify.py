"""Tests of prediction.identify and prediction.recorded: the ball model recovered from flights it made."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from prediction import identify as idf
from prediction import identify_bounce, identify_data, identify_flight
from prediction import physics as ph
from prediction.coefficients import PhysicsConfig
from prediction.recorded import Event, consecutive, read_events
from ttbot.cli import main
from ttbot.config import load
from ttbot.errors import InputError

TRUE = replace(
    PhysicsConfig(),
    drag_coefficient=0.45,
    lift_slope=1.2,
    lift_max=0.25,
    spin_decay_per_s=0.1,
    restitution_speeds_mps=identify_bounce.RESTITUTION_KNOTS_MPS,
    restitution_values=(0.93, 0.93, 0.93),
    slip_gain=0.4,
    friction=0.25,
    bounce_spin_coupling=0.9,
)


def _rallies(cfg: PhysicsConfig, n: int, seed: int) -> list[Event]:
    """Shots toward the robot flown by `cfg` to their bounce: (shot, bounce) rally pairs, exact."""
    rng = np.random.default_rng(seed)
    events: list[Event] = []
    while len(events) < 2 * n:
        pos = np.array([rng.uniform(1.4, 1.9), rng.uniform(-0.4, 0.4), rng.uniform(0.15, 0.4)])
        vel = np.array([-rng.uniform(5, 12), rng.uniform(-1, 1), rng.uniform(-1, 2)])
        spin = rng.normal(size=3) * 150.0 + np.array([0.0, -rng.uniform(-300, 400), 0.0])
        roll = ph.rollout(pos, vel, spin, duration_s=1.5, cfg=cfg, stop_at_bounce=True)
        if math.isnan(roll.bounce_t[0]) or roll.bounce_pos[0, 0] > -0.1:
            continue
        t_b = float(roll.bounce_t[0])
        spin_b = ph.bounce(roll.bounce_vel_in, spin[None] * math.exp(-cfg.k_spin_decay * t_b), cfg)[1][0]
        rally = f"P/g/r{len(events)}"
        events.append(Event(rally, "P", "shot_p2", 0.0, pos, vel, spin, 0))
        events.append(
            Event(rally, "P", "bounce_p1", t_b, roll.bounce_pos[0], roll.bounce_vel_out[0], spin_b, 0)
        )
    return events


def test_identify_recovers_the_coefficients_of_flights_it_made():
    """From 120 exact shot-to-bounce pairs of a known ball, the flight, spin decay and bounce come back:
    C_D within 0.02, the lift at spin ratio 0.5 within 5 %, restitution within 0.01, friction within
    0.03, and the landing residuals are below a millimetre."""
    events = _rallies(TRUE, 120, seed=3)
    res = idf.identify(events, [], base=PhysicsConfig())
    c = res.config
    assert abs(c.drag_coefficient - TRUE.drag_coefficient) < 0.02
    lift = lambda cfg: cfg.magnus_gain(8.0, 0.5 * 8.0 / cfg.ball_radius_m)  # noqa: E731
    assert abs(lift(c) / lift(TRUE) - 1) < 0.05
    assert abs(c.spin_decay_per_s - TRUE.spin_decay_per_s) < 0.02
    assert max(abs(a - b) for a, b in zip(c.restitution_values, TRUE.restitution_values, strict=True)) < 0.01
    assert abs(c.friction - TRUE.friction) < 0.03
    assert res.report["flight"]["train"]["bounce_xy_cm_median"] < 0.1
    assert res.report["bounce"]["val"]["vel_mps_median"] < 0.05


def test_a_linear_magnus_ball_is_found_linear():
    """Flights of a ball whose lift is linear in the spin (lift_max inf) give a lift curve that stays
    linear over the spin ratios played (within 5 % at S = 1)."""
    lin = replace(TRUE, lift_slope=0.3, lift_max=math.inf)
    flights = identify_data.EventFlights.of(consecutive(_rallies(lin, 80, seed=4)))
    c = identify_flight.fit_flight(flights, [], PhysicsConfig())
    assert abs(c.magnus_gain(8.0, 400.0) / lin.k_magnus - 1) < 0.05


def _tracks(cfg: PhysicsConfig, n: int, seed: int) -> list[identify_data.Segment]:
    """Free flights of `cfg` sampled at 150 Hz for 0.25 s, exact positions, their spin known."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        spin = rng.normal(size=3) * 100.0 + np.array([0.0, -rng.uniform(-200, 300), 0.0])
        roll = ph.rollout(
            [1.2, rng.uniform(-0.3, 0.3), 0.3], [-rng.uniform(6, 10), rng.uniform(-0.5, 0.5), 1.0], spin,
            duration_s=0.25, cfg=replace(cfg, dt_s=1 / 150), bounces=False,
        )  # fmt: skip
        out.append(identify_data.Segment(roll.times, roll.pos[0], spin, f"track {i}"))
    return out


def test_the_lag_check_finds_velocities_measured_after_the_event():
    """Events whose velocities a tracker measured 20 ms after the shot (as a window fit does) pull a
    plain fit's drag low; with the tracks pinning the drag, `fit_flight_and_lag` finds the lag within
    3 ms and the drag within 0.03, and flown with that lag the flights land within a centimetre."""
    events = _rallies(TRUE, 60, seed=8)
    lag_s = 0.02
    late = []
    for e in events:
        if e.kind == "shot_p2":  # the velocity 20 ms into the flight, at the event's time and place
            roll = ph.rollout(
                e.pos, e.vel, e.spin, duration_s=lag_s, cfg=replace(TRUE, dt_s=0.001), bounces=False
            )
            e = replace(e, vel=roll.vel[0, -1])
        late.append(e)
    flights = identify_data.EventFlights.of(consecutive(late))
    tracks = _tracks(TRUE, 8, seed=9)
    plain = identify_flight.fit_flight(flights, tracks, PhysicsConfig())
    cfg, lag = identify_flight.fit_flight_and_lag(flights, tracks, PhysicsConfig())
    assert abs(lag - lag_s) < 0.003
    assert abs(cfg.drag_coefficient - TRUE.drag_coefficient) < 0.03
    assert TRUE.drag_coefficient - plain.drag_coefficient > 0.1  # the lag, absorbed as too little drag
    e = identify_flight.landing_errors(identify_flight.lagged(flights, cfg, lag), cfg)
    assert np.nanmedian(e) < 0.01


def test_net_clearance_is_the_height_over_the_net_where_a_flight_crosses_it():
    """A shot flown from 1.5 m at the net's height with vz = 0 falls about g (1.5/8)^2/2 = 17 cm by the net:
    it goes under; one with vz = 1.5 m/s goes over; a flight that stays on one half has no crossing."""
    pos = np.array([[1.5, 0.0, 0.19], [1.5, 0.0, 0.19], [-0.5, 0.0, 0.2]])
    vel = np.array([[-8.0, 0.0, 0.0], [-8.0, 0.0, 1.5], [-3.0, 0.0, 0.5]])
    flights = identify_data.EventFlights(
        pos, vel, np.zeros((3, 3)), np.array([[-1.0, 0.0, 0.02]] * 3), np.full(3, 0.3), ("a>b",) * 3
    )
    c = identify_flight.net_clearance(flights, TRUE)
    assert c[0] < -0.05 and c[1] > 0.05 and np.isnan(c[2])
    # the first: no spin; drag makes it take longer to the net than in vacuum, so it falls further
    vacuum = 0.19 - 9.81 * (1.5 / 8) ** 2 / 2 - 0.1525 - 0.02
    assert vacuum - 0.04 < c[0] < vacuum


def test_track_segments_fit_the_initial_state_inside():
    """A track the model flew (150 Hz, jittered stamps) is fitted to under 0.1 mm RMS with the true
    coefficients and worse with drag 20 % off: the tracks constrain the drag."""
    rng = np.random.default_rng(5)
    roll = ph.rollout(
        [1.2, 0.0, 0.25],
        [-8.0, 0.3, 1.0],
        [0.0, -200.0, 30.0],
        duration_s=0.3,
        cfg=replace(TRUE, dt_s=1 / 150),
    )
    t = roll.times + rng.uniform(-0.003, 0.003, roll.times.size)
    seg = identify_data.track_segment(t, roll.pos[0], np.array([0.0, -200.0, 30.0]))
    assert seg is not None
    fit = identify_flight.TrackFit([seg])
    rms = lambda cfg: float(np.sqrt(np.mean(fit.residuals(cfg, 6)[0] ** 2)))  # noqa: E731
    assert rms(TRUE) < 1e-4
    assert rms(replace(TRUE, drag_coefficient=0.36)) > 5 * rms(TRUE)


def test_regular_times_undo_the_jitter_of_evenly_spaced_frames():
    """Stamps jittered by +-3 ms around a 150 Hz grid (one frame dropped) map back to the grid within 1 ms."""
    rng = np.random.default_rng(2)
    k = np.delete(np.arange(60), 30)
    grid = 0.5 + k / 150.0
    back = identify_data.regular_times(grid + rng.uniform(-0.003, 0.003, grid.size))
    assert np.max(np.abs(back - grid)) < 1e-3


def test_the_written_toml_loads_back_as_the_identified_config(tmp_path):
    """`to_toml` writes every identified field, `inf` included; `ttbot.config.load` reads it back equal."""
    cfg = replace(TRUE, lift_max=math.inf)
    path = tmp_path / "ball.toml"
    path.write_text(idf.to_toml(cfg, "a header\nof two lines"))
    back = load(PhysicsConfig, path)
    for name in idf.IDENTIFIED_FIELDS:
        assert getattr(back, name) == pytest.approx(getattr(cfg, name), rel=1e-5), name


def _write_events(path, events: list[Event]) -> None:
    with path.open("w") as f:
        for e in events:
            player, game, rally = e.rally.split("/")
            row = {"player": player, "game": game, "rally": rally, "type": e.kind, "t": e.t}
            row |= {"pos": e.pos.tolist(), "vel_out": e.vel.tolist(), "spin_out": e.spin.tolist()}
            f.write(json.dumps(row) + "\n")


def test_identify_command_writes_a_config_and_its_card(tmp_path, capsys):
    """`ttbot identify --events F --out ball.toml --json` writes a loadable config, a card naming the
    source file and the residuals, and prints the card as its last line."""
    events_file = tmp_path / "rallies.jsonl"
    _write_events(events_file, _rallies(TRUE, 40, seed=6))
    out = tmp_path / "ball.toml"
    assert main(["identify", "--events", str(events_file), "--out", str(out), "--json"]) == 0
    card = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert card["sources"]["events"]["file"] == "rallies.jsonl"
    assert set(card["flight"]) == {"train", "val"}
    assert json.loads((tmp_path / "ball.card.json").read_text())["published"]
    assert abs(load(PhysicsConfig, out).drag_coefficient - TRUE.drag_coefficient) < 0.03


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("not json", "not valid JSON"),
        ('{"type": "shot_p2", "t": 0, "pos": [0, 0, 0], "vel_out": [0, 0, 0]}', "missing key"),
        ('{"type": "lob", "t": 0, "pos": [0, 0, 0], "vel_out": [0, 0, 0], "spin_out": [0, 0, 0]}', "'type'"),
        ('{"type": "net", "t": 0, "pos": [0, 0], "vel_out": [0, 0, 0], "spin_out": [0, 0, 0]}', "'pos'"),
        ('{"type": "net", "t": NaN, "pos": [0, 0, 0], "vel_out": [0, 0, 0], "spin_out": [0, 0, 0]}', "'t'"),
    ],
)
def test_a_bad_events_line_names_the_file_and_line(tmp_path, line, message):
    """Each kind of bad line raises InputError with FILE:line N and what is wrong; the command exits 2."""
    f = tmp_path / "ev.jsonl"
    good = '{"type": "net", "t": 0, "pos": [0, 0, 0], "vel_out": [0, 0, 0], "spin_out": [0, 0, 0]}'
    f.write_text(good + "\n" + line + "\n")
    with pytest.raises(InputError, match=rf"ev.jsonl:line 2: .*{message}"):
        read_events(f)
    assert main(["identify", "--events", str(f), "--out", str(tmp_path / "b.toml")]) == 2
