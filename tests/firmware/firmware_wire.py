"""The firmware's wire layer (firmware/core/wire.c) compiled for this machine as a shared
library with the core's own flags (freestanding), called through ctypes: the C side of
tests/firmware/test_firmware_wire.py."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

from firmware import generate
from firmware.ports import COMMON_FLAGS, FIRMWARE, FREESTANDING
from hardware import protocol as p

#: what wire_feed returns, as hardware/protocol.py's DecodeError reasons (None: a frame)
RESULTS = {1: None, 2: "cobs", 3: "short", 4: "crc", 5: "long"}


class WireFrame(ctypes.Structure):
    """firmware/core/wire.h WireFrame."""

    _fields_ = [("type", ctypes.c_uint8), ("flags", ctypes.c_uint8),
                ("seq", ctypes.c_uint16), ("ack", ctypes.c_uint16),
                ("payload", ctypes.POINTER(ctypes.c_uint8)), ("length", ctypes.c_uint16)]


def build_library(folder: Path) -> Path:
    """wire.c as ``folder/libgimbal_wire.so``."""
    gen = folder / "gen"
    generate.generate(gen)
    library = folder / "libgimbal_wire.so"
    includes = [f"-I{d}" for d in (FIRMWARE / "core", gen)]
    subprocess.run(["gcc", *COMMON_FLAGS, *FREESTANDING, "-O2", "-fPIC", "-shared", *includes,
                    str(FIRMWARE / "core" / "wire.c"), "-o", str(library)],
                   check=True, capture_output=True, text=True)
    return library


class CWire:
    """The C wire layer: the same operations as hardware/protocol.py."""

    def __init__(self, library: Path):
        self.lib = ctypes.CDLL(str(library))
        self.lib.wire_crc16.restype = ctypes.c_uint16
        self.lib.wire_crc16.argtypes = [ctypes.c_void_p, ctypes.c_size_t]
        self.lib.wire_cobs_encode.restype = ctypes.c_size_t
        self.lib.wire_cobs_encode.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
        self.lib.wire_cobs_decode.restype = ctypes.c_int
        self.lib.wire_cobs_decode.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
        self.lib.wire_encode.restype = ctypes.c_size_t
        self.lib.wire_encode.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint16,
                                         ctypes.c_uint16, ctypes.c_void_p, ctypes.c_size_t]
        self.lib.wire_feed.restype = ctypes.c_int
        self.lib.wire_feed.argtypes = [ctypes.c_void_p, ctypes.c_uint8,
                                       ctypes.POINTER(WireFrame)]

    def crc16(self, data: bytes) -> int:
        return self.lib.wire_crc16(data, len(data))

    def cobs_encode(self, data: bytes) -> bytes:
        out = ctypes.create_string_buffer(len(data) + len(data) // 254 + 2)
        n = self.lib.wire_cobs_encode(data, len(data), out)
        return out.raw[:n]

    def cobs_decode(self, data: bytes) -> bytes | None:
        out = ctypes.create_string_buffer(max(len(data), 1))
        n = self.lib.wire_cobs_decode(data, len(data), out)
        return None if n < 0 else out.raw[:n]

    def encode_frame(self, type_: int, seq: int, ack: int, payload: bytes = b"") -> bytes:
        out = ctypes.create_string_buffer(p.MAX_BODY + 3)
        n = self.lib.wire_encode(out, type_, seq, ack, payload, len(payload))
        if n == 0:
            raise ValueError("frame too long")
        return out.raw[:n]

    def decoder(self) -> CDecoder:
        return CDecoder(self.lib)


class CDecoder:
    """wire_feed over a byte stream: yields what hardware/protocol.py's FrameDecoder does,
    a Frame or a DecodeError (compared by reason)."""

    def __init__(self, lib):
        self.lib = lib
        self.state = ctypes.create_string_buffer(1024)   # larger than the WireDecoder
        self.lib.wire_decoder_init(self.state)
        self.frame = WireFrame()

    def feed(self, data: bytes) -> list:
        out = []
        for byte in data:
            result = self.lib.wire_feed(self.state, byte, ctypes.byref(self.frame))
            if result == 0:
                continue
            reason = RESULTS[result]
            if reason is not None:
                out.append(p.DecodeError(reason, "from the C decoder"))
                continue
            f = self.frame
            payload = ctypes.string_at(f.payload, f.length) if f.length else b""
            out.append(p.Frame(f.type, f.flags, f.seq, f.ack, payload))
        return out

