"""The firmware's wire layer in C (firmware/core/wire.c) against the reference,
hardware/protocol.py: the specification's example frame and CRC check value, thousands of
seeded random frames encoded on either side and decoded on the other, and corrupted,
truncated and garbage streams fed to both decoders, which must give the same frames and
the same errors in the same order."""

from __future__ import annotations

import random
import re
from pathlib import Path

import pytest

from hardware import protocol as p
from tests.firmware.firmware_wire import CWire, build_library

ROOT = Path(__file__).resolve().parents[2]
SEED = 20
N_FRAMES = 3000


@pytest.fixture(scope="module")
def wire(tmp_path_factory) -> CWire:
    return CWire(build_library(tmp_path_factory.mktemp("wire")))


def random_frame(rng: random.Random) -> tuple[int, int, int, bytes]:
    """A frame of any type, seq, ack and payload that fits (zero bytes often)."""
    length = rng.choice((0, 2, 4, 6, 10, 16, 20, 28, 36, rng.randrange(p.MAX_BODY - 7)))
    payload = bytes(rng.choice((0, rng.randrange(256))) for _ in range(length))
    return rng.randrange(256), rng.randrange(0x10000), rng.randrange(0x10000), payload


def outcome(items) -> list:
    """Decoder output comparable across the two implementations."""
    return [(i.type, i.flags, i.seq, i.ack, i.payload) if isinstance(i, p.Frame)
            else ("error", i.reason) for i in items]


def test_crc_check_value_and_the_specification_example(wire):
    assert wire.crc16(b"123456789") == 0x29B1 == p.crc16(b"123456789")
    doc = (ROOT / "docs" / "protocol.md").read_text()
    body = bytes.fromhex(re.search(r"^body  ([0-9a-f |]+)$", doc, re.M).group(1)
                         .replace("|", ""))
    example = bytes.fromhex(re.search(r"^wire  ([0-9a-f ]+)$", doc, re.M).group(1))
    payload = p.SETPOINT.pack(0.5, -0.25)
    assert wire.encode_frame(p.MessageType.SETPOINT, 0x0102, 0x0101, payload) == example
    assert wire.crc16(body[:-2]) == int.from_bytes(body[-2:], "little")
    assert outcome(wire.decoder().feed(example)) == [(0x10, 0, 0x0102, 0x0101, payload)]
    assert wire.cobs_encode(bytes.fromhex("11220033")) == bytes.fromhex("0311220233")


def test_cobs_of_random_data_and_full_blocks(wire):
    rng = random.Random(SEED)
    samples = [bytes(range(1, 255)), bytes(range(0, 255)), b"\x00" * 300, b"\x01" * 508]
    samples += [rng.randbytes(rng.randrange(600)).replace(b"\x07", b"\x00")
                for _ in range(N_FRAMES)]
    for data in samples:
        encoded = wire.cobs_encode(data)
        assert encoded == p.cobs_encode(data)
        assert wire.cobs_decode(encoded) == data


def test_random_frames_encoded_in_c_decode_in_python_and_back(wire):
    rng = random.Random(SEED)
    for _ in range(N_FRAMES):
        type_, seq, ack, payload = random_frame(rng)
        c = wire.encode_frame(type_, seq, ack, payload)
        assert c == p.encode_frame(type_, seq, ack, payload)
        assert outcome(p.FrameDecoder().feed(c)) == [(type_, 0, seq, ack, payload)]
        assert outcome(wire.decoder().feed(c)) == [(type_, 0, seq, ack, payload)]


def test_a_body_too_long_is_refused_on_both_sides(wire):
    payload = bytes(p.MAX_BODY - 7)
    with pytest.raises(ValueError):
        p.encode_frame(1, 0, 0, payload)
    with pytest.raises(ValueError):
        wire.encode_frame(1, 0, 0, payload)


def damaged_stream(rng: random.Random, encode) -> bytes:
    """Frames with garbage between them, some flipped, truncated, cut off at the start,
    glued together or dropped into runs of garbage longer than a frame can be."""
    out = bytearray(bytes(rng.randrange(1, 256) for _ in range(rng.randrange(5))))
    for _ in range(40):
        frame = bytearray(encode(*random_frame(rng)))
        damage = rng.random()
        if damage < 0.15:        # a flipped bit anywhere (a 0x00 may appear or vanish)
            i = rng.randrange(len(frame))
            frame[i] ^= 1 << rng.randrange(8)
        elif damage < 0.25:      # truncated
            frame = frame[:rng.randrange(1, len(frame))]
        elif damage < 0.3:       # its opening delimiter lost
            frame = frame[1:]
        elif damage < 0.35:      # a byte lost inside
            del frame[rng.randrange(1, len(frame) - 1)]
        elif damage < 0.4:       # a byte duplicated
            i = rng.randrange(1, len(frame) - 1)
            frame[i:i] = frame[i:i + 1]
        elif damage < 0.45:      # runaway garbage without delimiters
            frame = bytearray(rng.randrange(1, 256) for _ in range(rng.randrange(200, 700)))
        out += frame
        if rng.random() < 0.3:   # garbage between frames, zero bytes included
            out += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
    return bytes(out)


@pytest.mark.parametrize("encoder", ["python", "c"])
def test_damaged_streams_give_the_same_frames_and_errors(wire, encoder):
    """Both decoders, fed the same damaged stream in random chunks, resynchronise on the
    same delimiters: the same frames and the same errors (reasons) in the same order."""
    rng = random.Random(f"{SEED}-{encoder}")
    encode = p.encode_frame if encoder == "python" else wire.encode_frame
    errors = frames = 0
    for _ in range(60):
        stream = damaged_stream(rng, encode)
        python, c = p.FrameDecoder(), wire.decoder()
        got_python, got_c = [], []
        i = 0
        while i < len(stream):
            n = rng.randrange(1, 64)
            got_python += list(python.feed(stream[i:i + n]))
            got_c += c.feed(stream[i:i + n])
            i += n
        assert outcome(got_c) == outcome(got_python)
        errors += sum(isinstance(x, p.DecodeError) for x in got_python)
        frames += sum(isinstance(x, p.Frame) for x in got_python)
    reasons = {x.reason for x in got_python if isinstance(x, p.DecodeError)}
    assert frames > 1200 and errors > 300, (frames, errors)   # the streams exercise both
    assert reasons <= set(p.DecodeError.REASONS)


def test_every_error_reason_is_the_same(wire):
    frame = p.encode_frame(p.MessageType.SAMPLE, 7, 6)
    setpoint = bytearray(p.encode_frame(p.MessageType.SETPOINT, 0x0102, 0x0101,
                                        p.SETPOINT.pack(0.5, -0.25)))
    setpoint[15] ^= 0x01   # 0x3f, a data byte of the inner voltage, not a COBS code byte
    cases = {
        "crc": bytes(setpoint),
        "short": b"\x00\x03\x01\x02\x00",
        "cobs": b"\x00\x09\x01\x02\x03\x00",
        "long": b"\x00" + b"\x07" * 253 + b"\x00",
    }
    for reason, stream in cases.items():
        assert outcome(wire.decoder().feed(stream)) == [("error", reason)]
        assert outcome(p.FrameDecoder().feed(stream)) == [("error", reason)]
    runaway = b"\x00" + b"\x07" * 1000 + b"\x00" + frame[1:]
    assert outcome(wire.decoder().feed(runaway)) == outcome(p.FrameDecoder().feed(runaway)) \
        == [("error", "long"), (p.MessageType.SAMPLE, 0, 7, 6, b"")]
