"""MAVLink 2 framing without pymavlink's per-message overhead, byte for byte the same.

pymavlink's ``MAVLink_message.pack`` builds a header object, a few bytearrays and a CRC
object per message, which is a good part of what a mock vehicle costs at ~70 messages a
second.  :func:`pack` frames the same bytes (payload with the trailing zeros cut, header with
the encoder's sequence number and ids, CRC with the message's CRC extra) from one cached
``struct.Struct`` per message type; signed frames are left to pymavlink.  Unlike pymavlink's
``pack``, it leaves the message object as it was (pymavlink stores the frame on it).

:func:`unpack` is the other way for one whole unsigned frame of a message with scalar fields
only (what the mock receives most: setpoints, heartbeats): the message object pymavlink's
``MAVLink.decode`` builds, attributes and all, or None for pymavlink to deal with.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["pack", "unpack"]

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_MCRF4XX: Callable[[bytes, int], int] | None = getattr(mavlink, "mcrf4xx", None)

#: per message class: (field getter, payload Struct, CRC extra byte, message id), or None when
#: pymavlink packs it
_Layout = tuple[Callable[[Any], tuple[Any, ...]], struct.Struct, bytes, int]
_LAYOUTS: dict[type, _Layout | None] = {}


def _layout(cls: type) -> _Layout | None:
    """How to pack messages of ``cls``: its payload values in wire order (as its generated
    ``pack`` passes them: array elements one by one, strings as given), or None."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    spec = list(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    if any(types[name] == "char" and not n for name, n in spec):
        return None  # a single char: not in the common dialect
    if not any(n for _, n in spec):
        getter = _scalar_getter([name for name, _ in spec])
    else:
        getter = _array_getter(
            [("_" + name + "_raw", 0) if types[name] == "char" else (name, n) for name, n in spec]
        )
    return getter, cls.unpacker, bytes([cls.crc_extra]), cls.id


def _scalar_getter(names: list[str]) -> Callable[[Any], tuple[Any, ...]]:
    """Fields ``names`` of a message as a tuple."""
    if len(names) != 1:
        return operator.attrgetter(*names)
    get1 = operator.attrgetter(names[0])
    return lambda m: (get1(m),)


def _array_getter(spec: list[tuple[str, int]]) -> Callable[[Any], tuple[Any, ...]]:
    """Fields (name, array length or 0) of a message as a flat tuple."""

    def getter(m: Any) -> tuple[Any, ...]:
        out: list[Any] = []
        for name, n in spec:
            v = getattr(m, name)
            if n:
                out.extend([v[i] for i in range(n)])
            else:
                out.append(v)
        return tuple(out)

    return getter


def _crc(data: bytes) -> int:
    """CRC-16/MCRF4XX of ``data``, as pymavlink computes it."""
    if _MCRF4XX is not None:
        return _MCRF4XX(data, 0xFFFF)
    return mavlink.x25crc(data).crc


def pack(m: mavlink.MAVLink_message, enc: mavlink.MAVLink) -> bytes:
    """The frame ``m.pack(enc)`` gives (MAVLink 2, sequence ``enc.seq``, not advanced)."""
    cls = type(m)
    try:
        layout = _LAYOUTS[cls]
    except KeyError:
        layout = _LAYOUTS[cls] = _layout(cls)
    if layout is None or enc.signing.sign_outgoing:
        return m.pack(enc)
    getter, payload_struct, crc_extra, msg_id = layout
    payload = payload_struct.pack(*getter(m))
    # MAVLink 2 drops the payload's trailing zeros, keeping at least one byte
    payload = payload.rstrip(b"\x00") or payload[:1]
    header = _HEADER.pack(
        0xFD, len(payload), 0, 0, enc.seq, enc.srcSystem, enc.srcComponent,
        msg_id & 0xFFFF, msg_id >> 16,
    )  # fmt: skip
    body = header + payload
    crc = _crc(body[1:] + crc_extra)
    return body + crc.to_bytes(2, "little")


#: per message id, for :func:`unpack`: (class, payload Struct, CRC extra byte, reorder from
#: wire order to the constructor's), or None when pymavlink decodes it
_Incoming = tuple[type, struct.Struct, bytes, Callable[[tuple[Any, ...]], Any]]
_INCOMING: dict[int, _Incoming | None] = {}


def _incoming(msg_id: int) -> _Incoming | None:
    """How to unpack message ``msg_id``: None for unknown ids and array or string fields."""
    cls = mavlink.mavlink_map.get(msg_id)
    if cls is None or any(cls.array_lengths) or "char" in cls.fieldtypes:
        return None
    order = cls.orders  # constructor argument i is wire field order[i]
    reorder = operator.itemgetter(*order) if len(order) > 1 else tuple
    return cls, cls.unpacker, bytes([cls.crc_extra]), reorder


def unpack(frame: bytes) -> mavlink.MAVLink_message | None:
    """The message of ``frame`` (one whole unsigned MAVLink 2 frame) as pymavlink's
    ``MAVLink.decode`` returns it, or None (other messages, bad CRC: pymavlink decides)."""
    _, mlen, incompat, compat, seq, sysid, compid, lo, hi = _HEADER.unpack_from(frame)
    msg_id = lo | (hi << 16)
    try:
        incoming = _INCOMING[msg_id]
    except KeyError:
        incoming = _INCOMING[msg_id] = _incoming(msg_id)
    if incoming is None or incompat:
        return None
    cls, payload_struct, crc_extra, reorder = incoming
    crc = _CRC.unpack_from(frame, len(frame) - 2)[0]
    if crc != _crc(frame[1:-2] + crc_extra):
        return None
    payload = frame[10:-2]
    size = payload_struct.size
    if len(payload) < size:
        payload += bytes(size - len(payload))  # MAVLink 2 cut the trailing zeros
    m = cls(*reorder(payload_struct.unpack(payload[:size])))
    m._signed = False
    m._msgbuf = msgbuf = bytearray(frame)
    m._payload = msgbuf[6:-2]  # sic: pymavlink's offset, whatever the header length
    m._crc = crc
    m._header = mavlink.MAVLink_header(msg_id, incompat, compat, mlen, seq, sysid, compid)
    return m
