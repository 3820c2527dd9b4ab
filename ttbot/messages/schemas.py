"""The schema of every message kind: its number on the wire, its class, its fields and their codecs
(`ttbot.messages.codec`), and how a message turns into those fields and back (with the checks the
fields alone cannot make: lengths that must agree, increasing sample times, flags)."""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from perception.observation import BallObservation
from prediction.types import BallPrediction, BallState
from robots.trajectory import JointState, JointTrajectory
from sim.referee import EventKind, TrialEvent
from ttbot.errors import DecodeError
from ttbot.messages.codec import (
    BYTES,
    F64,
    OPT_F64,
    OPT_VEC3,
    STR,
    STRS,
    U32,
    Codec,
    Reader,
    arr,
    dec_bytes,
    flag,
    vec,
)
from ttbot.messages.types import Ack, ArmCommand, FrameSet, Heartbeat, PlanSummary, TrialInfo


@dataclass(frozen=True)
class Schema:
    """One message kind: `kind` (its u8 on the wire), `cls`, its (name, codec) `fields` in wire order,
    `to_fields` (a message to its field values) and `from_fields` (decoded values to the message)."""

    kind: int
    cls: type
    fields: tuple[tuple[str, Codec], ...]
    to_fields: Callable[[Any], dict[str, Any]]
    from_fields: Callable[[dict[str, Any]], Any]


def _attrs(*names: str) -> Callable[[Any], dict[str, Any]]:
    return lambda m: {n: getattr(m, n) for n in names}


def _prediction_fields(p: BallPrediction) -> dict[str, Any]:
    return {
        **{
            n: getattr(p, n)
            for n in ("t", "seq", "cov", "times", "samples", "sample_vel", "model", "version")
        },
        **{n: getattr(p, n) for n in ("bounce_t", "bounce_pos", "crossing_t", "crossing_pos")},
        "state_t": p.state.t,
        "state_pos": p.state.pos,
        "state_vel": p.state.vel,
        "state_spin": p.state.spin,
    }


def _prediction(d: dict[str, Any]) -> BallPrediction:
    if not (len(d["times"]) == len(d["samples"]) == len(d["sample_vel"])):
        raise DecodeError("prediction: times, samples and sample_vel differ in length")
    state = BallState(
        t=d.pop("state_t"), pos=d.pop("state_pos"), vel=d.pop("state_vel"), spin=d.pop("state_spin")
    )
    return BallPrediction(state=state, cov=d.pop("cov").reshape(9, 9), **d)


def _trajectory(d: dict[str, Any]) -> JointTrajectory:
    n, k = len(d["names"]), len(d["times"])
    for f in ("q", "dq", "ddq"):
        if d[f].size != n * k:
            raise DecodeError(f"trajectory: {f} has {d[f].size} values for {k} samples of {n} joints")
        d[f] = d[f].reshape(k, n)
    if k == 0 or (k > 1 and not np.all(np.diff(d["times"]) > 0)):
        raise DecodeError("trajectory: sample times must be non-empty and strictly increasing")
    return JointTrajectory(**d)


def _joint_state(d: dict[str, Any]) -> JointState:
    n = len(d["names"])
    if any(d[f].size != n for f in ("q", "dq", "ddq", "tau")):
        raise DecodeError("joint state: arrays differ in length from the joint names")
    return JointState(**d)


def _frameset_fields(m: FrameSet) -> dict[str, Any]:
    flags = np.array([p is not None for p in m.pixels], dtype=np.float64)
    px = np.array([p if p is not None else (0.0, 0.0) for p in m.pixels], dtype=np.float64).reshape(-1, 2)
    return {
        "t": m.t,
        "seq": m.seq,
        "trial": m.trial,
        "cameras": m.cameras,
        "flags": flags,
        "px": px,
        "images": b"".join(struct.pack("<I", len(i)) + i for i in m.images),
    }


def _frameset(d: dict[str, Any]) -> FrameSet:
    n = len(d["cameras"])
    if d["flags"].size != n or d["px"].shape != (n, 2):
        raise DecodeError("frame set: pixel arrays differ in length from the cameras")
    r = Reader(d["images"])
    images = tuple(dec_bytes(r, "images") for _ in range(n))
    if r.pos != len(r.buf):
        raise DecodeError("frame set: trailing image bytes")
    pixels = tuple(
        (float(p[0]), float(p[1])) if f == 1.0 else None for f, p in zip(d["flags"], d["px"], strict=True)
    )
    return FrameSet(
        t=d["t"], seq=d["seq"], trial=d["trial"], cameras=d["cameras"], pixels=pixels, images=images
    )


