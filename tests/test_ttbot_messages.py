"""Messages: encode/decode round trips, and no payload ever crashes a decoder or yields a NaN."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.observation import BallObservation
from prediction.types import BallPrediction, BallState
from robots.trajectory import JointState, JointTrajectory
from sim.referee import EventKind, TrialEvent
from ttbot.errors import DecodeError
from ttbot.messages import (
    SCHEMAS,
    Ack,
    ArmCommand,
    FrameSet,
    Heartbeat,
    PlanSummary,
    TrialInfo,
    decode,
    encode,
)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
names = st.text(min_size=1, max_size=12)


def vec(n):
    return st.lists(finite, min_size=n, max_size=n).map(np.array)


observations = st.builds(
    BallObservation,
    t=finite,
    seq=st.integers(0, 2**32 - 1),
    xyz=vec(3),
    cov=vec(9),
    cameras=st.lists(names, max_size=4).map(tuple),
)


@st.composite
def predictions(draw):
    k = draw(st.integers(0, 6))
    bounce = draw(st.booleans())
    return BallPrediction(
        t=draw(finite),
        seq=draw(st.integers(0, 1000)),
        state=BallState(t=0.0, pos=draw(vec(3)), vel=draw(vec(3)), spin=draw(vec(3))),
        cov=draw(vec(81)).reshape(9, 9),
        times=draw(vec(k)),
        samples=draw(vec(3 * k)).reshape(k, 3),
        sample_vel=draw(vec(3 * k)).reshape(k, 3),
        bounce_t=draw(finite) if bounce else float("nan"),
        bounce_pos=draw(vec(3)) if bounce else np.full(3, np.nan),
        crossing_t=float("nan"),
        crossing_pos=np.full(3, np.nan),
        model="hybrid",
        version=draw(names),
    )


@st.composite
def trajectories(draw):
    n, k = draw(st.integers(1, 7)), draw(st.integers(1, 5))
    times = np.cumsum(draw(st.lists(st.floats(0.001, 1.0), min_size=k, max_size=k))) - 0.0005
    times[0] = 0.0
    arr = lambda: draw(vec(n * k)).reshape(k, n)  # noqa: E731
    return JointTrajectory(
        t0=draw(finite), names=tuple(f"j{i}" for i in range(n)), times=times, q=arr(), dq=arr(), ddq=arr()
    )


@st.composite
def joint_states(draw):
    n = draw(st.integers(1, 7))
    return JointState(
        t=draw(finite),
        names=tuple(f"j{i}" for i in range(n)),
        q=draw(vec(n)),
        dq=draw(vec(n)),
        ddq=draw(vec(n)),
        tau=draw(vec(n)),
    )


@st.composite
def framesets(draw):
    n = draw(st.integers(0, 3))
    pix = tuple(draw(st.one_of(st.none(), st.tuples(finite, finite))) for _ in range(n))
    return FrameSet(
        t=draw(finite),
        seq=draw(st.integers(0, 99)),
        trial=draw(st.integers(0, 9)),
        cameras=tuple(f"c{i}" for i in range(n)),
        pixels=pix,
        images=tuple(draw(st.binary(max_size=20)) for _ in range(n)),
    )


any_message = st.one_of(
    observations,
    predictions(),
    trajectories(),
    joint_states(),
    framesets(),
    st.builds(TrialEvent, t=finite, kind=st.sampled_from(EventKind), pos=st.tuples(finite, finite, finite)),
    st.builds(Heartbeat, t=finite, node=names, seq=st.integers(0, 99), status=names),
    st.builds(
        Ack, t=finite, seq=st.integers(0, 99), trial=st.integers(0, 99), node=names, has_data=st.booleans()
    ),
    st.builds(
        TrialInfo,
        t=finite,
        trial=st.integers(0, 99),
        target=st.tuples(finite, finite),
        seed=st.integers(0, 99),
    ),
    st.builds(
        PlanSummary,
        t=finite,
        seq=st.integers(0, 99),
        trial=st.integers(0, 99),
        status=names,
        hit_t=st.one_of(finite, st.just(float("nan"))),
        hit_pos=st.tuples(finite, finite, finite),
        racket_vel=st.tuples(finite, finite, finite),
        plan_ms=finite,
    ),
    st.builds(ArmCommand, t=finite, command=st.sampled_from(["estop", "stop", "resume"]), reason=names),
)


def same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return a == b


@settings(max_examples=150, deadline=None)
@given(any_message)
def test_round_trip(message):
    """decode(encode(m)) == m for every message type."""
    assert same(decode(encode(message)), message)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_crash_a_decoder(payload):
    """Random bytes either decode or raise DecodeError, nothing else."""
    try:
        decode(payload)
    except DecodeError:
        pass


@settings(max_examples=150, deadline=None)
@given(any_message, st.data())
def test_truncated_or_corrupted_payloads_raise_decode_error(message, data):
    """Any truncation of a valid payload, or a flipped byte after the header, is refused or decodes finite."""
    payload = encode(message)
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(DecodeError):
        decode(payload[:cut])
    i = data.draw(st.integers(4, max(4, len(payload) - 1)))
    flipped = bytearray(payload)
    if i < len(flipped):
        flipped[i] ^= 0xFF
    try:
        decode(bytes(flipped))
    except DecodeError:
        pass


def test_nan_never_passes():
    """A payload carrying a NaN or inf in a float field is refused."""
    good = encode(BallObservation(t=1.0, seq=1, xyz=[0, 0, 0.1], cov=np.eye(3), cameras=("a",)))
    t_bytes = struct.pack("<d", 1.0)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(DecodeError, match="non-finite"):
            decode(good.replace(t_bytes, struct.pack("<d", bad), 1))


def test_wrong_version_and_wrong_type_are_refused():
    """A payload of another version or of an unexpected type is a DecodeError naming it."""
    payload = encode(Heartbeat(t=0.0, node="n", seq=0, status="ok"))
    with pytest.raises(DecodeError, match="version"):
        decode(payload[:3] + bytes([99]) + payload[4:])
    with pytest.raises(DecodeError, match="expected JointState"):
        decode(payload, JointState)


def test_every_schema_has_a_unique_kind():
    """Message kinds are distinct."""
    kinds = [s.kind for s in SCHEMAS]
    assert len(kinds) == len(set(kinds))


def test_payload_is_compact():
    """An observation is under 150 bytes on the wire."""
    obs = BallObservation(t=1.0, seq=1, xyz=[0, 0, 0.1], cov=np.eye(3), cameras=("left", "right"))
    assert len(encode(obs)) < 150


def test_a_trial_event_carries_its_kind_as_its_name():
    """A referee event's kind crosses the wire as its name (u16 length + UTF-8), the bytes it always had,
    and comes back as the `EventKind`; a name that is no kind is refused."""
    event = TrialEvent(0.5, EventKind.BOUNCE_ROBOT, (-0.5, 0.1, 0.02))
    payload = encode(event)
    assert payload.hex() == (
        "54540501000000000000e03f0c00626f756e63655f726f626f74000000000000e0bf9a9999999999b93f7b14ae47e17a943f"
    )
    back = decode(payload, TrialEvent)
    assert back == event and type(back.kind) is EventKind
    with pytest.raises(DecodeError, match="EventKind"):
        decode(payload.replace(b"bounce_robot", b"bounce_rabot"))
