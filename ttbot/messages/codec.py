"""The primitive codecs of the wire format: each a pair (encode a value, decode it from a `Reader`).

`F64`, `U32`, `STR` (u16 length + UTF-8), `STRS` (u16 count + strings), `vec(n)` (n f64),
`arr(c)` (u32 rows + rows x c f64), `opt(codec, none)` / `OPT_F64` / `OPT_VEC3` (u8 presence flag +
value), `BYTES` (u32 length + raw bytes), all little-endian. Decoding checks every length against
the remaining bytes and that every float is finite; any failure raises `DecodeError`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import numpy as np

from ttbot.errors import DecodeError


class Reader:
    """A cursor over a payload: `take` and `unpack` consume bytes, or raise `DecodeError` when short."""

    def __init__(self, buf: bytes) -> None:
        self.buf, self.pos = memoryview(buf), 0

    def take(self, n: int) -> memoryview:
        if n < 0 or self.pos + n > len(self.buf):
            raise DecodeError(f"truncated payload: need {n} bytes at offset {self.pos}, have {len(self.buf)}")
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def unpack(self, fmt: str) -> tuple[Any, ...]:
        return struct.unpack(fmt, self.take(struct.calcsize(fmt)))


Codec = tuple[Callable[[Any], bytes], Callable[[Reader, str], Any]]
"""(encode a value to bytes, decode field `name` from a `Reader`)."""


def _finite(values: np.ndarray | float, field: str) -> None:
    if not np.all(np.isfinite(values)):
        raise DecodeError(f"field {field!r} holds a non-finite value")


def _enc_f64(v: Any) -> bytes:
    return struct.pack("<d", float(v))


def _dec_f64(r: Reader, field: str) -> float:
    (v,) = r.unpack("<d")
    _finite(v, field)
    return float(v)


def _enc_u32(v: Any) -> bytes:
    return struct.pack("<I", int(v))


def _dec_u32(r: Reader, field: str) -> int:
    return int(r.unpack("<I")[0])


def _enc_str(v: Any) -> bytes:
    b = str(v).encode()
    if len(b) > 0xFFFF:
        raise DecodeError("string too long to encode")
    return struct.pack("<H", len(b)) + b


def _dec_str(r: Reader, field: str) -> str:
    (n,) = r.unpack("<H")
    try:
        return bytes(r.take(n)).decode()
    except UnicodeDecodeError as exc:
        raise DecodeError(f"field {field!r} is not UTF-8") from exc


def _enc_strs(v: Any) -> bytes:
    return struct.pack("<H", len(v)) + b"".join(_enc_str(s) for s in v)


def _dec_strs(r: Reader, field: str) -> tuple[str, ...]:
    (n,) = r.unpack("<H")
    return tuple(_dec_str(r, field) for _ in range(n))


def vec(n: int) -> Codec:
    """`n` f64, decoded to an array of shape (n,)."""

    def enc(v: Any) -> bytes:
        a = np.asarray(v, dtype="<f8").reshape(n)
        return a.tobytes()

    def dec(r: Reader, field: str) -> np.ndarray:
        a = np.frombuffer(r.take(8 * n), dtype="<f8").astype(np.float64)
        _finite(a, field)
        return a

    return enc, dec


def arr(cols: int) -> Codec:
    """A u32 row count and rows of `cols` f64, decoded to shape (rows, cols); `cols` 0: a flat array."""

    def enc(v: Any) -> bytes:
        a = np.asarray(v, dtype="<f8").reshape(-1, cols) if cols else np.asarray(v, dtype="<f8").reshape(-1)
        return struct.pack("<I", a.shape[0]) + a.tobytes()

    def dec(r: Reader, field: str) -> np.ndarray:
        (rows,) = r.unpack("<I")
        width = max(cols, 1)
        if rows * width * 8 > len(r.buf) - r.pos:
            raise DecodeError(f"field {field!r}: {rows} rows do not fit the payload")
        a = np.frombuffer(r.take(8 * rows * width), dtype="<f8").astype(np.float64)
        _finite(a, field)
        return a.reshape(rows, cols) if cols else a

    return enc, dec


def opt(codec: Codec, none: Callable[[], Any]) -> Codec:
    """`codec` behind a u8 presence flag: None or a non-finite value is sent absent and decodes to
    `none()`."""
    enc_v, dec_v = codec

    def enc(v: Any) -> bytes:
        absent = v is None or not np.all(np.isfinite(np.asarray(v, dtype=np.float64)))
        return b"\x00" if absent else b"\x01" + enc_v(v)

    def dec(r: Reader, field: str) -> Any:
        (present,) = r.unpack("<B")
        if present not in (0, 1):
            raise DecodeError(f"field {field!r}: bad presence flag {present}")
        return dec_v(r, field) if present else none()

    return enc, dec


def _enc_bytes(v: Any) -> bytes:
    return struct.pack("<I", len(v)) + bytes(v)


def dec_bytes(r: Reader, field: str) -> bytes:
    """A u32 length and that many raw bytes."""
    (n,) = r.unpack("<I")
    return bytes(r.take(n))


F64 = (_enc_f64, _dec_f64)
U32 = (_enc_u32, _dec_u32)
STR = (_enc_str, _dec_str)
STRS = (_enc_strs, _dec_strs)
OPT_F64 = opt(F64, lambda: math.nan)
OPT_VEC3 = opt(vec(3), lambda: np.full(3, np.nan))
BYTES = (_enc_bytes, dec_bytes)


def flag(v: int) -> bool:
    """A decoded u32 flag as a bool; `DecodeError` unless it is 0 or 1."""
    if v not in (0, 1):
        raise DecodeError(f"flag must be 0 or 1, got {v}")
    return bool(v)
