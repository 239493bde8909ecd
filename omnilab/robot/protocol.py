"""The serial protocol between the PC and the base's motor controller (an FPGA board).

The link runs at 115200 baud, 8 data bits, no parity, one stop bit (8N1). Two frames cross it,
both starting with a header and ending with a CRC-16/XMODEM (polynomial 0x1021, initial value 0,
no reflection, no final XOR; :func:`binascii.crc_hqx` with 0) of everything before it, sent
big-endian. Because the CRC is appended big-endian, the CRC of a whole valid frame is 0.

Command frame, PC -> controller (15 bytes with the team's defaults)::

    F7 01 | w1 w1 | w2 w2 | w3 w3 | flags | k k k k | crc crc
    header  three wheel commands,     1 byte   kicker and    CRC-16/XMODEM
            signed 16-bit big-endian  flags    ball handling  big-endian
            in PWM counts, -512..512           (zero here)

    flags: 0x80 / 0x40 / 0x20 enable motor 1 / 2 / 3,  0x10 / 0x08 / 0x04 stop motor 1 / 2 / 3

Encoder frame, controller -> PC (16 bytes with the team's defaults)::

    F7 01 | c1 c1 c1 c1 | c2 c2 c2 c2 | c3 c3 c3 c3 | crc crc
    header  encoder counts of the last period per wheel, signed 32-bit big-endian

Header bytes, frame lengths, field widths and the command range changed between robot
generations, so all of them are parameters (:class:`FrameFormat`); the lengths are given
explicitly and checked against the layout, so a format that does not add up is refused.

:class:`FrameParser` finds frames in any byte stream: it searches for the header, waits for a
whole frame, accepts it only when its CRC is right, and otherwise drops one byte and searches
again (so a header that happens to lie inside a corrupted frame's payload is found too). It
counts the bytes it dropped and the candidate frames whose CRC was wrong.
"""

from __future__ import annotations

import binascii
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from omnilab.params import Params, ParamsError, check_count

CRC_BYTES = 2  # CRC-16 at the end of every frame


class ProtocolError(ValueError):
    """A frame that cannot be encoded or decoded; the message says what is wrong."""


