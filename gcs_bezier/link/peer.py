"""Which address speaks for the vehicle on a listening UDP port.

Anyone can send a datagram to a ``udpin`` port, and a frame claiming the vehicle's system id
proves nothing about where it came from (without signing, nothing at all). So the address is
*locked*: set by the vehicle's first valid HEARTBEAT, and moved only when the locked address
has been silent past the link-loss timeout while another one has sent valid traffic, with a
HEARTBEAT, for ``move_after`` seconds (with signing, signed frames only). Frames from any
other address are dropped: they change no state, and setpoints never go to them.

Two addresses claiming the vehicle's system id while the locked one is still alive is the
alarm :attr:`PeerLock.duplicate`: a spoofer, or a second vehicle configured with the same id.
Either way the ground cannot tell which one it flies; the service holds the fleet.

A byte stream (TCP, serial) has no addresses: its one peer is the other end.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

__all__ = ["DuplicatePeer", "PeerLock"]

log = logging.getLogger(__name__)

MOVE_AFTER = 1.0  # s of valid traffic from a new address before the lock moves to it


@dataclass(frozen=True)
class DuplicatePeer:
    """Two addresses heard with the vehicle's system id at once."""

    locked: Any  # the address the link answers
    other: Any  # the one that claimed the same id
    at: float  # local monotonic time it was first heard while the locked one was alive

    def __str__(self) -> str:
        return f"heard from {_fmt(self.locked)} and from {_fmt(self.other)}"


def _fmt(addr: Any) -> str:
    if isinstance(addr, tuple) and len(addr) >= 2:
        return f"{addr[0]}:{addr[1]}"
    return str(addr)


class _Candidate:
    __slots__ = ("first", "last", "heartbeat")

    def __init__(self, now: float) -> None:
        self.first = now
        self.last = now
        self.heartbeat = False


class PeerLock:
    """The locked address of one vehicle (module docstring). ``loss_timeout`` and
    ``move_after`` are local seconds."""

    def __init__(self, loss_timeout: float = 3.0, move_after: float = MOVE_AFTER) -> None:
        self.loss_timeout = loss_timeout
        self.move_after = move_after
        self.address: Any = None
        self.heard: float | None = None  # last admitted frame from the locked address
        self.duplicate: DuplicatePeer | None = None  # the first such alarm (it stays)
        self.moves = 0
        self.refused = 0  # frames dropped because of their address
        self._candidates: dict[Any, _Candidate] = {}

    def admit(self, addr: Any, now: float, *, heartbeat: bool, signed: bool, signing: bool) -> bool:
        """Whether a frame with the vehicle's system id from ``addr`` counts (it passed every
        other check: CRC, signature, ids); ``heartbeat``: it is one."""
        if addr is None:
            return True
        if self.address is None:
            if not heartbeat:
                self.refused += 1
                return False
            self._lock(addr, now)
            return True
        if addr == self.address:
            self.heard = now
            return True
        self.refused += 1
        c = self._candidates.get(addr)
        if c is None or now - c.last > self.loss_timeout:
            c = self._candidates[addr] = _Candidate(now)
        c.last = now
        c.heartbeat = c.heartbeat or heartbeat
        assert self.heard is not None
        if now - self.heard <= self.loss_timeout:
            if self.duplicate is None:
                self.duplicate = DuplicatePeer(self.address, addr, now)
                log.warning("duplicate system id: %s", self.duplicate)
            return False
        if signing and not signed:
            return False
        if c.heartbeat and now - c.first >= self.move_after:
            log.warning("peer moved from %s to %s", _fmt(self.address), _fmt(addr))
            self.moves += 1
            self._lock(addr, now)
            return True
        return False

    def _lock(self, addr: Any, now: float) -> None:
        self.address = addr
        self.heard = now
        self._candidates.clear()