SCHEMAS: tuple[Schema, ...] = (
    Schema(
        1,
        BallObservation,
        (("t", F64), ("seq", U32), ("xyz", vec(3)), ("cov", vec(9)), ("cameras", STRS)),
        _attrs("t", "seq", "xyz", "cov", "cameras"),
        lambda d: BallObservation(**d),
    ),
    Schema(
        2,
        BallPrediction,
        (
            ("t", F64),
            ("seq", U32),
            ("state_t", F64),
            ("state_pos", vec(3)),
            ("state_vel", vec(3)),
            ("state_spin", vec(3)),
            ("cov", vec(81)),
            ("times", arr(0)),
            ("samples", arr(3)),
            ("sample_vel", arr(3)),
            ("bounce_t", OPT_F64),
            ("bounce_pos", OPT_VEC3),
            ("crossing_t", OPT_F64),
            ("crossing_pos", OPT_VEC3),
            ("model", STR),
            ("version", STR),
        ),
        _prediction_fields,
        _prediction,
    ),
    Schema(
        3,
        JointTrajectory,
        (("t0", F64), ("names", STRS), ("times", arr(0)), ("q", arr(0)), ("dq", arr(0)), ("ddq", arr(0))),
        _attrs("t0", "names", "times", "q", "dq", "ddq"),
        _trajectory,
    ),
    Schema(
        4,
        JointState,
        (("t", F64), ("names", STRS), ("q", arr(0)), ("dq", arr(0)), ("ddq", arr(0)), ("tau", arr(0))),
        _attrs("t", "names", "q", "dq", "ddq", "tau"),
        _joint_state,
    ),
    Schema(
        5,
        TrialEvent,
        (("t", F64), ("kind", STR), ("pos", vec(3))),
        _attrs("t", "kind", "pos"),
        lambda d: TrialEvent(
            d["t"], EventKind(d["kind"]), (float(d["pos"][0]), float(d["pos"][1]), float(d["pos"][2]))
        ),
    ),
    Schema(
        6,
        Heartbeat,
        (("t", F64), ("node", STR), ("seq", U32), ("status", STR)),
        _attrs("t", "node", "seq", "status"),
        lambda d: Heartbeat(**d),
    ),
    Schema(
        7,
        ArmCommand,
        (("t", F64), ("command", STR), ("reason", STR)),
        _attrs("t", "command", "reason"),
        lambda d: ArmCommand(**d),
    ),
    Schema(
        8,
        FrameSet,
        (
            ("t", F64),
            ("seq", U32),
            ("trial", U32),
            ("cameras", STRS),
            ("flags", arr(0)),
            ("px", arr(2)),
            ("images", BYTES),
        ),
        _frameset_fields,
        _frameset,
    ),
    Schema(
        9,
        Ack,
        (("t", F64), ("seq", U32), ("trial", U32), ("node", STR), ("has_data", U32)),
        _attrs("t", "seq", "trial", "node", "has_data"),
        lambda d: Ack(**{**d, "has_data": flag(d["has_data"])}),
    ),
    Schema(
        10,
        TrialInfo,
        (("t", F64), ("trial", U32), ("target", vec(2)), ("seed", U32)),
        _attrs("t", "trial", "target", "seed"),
        lambda d: TrialInfo(d["t"], d["trial"], (float(d["target"][0]), float(d["target"][1])), d["seed"]),
    ),
    Schema(
        11,
        PlanSummary,
        (
            ("t", F64),
            ("seq", U32),
            ("trial", U32),
            ("status", STR),
            ("hit_t", OPT_F64),
            ("hit_pos", OPT_VEC3),
            ("racket_vel", OPT_VEC3),
            ("plan_ms", F64),
        ),
        _attrs("t", "seq", "trial", "status", "hit_t", "hit_pos", "racket_vel", "plan_ms"),
        lambda d: PlanSummary(**{**d, "hit_pos": tuple(d["hit_pos"]), "racket_vel": tuple(d["racket_vel"])}),
    ),
)