def crc16_xmodem(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/XMODEM of ``data`` (poly 0x1021, init 0): the CRC both frames end with."""
    return binascii.crc_hqx(bytes(data), 0)


def _check_bytes(name: str, value: Sequence[int]) -> None:
    if not value or any(isinstance(b, bool) or not isinstance(b, int) or not 0 <= b <= 255 for b in value):
        raise ParamsError(f"{name} must be a non-empty list of byte values 0..255, got {value!r}")


@dataclass(frozen=True)
class FrameFormat(Params):
    """Layout of the command and encoder frames (defaults: the team's robot generation)."""

    command_header: tuple[int, ...] = (0xF7, 0x01)  # bytes, start of a command frame
    encoder_header: tuple[int, ...] = (0xF7, 0x01)  # bytes, start of an encoder frame
    n_wheels: int = 3  # wheel channels in each frame
    command_width: int = 2  # bytes per wheel command (signed, big-endian)
    command_limit: int = 512  # PWM counts, largest |wheel command| the controller accepts
    aux_bytes: int = 4  # bytes for kicker and ball handling after the flags (sent as zero)
    encoder_width: int = 4  # bytes per encoder count (signed, big-endian)
    enable_bits: tuple[int, ...] = (0x80, 0x40, 0x20)  # flag bit that enables motor 1, 2, 3
    stop_bits: tuple[int, ...] = (0x10, 0x08, 0x04)  # flag bit that stops (brakes) motor 1, 2, 3
    command_length: int = 15  # bytes, whole command frame (checked against the layout)
    encoder_length: int = 16  # bytes, whole encoder frame (checked against the layout)

    def __post_init__(self) -> None:
        for name in ("command_header", "encoder_header", "enable_bits", "stop_bits"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        _check_bytes("command_header", self.command_header)
        _check_bytes("encoder_header", self.encoder_header)
        check_count("n_wheels", self.n_wheels, 1)
        check_count("command_width", self.command_width, 1)
        check_count("encoder_width", self.encoder_width, 1)
        check_count("aux_bytes", self.aux_bytes, 0)
        check_count("command_limit", self.command_limit, 1)
        if self.command_limit > 2 ** (8 * self.command_width - 1) - 1:
            raise ParamsError(f"command_limit {self.command_limit} does not fit a signed "
                              f"{self.command_width}-byte field")
        for name in ("enable_bits", "stop_bits"):
            bits = getattr(self, name)
            if len(bits) != self.n_wheels or any(not isinstance(b, int) or b not in (1, 2, 4, 8, 16, 32, 64, 128)
                                                 for b in bits):
                raise ParamsError(f"{name} must be {self.n_wheels} single-bit flag values, got {bits!r}")
        if len(set(self.enable_bits) | set(self.stop_bits)) != 2 * self.n_wheels:
            raise ParamsError(f"enable_bits {self.enable_bits} and stop_bits {self.stop_bits} must all differ")
        want_c = len(self.command_header) + self.n_wheels * self.command_width + 1 + self.aux_bytes + CRC_BYTES
        if self.command_length != want_c:
            raise ParamsError(
                f"command_length {self.command_length} does not match the layout: header "
                f"{len(self.command_header)} + {self.n_wheels} wheels x {self.command_width} + flags 1 + "
                f"aux {self.aux_bytes} + CRC {CRC_BYTES} = {want_c}")
        want_e = len(self.encoder_header) + self.n_wheels * self.encoder_width + CRC_BYTES
        if self.encoder_length != want_e:
            raise ParamsError(
                f"encoder_length {self.encoder_length} does not match the layout: header "
                f"{len(self.encoder_header)} + {self.n_wheels} wheels x {self.encoder_width} + CRC "
                f"{CRC_BYTES} = {want_e}")

    @property
    def encoder_limit(self) -> int:
        """Largest |count| an encoder field holds."""
        return 2 ** (8 * self.encoder_width - 1) - 1


@dataclass(frozen=True, slots=True)
class CommandFrame:
    """A decoded command frame: PWM counts and the per-motor enable and stop flags."""

    pwm: tuple[int, ...]  # PWM counts per controller channel, |pwm| <= command_limit
    enable: tuple[bool, ...]  # motor enabled, per channel
    stop: tuple[bool, ...]  # motor told to stop (brake), per channel
    aux: bytes = b""  # kicker / ball-handling bytes (zeros when empty)

    @property
    def is_stop(self) -> bool:
        """True when this frame makes every motor stand still (stop flag, disabled or zero PWM)."""
        return all(s or not e or p == 0 for p, e, s in zip(self.pwm, self.enable, self.stop))


@dataclass(frozen=True, slots=True)
class EncoderFrame:
    """A decoded encoder frame: counts of the last controller period per channel."""

    counts: tuple[int, ...]  # encoder counts per channel in one controller period


def stop_frame(fmt: FrameFormat) -> CommandFrame:
    """Zero PWM, motors disabled, stop flags set: what every safety path sends."""
    n = fmt.n_wheels
    return CommandFrame((0,) * n, (False,) * n, (True,) * n)


def drive_frame(fmt: FrameFormat, pwm: Sequence[int]) -> CommandFrame:
    """Motors enabled, stop flags clear, these PWM counts."""
    n = fmt.n_wheels
    return CommandFrame(tuple(int(p) for p in pwm), (True,) * n, (False,) * n)


def _signed(value: int, width: int, name: str, limit: int) -> bytes:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f"{name} must be an integer, got {value!r}")
    if abs(value) > limit:
        raise ProtocolError(f"{name} = {value} is outside -{limit}..{limit}")
    return value.to_bytes(width, "big", signed=True)


def _with_crc(body: bytes) -> bytes:
    return body + crc16_xmodem(body).to_bytes(CRC_BYTES, "big")


def encode_command(fmt: FrameFormat, frame: CommandFrame) -> bytes:
    """The bytes of a command frame (header, PWM, flags, aux, CRC)."""
    n = fmt.n_wheels
    if not (len(frame.pwm) == len(frame.enable) == len(frame.stop) == n):
        raise ProtocolError(f"a command frame needs {n} PWM values, enable and stop flags, got "
                            f"{len(frame.pwm)}, {len(frame.enable)}, {len(frame.stop)}")
    aux = frame.aux or bytes(fmt.aux_bytes)
    if len(aux) != fmt.aux_bytes:
        raise ProtocolError(f"aux must be {fmt.aux_bytes} bytes, got {len(aux)}")
    flags = 0
    for i in range(n):
        flags |= fmt.enable_bits[i] if frame.enable[i] else 0
        flags |= fmt.stop_bits[i] if frame.stop[i] else 0
    body = bytes(fmt.command_header) + b"".join(
        _signed(p, fmt.command_width, f"pwm[{i}]", fmt.command_limit) for i, p in enumerate(frame.pwm))
    return _with_crc(body + bytes([flags]) + bytes(aux))


def decode_command(fmt: FrameFormat, data: bytes | bytearray | memoryview) -> CommandFrame:
    """A command frame from exactly ``fmt.command_length`` bytes (header and CRC checked)."""
    data = bytes(data)
    _check_frame(data, fmt.command_header, fmt.command_length, "command")
    h, w, n = len(fmt.command_header), fmt.command_width, fmt.n_wheels
    pwm = tuple(int.from_bytes(data[h + i * w:h + (i + 1) * w], "big", signed=True) for i in range(n))
    bad = [p for p in pwm if abs(p) > fmt.command_limit]
    if bad:
        raise ProtocolError(f"command frame PWM {pwm} outside -{fmt.command_limit}..{fmt.command_limit}")
    flags = data[h + n * w]
    aux = data[h + n * w + 1:h + n * w + 1 + fmt.aux_bytes]
    return CommandFrame(pwm, tuple(bool(flags & b) for b in fmt.enable_bits),
                        tuple(bool(flags & b) for b in fmt.stop_bits), aux)


def encode_encoder(fmt: FrameFormat, frame: EncoderFrame) -> bytes:
    """The bytes of an encoder frame (header, counts, CRC)."""
    if len(frame.counts) != fmt.n_wheels:
        raise ProtocolError(f"an encoder frame needs {fmt.n_wheels} counts, got {len(frame.counts)}")
    body = bytes(fmt.encoder_header) + b"".join(
        _signed(c, fmt.encoder_width, f"counts[{i}]", fmt.encoder_limit) for i, c in enumerate(frame.counts))
    return _with_crc(body)


def decode_encoder(fmt: FrameFormat, data: bytes | bytearray | memoryview) -> EncoderFrame:
    """An encoder frame from exactly ``fmt.encoder_length`` bytes (header and CRC checked)."""
    data = bytes(data)
    _check_frame(data, fmt.encoder_header, fmt.encoder_length, "encoder")
    h, w = len(fmt.encoder_header), fmt.encoder_width
    return EncoderFrame(tuple(int.from_bytes(data[h + i * w:h + (i + 1) * w], "big", signed=True)
                              for i in range(fmt.n_wheels)))


def _check_frame(data: bytes, header: tuple[int, ...], length: int, kind: str) -> None:
    if len(data) != length:
        raise ProtocolError(f"{kind} frame must be {length} bytes, got {len(data)}")
    if data[:len(header)] != bytes(header):
        raise ProtocolError(f"{kind} frame must start with {bytes(header).hex(' ')}, got "
                            f"{data[:len(header)].hex(' ')}")
    if crc16_xmodem(data) != 0:
        raise ProtocolError(f"{kind} frame CRC wrong: got {data[-CRC_BYTES:].hex(' ')}, want "
                            f"{crc16_xmodem(data[:-CRC_BYTES]):04x}")


F = TypeVar("F")


class FrameParser(Generic[F]):
    """Finds frames of one kind in a byte stream fed in pieces of any size.

    ``header`` and ``length`` say what a frame looks like; ``decode`` turns its bytes into an
    object (it may raise :class:`ProtocolError` for a frame whose CRC is right but whose values
    are not; such a frame is counted in :attr:`bad_frames` and its bytes dropped).

    Counters: :attr:`frames` accepted, :attr:`bad_crc` candidate frames (header found, whole
    length there) whose CRC was wrong, :attr:`bad_frames` frames with a right CRC but impossible
    values, :attr:`dropped_bytes` bytes that were not part of an accepted frame.
    """

    def __init__(self, header: Sequence[int], length: int,
                 decode: Callable[[bytes], F] | None = None, max_buffer: int = 4096) -> None:
        self.header = bytes(header)
        if not self.header or length <= len(self.header) + CRC_BYTES - 1:
            raise ValueError(f"a frame of {length} bytes cannot hold header {self.header.hex(' ')} and a CRC")
        self.length = length
        self.decode = decode or (lambda b: b)  # type: ignore[assignment,return-value]
        self.max_buffer = max(max_buffer, 2 * length)
        self._buf = bytearray()
        self.frames = 0
        self.bad_crc = 0
        self.bad_frames = 0
        self.dropped_bytes = 0

    def _drop(self, n: int) -> None:
        del self._buf[:n]
        self.dropped_bytes += n

    def feed(self, data: bytes | bytearray | memoryview) -> list[F]:
        """Add received bytes; return the frames completed by them, in order."""
        buf = self._buf
        buf += data
        out: list[F] = []
        h = self.header
        while True:
            start = buf.find(h)
            if start < 0:
                # keep the longest tail that could be the start of a header
                keep = 0
                for k in range(min(len(h) - 1, len(buf)), 0, -1):
                    if buf.endswith(h[:k]):
                        keep = k
                        break
                self._drop(len(buf) - keep)
                break
            if start:
                self._drop(start)
            if len(buf) < self.length:
                break
            candidate = bytes(buf[:self.length])
            if crc16_xmodem(candidate) != 0:
                self.bad_crc += 1
                self._drop(1)  # search again from the next byte: a header may lie inside
                continue
            try:
                frame = self.decode(candidate)
            except ProtocolError:
                self.bad_frames += 1
                self._drop(self.length)
                continue
            del buf[:self.length]
            self.frames += 1
            out.append(frame)
        if len(buf) > self.max_buffer:  # cannot happen with a header search; a guard all the same
            self._drop(len(buf) - self.length)
        return out

    @property
    def pending(self) -> int:
        """Bytes held, waiting for the rest of a frame."""
        return len(self._buf)


def command_parser(fmt: FrameFormat) -> FrameParser[CommandFrame]:
    """A parser of command frames (the controller's side)."""
    return FrameParser(fmt.command_header, fmt.command_length, lambda b: decode_command(fmt, b))


def encoder_parser(fmt: FrameFormat) -> FrameParser[EncoderFrame]:
    """A parser of encoder frames (the PC's side)."""
    return FrameParser(fmt.encoder_header, fmt.encoder_length, lambda b: decode_encoder(fmt, b))
