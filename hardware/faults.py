"""Fault injection of the virtual gimbal (the ``[faults]`` table of the device settings,
docs/hardware.md): which faults exist, the plan of when they happen, and what a planned
fault does to a reply on the wire.

The plan counts new SETPOINT exchanges from 1; a retransmission is not a new exchange.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

from hardware import protocol as p


class FaultKind(StrEnum):
    """A fault planned by exchange number; the value is its key in ``[faults]``."""

    #: send :data:`GARBAGE` (it contains a 0x00) before the reply
    GARBAGE_BEFORE = "garbage_before"
    #: flip the lowest bit of the first payload byte after the CRC was computed
    FLIP_BIT = "flip_bit"
    #: send only the first half of the reply frame, then a 0x00
    TRUNCATE = "truncate"
    #: ignore the SETPOINT entirely (no reply, no effect), and its retransmission too
    DROP = "drop"
    #: reply with the previous device ``seq`` again
    REPEAT_SEQ = "repeat_seq"
    #: reply with ``ack`` = the ``seq`` of the previous PC frame
    STALE_ACK = "stale_ack"
    #: hold the reply back for a time (``[[exchange, ms], ...]``: :attr:`FaultPlan.delays`)
    DELAY_REPLY = "delay_reply"


#: the faults that alter the reply as it goes out, in the order the device log names them
WIRE_FAULTS = (FaultKind.FLIP_BIT, FaultKind.TRUNCATE, FaultKind.GARBAGE_BEFORE,
               FaultKind.REPEAT_SEQ, FaultKind.STALE_ACK)
#: the key of the one fault that is a single exchange number, not a list
RESET_AT = "reset_at"
#: the faults given as a list of exchange numbers (the others have a table of their own)
EXCHANGE_FAULTS = tuple(k for k in FaultKind if k is not FaultKind.DELAY_REPLY)
#: every key of ``[faults]``
FAULT_KEYS = (*(k.value for k in FaultKind), RESET_AT)
#: fault ``garbage_before``: bytes sent before the reply (a 0x00 in the middle, so the PC's
#: decoder sees two bad candidates and resynchronises on the reply's delimiter)
GARBAGE = bytes([0x5A, 0x13, 0x00, 0xC3, 0x7E])


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject, by SETPOINT exchange number (1-based, new ``seq`` only).

    Attributes
    ----------
    exchanges : mapping of FaultKind to tuple of int
        The exchanges each fault of :data:`EXCHANGE_FAULTS` is planned for (a kind left
        out: never).
    reset_at : int
        Reboot before handling this exchange (0: never).
    delays : tuple of (int, float)
        ``delay_reply``: (exchange, hold in ms) pairs. The reply to that exchange leaves
        the device this long after the SETPOINT arrived; what the device sends meanwhile
        (events, the answer to a retransmission) queues behind it, as on a serial line.
    """

    exchanges: Mapping[FaultKind, tuple[int, ...]] = field(default_factory=dict)
    reset_at: int = 0
    delays: tuple[tuple[int, float], ...] = ()

    def at(self, kind: FaultKind, exchange: int) -> bool:
        """Whether fault ``kind`` is planned for exchange number ``exchange``."""
        return exchange in self.of(kind)

    def of(self, kind: FaultKind) -> tuple[int, ...]:
        """The exchange numbers fault ``kind`` is planned for."""
        if kind is FaultKind.DELAY_REPLY:
            return tuple(n for n, _ in self.delays)
        return tuple(self.exchanges.get(kind, ()))

    def delay(self, exchange: int) -> float:
        """How long the reply to exchange number ``exchange`` is held back (s; 0: not)."""
        return sum(ms for n, ms in self.delays if n == exchange) / 1e3


def corrupt(wire: bytes, kinds: set[FaultKind]) -> bytes:
    """A reply frame as it goes on the wire with the link faults ``kinds`` applied.

    Parameters
    ----------
    wire : bytes
        The encoded frame, delimiters included.
    kinds : set of FaultKind
        The faults planned for this exchange (those not about the wire bytes are ignored).

    Returns
    -------
    bytes
        What the device sends.
    """
    if FaultKind.FLIP_BIT in kinds:
        body = bytearray(p.cobs_decode(wire[1:-1]))
        body[p.HEADER.size] ^= 0x01
        wire = bytes([p.DELIMITER]) + p.cobs_encode(bytes(body)) + bytes([p.DELIMITER])
    if FaultKind.TRUNCATE in kinds:
        wire = wire[:len(wire) // 2] + bytes([p.DELIMITER])
    if FaultKind.GARBAGE_BEFORE in kinds:
        wire = GARBAGE + wire
    return wire
