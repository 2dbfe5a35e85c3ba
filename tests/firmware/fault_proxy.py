"""A byte-level fault proxy between the PC and a device on TCP: it forwards both directions
and, on the frames of the SETPOINT exchanges it is told, drops, corrupts, delays or
duplicates bytes and frames. The faults are outside the device, so that any device (the
firmware, which has no fault injection, or the virtual gimbal) can be put through the
virtual gimbal's fault list (hardware/faults.py: the same corruptions, by the same exchange
numbers) and through the faults a real line adds on the way to the device.

Exchanges are numbered as the virtual gimbal numbers them: new SETPOINTs (a new ``seq``)
from 1; "the reply" of an exchange is the first TELEMETRY that acknowledges it. A frame
held back delays whatever follows it in the same direction (a serial line is FIFO).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from dataclasses import dataclass

from hardware import protocol as p
from hardware.faults import FaultKind, corrupt

#: faults on the reply of an exchange (device to PC)
REPLY_FAULTS = ("garbage_before", "flip_bit", "truncate", "repeat_seq", "stale_ack",
                "delay_reply", "drop_reply", "duplicate_reply")
#: faults on the SETPOINT of an exchange (PC to device); "drop" also drops its
#: retransmission (the virtual gimbal's drop: no reply, no effect)
REQUEST_FAULTS = ("drop", "drop_request", "duplicate_request", "drop_byte", "duplicate_byte",
                  "flip_byte", "delay_bytes")


@dataclass(frozen=True)
class ProxyFault:
    """``kind`` on exchange number ``exchange``; ``ms``: how long delay_reply holds the reply
    (after the SETPOINT passed the proxy) or delay_bytes pauses inside the SETPOINT."""

    kind: str
    exchange: int
    ms: float = 0.0

    def __post_init__(self):
        if self.kind not in REPLY_FAULTS + REQUEST_FAULTS:
            raise ValueError(f"unknown proxy fault {self.kind!r}")


def split_frames(buffer: bytearray, data: bytes) -> list[bytes]:
    """Append ``data`` to ``buffer`` and cut off every complete ``00 ... 00`` frame."""
    frames = []
    for byte in data:
        buffer.append(byte)
        if byte == 0 and len(buffer) > 1:
            frames.append(bytes(buffer))
            buffer.clear()
        elif byte == 0:
            buffer[:] = b"\x00"
    return frames


def decode(frame: bytes) -> p.Frame | None:
    items = list(p.FrameDecoder().feed(b"\x00" + frame))
    return items[0] if items and isinstance(items[0], p.Frame) else None


class FaultProxy:
    """Listens on 127.0.0.1 (:attr:`url`); each PC that connects is joined to the device at
    ``device_url``. Use as a context manager.

    Attributes
    ----------
    log : list of (str, int, bytes)
        What the proxy did: (fault kind, exchange, the frame it did it to).
    to_pc : list of bytes
        Every frame the device sent, as it came (before the faults).
    """

    def __init__(self, device_url: str, faults: list[ProxyFault]):
        host, port = device_url.removeprefix("socket://").rsplit(":", 1)
        self.device_address = (host, int(port))
        self.faults = list(faults)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.url = f"socket://127.0.0.1:{self.listener.getsockname()[1]}"
        self.log: list[tuple[str, int, bytes]] = []
        self.to_pc: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._exchanges: dict[int, int] = {}   # SETPOINT seq -> exchange number
        self._replied: set[int] = set()        # exchanges whose reply went by
        self._previous_seq = 0                 # the PC's frame before the current one
        self._last_seq = 0

    def __enter__(self) -> FaultProxy:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.listener.close()

    def _fault(self, kinds: tuple[str, ...], exchange: int) -> ProxyFault | None:
        for fault in self.faults:
            if fault.exchange == exchange and fault.kind in kinds:
                return fault
        return None

    # -- the two directions ------------------------------------------------------------------
    def _from_pc(self, frame: bytes, now: float) -> list[tuple[float, bytes]]:
        decoded = decode(frame)
        if decoded is None:
            return [(now, frame)]
        self._previous_seq, self._last_seq = self._last_seq, decoded.seq
        if decoded.type != p.MessageType.SETPOINT:
            return [(now, frame)]
        new = decoded.seq not in self._exchanges
        if new:
            self._exchanges[decoded.seq] = len(self._exchanges) + 1
        n = self._exchanges[decoded.seq]
        fault = self._fault(REQUEST_FAULTS, n)
        if fault is None or (not new and fault.kind != "drop"):
            return [(now, frame)]
        self.log.append((fault.kind, n, frame))
        middle = len(frame) // 2
        if fault.kind in ("drop", "drop_request"):
            return []
        if fault.kind == "duplicate_request":
            return [(now, frame), (now, frame)]
        if fault.kind == "drop_byte":
            return [(now, frame[:middle] + frame[middle + 1:])]
        if fault.kind == "duplicate_byte":
            return [(now, frame[:middle] + frame[middle:middle + 1] + frame[middle:])]
        if fault.kind == "flip_byte":
            return [(now, frame[:middle] + bytes([frame[middle] ^ 0x04]) + frame[middle + 1:])]
        return [(now, frame[:middle]), (now + fault.ms / 1e3, frame[middle:])]  # delay_bytes

    def _from_device(self, frame: bytes, now: float) -> list[tuple[float, bytes]]:
        self.to_pc.append(frame)
        decoded = decode(frame)
        if decoded is None or decoded.type != p.MessageType.TELEMETRY:
            return [(now, frame)]
        n = self._exchanges.get(decoded.ack)
        if n is None or n in self._replied:
            return [(now, frame)]
        self._replied.add(n)
        fault = self._fault(REPLY_FAULTS, n)
        if fault is None:
            return [(now, frame)]
        self.log.append((fault.kind, n, frame))
        if fault.kind in ("garbage_before", "flip_bit", "truncate"):
            return [(now, corrupt(frame, {FaultKind(fault.kind)}))]
        if fault.kind == "repeat_seq":
            return [(now, p.encode_frame(decoded.type, decoded.seq - 1, decoded.ack,
                                         decoded.payload))]
        if fault.kind == "stale_ack":
            return [(now, p.encode_frame(decoded.type, decoded.seq, self._previous_seq,
                                         decoded.payload))]
        if fault.kind == "drop_reply":
            return []
        if fault.kind == "duplicate_reply":
            return [(now, frame), (now, frame)]
        return [(self._sent_at.get(n, now) + fault.ms / 1e3, frame)]   # delay_reply

    # -- the loop ----------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self.listener], [], [], 0.05)
            if readable:
                pc, _ = self.listener.accept()
                self._join(pc)

    def _join(self, pc: socket.socket) -> None:
        device = socket.create_connection(self.device_address)
        for s in (pc, device):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        buffers = {pc: bytearray(), device: bytearray()}
        queues: dict[socket.socket, list[tuple[float, bytes]]] = {pc: [], device: []}
        self._sent_at: dict[int, float] = {}
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                due = [t for q in queues.values() for t, _ in q[:1]]
                wait = max(0.0, min(due) - now) if due else 0.05
                readable, _, _ = select.select([pc, device], [], [], min(wait, 0.05))
                now = time.monotonic()
                for s in readable:
                    data = s.recv(4096)
                    if not data:
                        return
                    target = device if s is pc else pc
                    for frame in split_frames(buffers[s], data):
                        if s is pc:
                            out = self._from_pc(frame, now)
                            seq_n = self._exchanges.get(self._last_seq)
                            if seq_n is not None:
                                self._sent_at.setdefault(seq_n, now)
                        else:
                            out = self._from_device(frame, now)
                        queue = queues[target]
                        for release, chunk in out:   # FIFO: nothing overtakes a held frame
                            release = max([release, *(t for t, _ in queue[-1:])])
                            queue.append((release, chunk))
                for target, queue in queues.items():
                    while queue and queue[0][0] <= time.monotonic():
                        target.sendall(queue.pop(0)[1])
        except OSError:
            return
        finally:
            pc.close()
            device.close()
