"""The serial frames against bytes worked out by hand, and the stream parser's properties."""

import binascii

import pytest
from hypothesis import given
from hypothesis import strategies as st

from omnilab.params import ParamsError
from omnilab.robot.protocol import (
    CommandFrame,
    EncoderFrame,
    FrameFormat,
    ProtocolError,
    command_parser,
    crc16_xmodem,
    decode_command,
    decode_encoder,
    drive_frame,
    encode_command,
    encode_encoder,
    encoder_parser,
    stop_frame,
)

FMT = FrameFormat()


def with_crc(body: bytes) -> bytes:
    return body + binascii.crc_hqx(body, 0).to_bytes(2, "big")


def test_crc_is_xmodem() -> None:
    # the catalogued check value of CRC-16/XMODEM over the ASCII digits 1..9
    assert crc16_xmodem(b"123456789") == 0x31C3


def test_command_frame_by_hand() -> None:
    # PWM +100, -100, +512 on motors 1..3, all enabled (0x80|0x40|0x20 = 0xE0), no stop bits
    body = bytes([0xF7, 0x01, 0x00, 0x64, 0xFF, 0x9C, 0x02, 0x00, 0xE0, 0, 0, 0, 0])
    want = with_crc(body)
    assert len(want) == 15
    got = encode_command(FMT, drive_frame(FMT, (100, -100, 512)))
    assert got == want
    frame = decode_command(FMT, want)
    assert frame.pwm == (100, -100, 512) and frame.enable == (True,) * 3 and frame.stop == (False,) * 3
    assert not frame.is_stop


def test_stop_frame_by_hand() -> None:
    # zero PWM, motors disabled, stop bits 0x10|0x08|0x04 = 0x1C
    want = with_crc(bytes([0xF7, 0x01, 0, 0, 0, 0, 0, 0, 0x1C, 0, 0, 0, 0]))
    assert encode_command(FMT, stop_frame(FMT)) == want
    assert decode_command(FMT, want).is_stop


def test_encoder_frame_by_hand() -> None:
    # counts +1000, -1, +70000 (0x00011170)
    body = bytes([0xF7, 0x01, 0, 0, 0x03, 0xE8, 0xFF, 0xFF, 0xFF, 0xFF, 0x00, 0x01, 0x11, 0x70])
    want = with_crc(body)
    assert len(want) == 16
    assert encode_encoder(FMT, EncoderFrame((1000, -1, 70000))) == want
    assert decode_encoder(FMT, want).counts == (1000, -1, 70000)
    assert crc16_xmodem(want) == 0  # a whole valid frame has CRC 0


def test_out_of_range_is_refused() -> None:
    with pytest.raises(ProtocolError, match="outside -512..512"):
        encode_command(FMT, drive_frame(FMT, (513, 0, 0)))
    # a frame with a right CRC but PWM 600 is refused on decoding too
    bad = with_crc(bytes([0xF7, 0x01, 0x02, 0x58, 0, 0, 0, 0, 0xE0, 0, 0, 0, 0]))
    with pytest.raises(ProtocolError, match="outside"):
        decode_command(FMT, bad)
    frame = bytearray(encode_command(FMT, stop_frame(FMT)))
    frame[3] ^= 1
    with pytest.raises(ProtocolError, match="CRC wrong"):
        decode_command(FMT, bytes(frame))


def test_format_is_checked() -> None:
    with pytest.raises(ParamsError, match="command_length 15 does not match"):
        FrameFormat(command_header=(0xAA,))
    other = FrameFormat(command_header=(0xAA,), encoder_header=(0x55, 0xAA), command_length=14,
                        encoder_width=2, encoder_length=10)
    raw = encode_encoder(other, EncoderFrame((-5, 6, 7)))
    assert raw == with_crc(bytes([0x55, 0xAA, 0xFF, 0xFB, 0, 6, 0, 7]))
    assert encode_command(other, stop_frame(other))[0] == 0xAA


