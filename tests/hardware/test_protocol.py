"""The serial protocol: COBS and CRC against published vectors, frame round trips, the
stream decoder's resynchronisation, and a hypothesis fuzz of the decoder."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware import protocol as p


@pytest.mark.parametrize(("raw", "encoded"), [
    # the examples of Cheshire & Baker / Wikipedia's COBS article
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255)) + b"\x01"),
    (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255)) + b"\x01"),
])
def test_cobs_published_vectors(raw, encoded):
    assert p.cobs_encode(raw) == encoded
    assert p.cobs_decode(encoded) == raw


def test_crc16_ccitt_false_check_value():
    assert p.crc16(b"123456789") == 0x29B1  # the catalogue check value of CRC-16/CCITT-FALSE


@given(st.binary(max_size=600))
@settings(derandomize=True, max_examples=300)
def test_cobs_round_trip_and_no_zero_bytes(data):
    encoded = p.cobs_encode(data)
    assert 0 not in encoded
    assert p.cobs_decode(encoded) == data


def test_frame_round_trip():
    payload = p.SETPOINT.pack(0.25, -1.5)
    wire = p.encode_frame(p.MessageType.SETPOINT, 513, 77, payload)
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    assert len(wire) == p.wire_bytes(p.MessageType.SETPOINT)
    frames = list(p.FrameDecoder().feed(wire))
    assert frames == [p.Frame(p.MessageType.SETPOINT, 0, 513, 77, payload)]


def test_decoder_resynchronises_after_garbage_and_reports_the_bad_frame():
    good = p.encode_frame(p.MessageType.ENABLE, 1, 0)
    garbage = bytes([0x37, 0x12, 0x00, 0x99, 0xFF, 0x05])  # a delimiter in the middle
    out = list(p.FrameDecoder().feed(good + garbage + good))
    frames = [x for x in out if isinstance(x, p.Frame)]
    errors = [x for x in out if isinstance(x, p.DecodeError)]
    assert len(frames) == 2
    assert len(errors) == 2  # the garbage on each side of its own 0x00, each one error


def test_flipped_bit_is_a_crc_error():
    wire = bytearray(p.encode_frame(p.MessageType.SETPOINT, 5, 4, p.SETPOINT.pack(1.0, 2.0)))
    wire[7] ^= 0x10
    (result,) = list(p.FrameDecoder().feed(bytes(wire)))
    assert isinstance(result, p.DecodeError) and result.reason in ("crc", "cobs")


def test_truncated_frame_is_an_error_not_a_frame():
    wire = p.encode_frame(p.MessageType.TELEMETRY, 9, 9, bytes(p.PAYLOADS[p.MessageType.TELEMETRY]))
    cut = wire[:12] + b"\x00"
    (result,) = list(p.FrameDecoder().feed(cut))
    assert isinstance(result, p.DecodeError)


def test_runaway_garbage_without_delimiters_is_bounded():
    decoder = p.FrameDecoder()
    out = list(decoder.feed(b"\x00" + bytes([0x41]) * 10_000 + b"\x00"))
    assert len(out) == 1 and out[0].reason == "long"
    assert len(decoder._buffer) == 0


@given(st.binary(max_size=2000))
@settings(derandomize=True, max_examples=500)
def test_fuzz_decoder_only_returns_frames_or_defined_errors(data):
    for item in p.FrameDecoder().feed(data):
        assert isinstance(item, p.Frame | p.DecodeError)
        if isinstance(item, p.DecodeError):
            assert item.reason in p.DecodeError.REASONS


@given(st.lists(st.tuples(st.sampled_from(list(p.MessageType)), st.integers(0, 0xFFFF),
                          st.integers(0, 0xFFFF), st.binary(max_size=40)), max_size=20),
       st.binary(max_size=30))
@settings(derandomize=True, max_examples=200)
def test_fuzz_frames_survive_interleaved_garbage(messages, garbage):
    """Every valid frame sent between garbage bursts is decoded intact: garbage costs at most
    the frames it is glued to, never desynchronises the stream."""
    stream = bytearray(garbage)
    sent = []
    for t, seq, ack, payload in messages:
        stream += p.encode_frame(t, seq, ack, payload)
        sent.append(p.Frame(t, 0, seq, ack, payload))
        stream += garbage + b"\x00"  # garbage always ends at a delimiter here
    got = [x for x in p.FrameDecoder().feed(bytes(stream)) if isinstance(x, p.Frame)]
    for frame in sent:
        assert frame in got


def test_telemetry_round_trip():
    t = p.Telemetry(123456, int(p.Status.CONFIGURED | p.Status.ENABLED), p.Fault.NONE, 2,
                    p.GimbalTelemetry(100_000, 0.5, -12, 0.375),
                    p.GimbalTelemetry(-5, -0.25, 2047, -1.0))
    assert p.Telemetry.unpack(t.pack()) == t
    assert len(t.pack()) == p.PAYLOADS[p.MessageType.TELEMETRY]


def test_configuration_round_trip():
    c = p.Configuration(10_000, 50_000, 24.0, 4.805, 5.135, 1.855, 2.0799999237060547)
    back = p.Configuration.unpack(c.pack())
    assert back.period_us == 10_000 and back.inner_upper == pytest.approx(5.135, abs=1e-6)


def test_sequence_arithmetic_wraps():
    assert p.seq_after(0, 0xFFFF) == 1
    assert p.seq_after(5, 3) == 2
    assert p.seq_after(3, 5) == -2


def test_wire_time_per_exchange():
    """docs/protocol.md: 19 + 51 bytes per exchange, 8N1."""
    assert p.wire_bytes(p.MessageType.SETPOINT) == 6 + 16 + 2 + 3
    assert p.wire_bytes(p.MessageType.TELEMETRY) == 6 + 36 + 2 + 3
    assert p.exchange_time(115_200) == pytest.approx((27 + 47) * 10 / 115_200)
    assert p.exchange_time(1_000_000) < 1e-3


def test_random_corruption_never_yields_a_wrong_frame():
    """Flip random bits of a stream of frames: every frame the decoder returns is one that
    was sent (the CRC catches the corruption), seeded."""
    rng = random.Random(1234)
    sent = [p.encode_frame(p.MessageType.SETPOINT, i, i, p.SETPOINT.pack(i * 0.1, -i * 0.1))
            for i in range(300)]
    stream = bytearray(b"".join(sent))
    for _ in range(200):
        i = rng.randrange(len(stream))
        stream[i] ^= 1 << rng.randrange(8)
    originals = {bytes(s) for s in sent}
    for item in p.FrameDecoder().feed(bytes(stream)):
        if isinstance(item, p.Frame):
            assert p.encode_frame(item.type, item.seq, item.ack, item.payload) in originals


def test_the_specification_matches_the_reference_implementation():
    """docs/protocol.md's message table and wire times are those of hardware/protocol.py."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    rows = re.findall(r"^\| 0x([0-9A-F]{2}) \| (\w+) \| (\d+) \|", doc, re.M)
    assert len(rows) == len(p.MessageType)
    for code, name, size in rows:
        assert p.MessageType[name] == int(code, 16)
        assert p.PAYLOADS[p.MessageType[name]] == int(size), name
    rows = re.findall(r"^\| ([\d ]+) \| ([\d.]+) ms \| ([\d.]+) ms \|", doc, re.M)
    assert len(rows) == 2
    for baud, single, double in rows:
        baud = int(baud.replace(" ", ""))
        assert p.exchange_time(baud) * 1e3 == pytest.approx(float(single), abs=0.005)
        assert p.exchange_time(baud, sample=True) * 1e3 == pytest.approx(float(double),
                                                                         abs=0.005)
    example = re.search(r"^wire  ([0-9a-f ]+)$", doc, re.M).group(1)
    wire = p.encode_frame(p.MessageType.SETPOINT, 0x0102, 0x0101, p.SETPOINT.pack(0.5, -0.25))
    assert bytes.fromhex(example) == wire
