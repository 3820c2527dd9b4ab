"""Encoding and decoding of whole messages: the frame `MAGIC | kind | VERSION | fields` around the
fields of a message's schema (`ttbot.messages.schemas`), and the strict checks on the way in."""

from __future__ import annotations

import struct
from typing import Any

from ttbot.errors import DecodeError
from ttbot.messages.codec import Reader
from ttbot.messages.schemas import SCHEMAS

MAGIC = b"TT"
VERSION = 1


_BY_CLASS = {s.cls: s for s in SCHEMAS}
_BY_KIND = {s.kind: s for s in SCHEMAS}


def encode(message: Any) -> bytes:
    """The wire bytes of a message (one of the classes in `SCHEMAS`)."""
    schema = _BY_CLASS.get(type(message))
    if schema is None:
        raise DecodeError(f"no wire format for {type(message).__name__}")
    values = schema.to_fields(message)
    parts = [MAGIC, struct.pack("<BB", schema.kind, VERSION)]
    parts += [codec[0](values[name]) for name, codec in schema.fields]
    return b"".join(parts)


def decode(payload: bytes, expect: type | None = None) -> Any:
    """The message in `payload`; `DecodeError` if it is malformed, truncated, non-finite, of another
    version, or (with `expect`) of another type."""
    r = Reader(bytes(payload))
    if bytes(r.take(2)) != MAGIC:
        raise DecodeError("not a ttbot message (bad magic)")
    kind, version = r.unpack("<BB")
    if version != VERSION:
        raise DecodeError(f"message version {version}, this build speaks version {VERSION}")
    schema = _BY_KIND.get(kind)
    if schema is None:
        raise DecodeError(f"unknown message kind {kind}")
    if expect is not None and schema.cls is not expect:
        raise DecodeError(f"expected {expect.__name__}, got {schema.cls.__name__}")
    values = {name: codec[1](r, name) for name, codec in schema.fields}
    if r.pos != len(r.buf):
        raise DecodeError(f"{len(r.buf) - r.pos} trailing bytes after a {schema.cls.__name__}")
    try:
        return schema.from_fields(values)
    except DecodeError:
        raise
    except (ValueError, TypeError, KeyError) as exc:  # a domain constructor refused the values
        raise DecodeError(f"{schema.cls.__name__}: {exc}") from exc
    except Exception as exc:  # the project's own value checks (RobotError ...) are refusals too
        raise DecodeError(f"{schema.cls.__name__}: {exc}") from exc