def test_parser_garbage_split_reads_and_bad_crc() -> None:
    good = encode_encoder(FMT, EncoderFrame((1, 2, 3)))
    bad = bytearray(good)
    bad[5] ^= 0x40  # corrupt one payload byte
    stream = b"\x00\xf7\x13" + bytes(bad) + good + b"\xf7"
    p = encoder_parser(FMT)
    out = []
    for i in range(len(stream)):  # one byte at a time
        out += p.feed(stream[i:i + 1])
    assert [f.counts for f in out] == [(1, 2, 3)]
    assert p.bad_crc >= 1
    # dropped: 3 garbage bytes + the 16 bytes of the bad frame; the trailing F7 waits
    assert p.dropped_bytes == 3 + 16 and p.pending == 1


def test_parser_header_inside_payload() -> None:
    # a truncated frame whose payload holds F7 01: the real frame starts inside it
    good = encode_encoder(FMT, EncoderFrame((0x0000F701, -2, 3)))
    assert b"\xf7\x01" in good[2:]
    stream = good[:6] + good
    p = encoder_parser(FMT)
    assert [f.counts for f in p.feed(stream)] == [(0x0000F701, -2, 3)]
    assert p.dropped_bytes == 6


def test_parser_counts_bad_values_with_good_crc() -> None:
    bad = with_crc(bytes([0xF7, 0x01, 0x02, 0x58, 0, 0, 0, 0, 0xE0, 0, 0, 0, 0]))
    good = encode_command(FMT, stop_frame(FMT))
    p = command_parser(FMT)
    assert p.feed(bad + good) == [decode_command(FMT, good)]
    assert p.bad_frames == 1 and p.dropped_bytes == 15


pwm = st.integers(-512, 512)
flags = st.lists(st.booleans(), min_size=3, max_size=3).map(tuple)


@given(st.tuples(pwm, pwm, pwm), flags, flags, st.binary(min_size=4, max_size=4))
def test_every_command_frame_decodes(p, enable, stop, aux) -> None:
    frame = CommandFrame(p, enable, stop, aux)
    raw = encode_command(FMT, frame)
    assert len(raw) == FMT.command_length and crc16_xmodem(raw) == 0
    assert decode_command(FMT, raw) == frame
    assert command_parser(FMT).feed(raw) == [frame]


counts = st.integers(-(2 ** 31) + 1, 2 ** 31 - 1)


@given(st.lists(st.tuples(counts, counts, counts), max_size=5), st.data())
def test_every_encoder_frame_decodes_from_any_split(frames, data) -> None:
    stream = b"".join(encode_encoder(FMT, EncoderFrame(c)) for c in frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    p = encoder_parser(FMT)
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)]):
        out += p.feed(stream[a:b])
    assert [f.counts for f in out] == list(frames)
    assert p.dropped_bytes == 0 and p.bad_crc == 0


@given(st.lists(st.binary(max_size=40), max_size=20))
def test_no_byte_stream_crashes_the_parser(chunks) -> None:
    p = encoder_parser(FMT)
    raw = capture_frames(p)
    for c in chunks:
        for f in p.feed(c):
            assert isinstance(f, EncoderFrame)
    fed = sum(len(c) for c in chunks)
    # every byte is accounted for: accepted frames, dropped, or pending
    assert p.frames * FMT.encoder_length + p.dropped_bytes + p.pending == fed
    assert all(crc16_xmodem(b) == 0 for b in raw)


@given(st.lists(st.tuples(counts, counts, counts), min_size=1, max_size=4),
       st.lists(st.tuples(st.integers(0, 200), st.integers(0, 255)), max_size=8))
def test_corrupted_stream_yields_only_right_crc(frames, flips) -> None:
    stream = bytearray(b"".join(encode_encoder(FMT, EncoderFrame(c)) for c in frames))
    for pos, val in flips:
        stream[pos % len(stream)] = val
    p = encoder_parser(FMT)
    raw = capture_frames(p)
    p.feed(bytes(stream))
    assert all(crc16_xmodem(b) == 0 and b[:2] == b"\xf7\x01" for b in raw)
    if not flips:
        assert p.frames == len(frames)


def capture_frames(p):
    """Wrap ``p.decode`` to keep the raw bytes of every accepted frame."""
    seen = []
    inner = p.decode

    def decode(b):
        seen.append(b)
        return inner(b)

    p.decode = decode
    return seen
