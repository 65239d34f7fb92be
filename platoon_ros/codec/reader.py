"""The bounded XCDR1 reader every total decoder of :mod:`platoon_ros.codec` is built on.

Alignment counts from after the 4-byte encapsulation header. Every read checks the buffer's
end first, strings are checked against a per-field limit before they are sliced, and text
is strict UTF-8 without NULs: whatever the bytes, a read returns or raises :class:`Malformed`.
"""

from __future__ import annotations

import struct

import numpy as np

from platoon_ros.errors import InputError

NS = 1_000_000_000
CDR_LE = b"\x00\x01"
MAX_FRAME_ID = 64  # bytes of a header.frame_id (ours are "" or "more")

_I32_U32_U32 = struct.Struct("<iII")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_F64 = struct.Struct("<d")


class Malformed(InputError):
    """Bytes that are not the message a decoder reads; ``str`` is one short line."""


class Reader:
    """A cursor over one message's CDR bytes (little endian only: every ROS 2 middleware we
    talk to writes it). ``what`` starts every error line."""

    __slots__ = ("data", "off", "what")

    def __init__(self, data, max_bytes: int, what: str):
        self.what = what
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise Malformed(f"{what}: {type(data).__name__}, not bytes")
        if len(data) > max_bytes:
            raise Malformed(f"{what}: {len(data)} bytes, over the limit of {max_bytes}")
        if len(data) < 8 or data[:2] != CDR_LE:
            raise Malformed(f"{what}: not little-endian CDR ({len(data)} bytes)")
        self.data, self.off = bytes(data), 4

    def _take(self, fmt: struct.Struct, align: int):
        self.off += -(self.off - 4) % align
        if self.off + fmt.size > len(self.data):
            raise Malformed(f"{self.what}: truncated at byte {self.off}")
        (value,) = fmt.unpack_from(self.data, self.off)
        self.off += fmt.size
        return value

    def u8(self) -> int:
        if self.off >= len(self.data):
            raise Malformed(f"{self.what}: truncated at byte {self.off}")
        self.off += 1
        return self.data[self.off - 1]

    def u32(self) -> int:
        return self._take(_U32, 4)

    def u64(self) -> int:
        return self._take(_U64, 8)

    def f64(self) -> float:
        return self._take(_F64, 8)

    def string(self, max_len: int, field: str) -> str:
        """A string of at most ``max_len`` UTF-8 bytes (its NUL not counted)."""
        n = self.u32()
        if not 1 <= n <= max_len + 1:
            raise Malformed(f"{self.what}: {field} of {n} bytes (at most {max_len})")
        end = self.off + n
        if end > len(self.data) or self.data[end - 1] != 0:
            raise Malformed(f"{self.what}: {field} runs past the message or lacks its NUL")
        raw = self.data[self.off : end - 1]
        self.off = end
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise Malformed(f"{self.what}: {field} is not UTF-8") from None
        if "\x00" in text:
            raise Malformed(f"{self.what}: {field} holds a NUL")
        return text

    def f64_array(self, field: str, max_count: int):
        """A float64[] as a read-only numpy view of the buffer (no copy)."""
        n = self.u32()
        if n > max_count:
            raise Malformed(f"{self.what}: {field} of {n} elements (at most {max_count})")
        if n:
            self.off += -(self.off - 4) % 8
        if self.off + 8 * n > len(self.data):
            raise Malformed(f"{self.what}: {field} of {n} elements runs past the message")
        out = np.frombuffer(self.data, dtype="<f8", count=n, offset=self.off)
        self.off += 8 * n
        return out

    def u32_array(self, field: str, max_count: int):
        n = self.u32()
        if n > max_count:
            raise Malformed(f"{self.what}: {field} of {n} elements (at most {max_count})")
        if self.off + 4 * n > len(self.data):
            raise Malformed(f"{self.what}: {field} of {n} elements runs past the message")
        out = np.frombuffer(self.data, dtype="<u4", count=n, offset=self.off)
        self.off += 4 * n
        return out

    def header(self) -> tuple[int, str]:
        """(stamp_ns, frame_id) of a std_msgs/Header."""
        sec, nsec, _ = _I32_U32_U32.unpack_from(self.data, 4) if len(self.data) >= 16 else (0, 0, 0)
        self.off = 12
        frame_id = self.string(MAX_FRAME_ID, "header.frame_id")
        if not 0 <= nsec < NS:
            raise Malformed(f"{self.what}: header.stamp.nanosec = {nsec}")
        return sec * NS + nsec, frame_id

    def end(self) -> None:
        if len(self.data) - self.off > 7:  # the writer may pad to a multiple of 4 or 8
            raise Malformed(f"{self.what}: {len(self.data) - self.off} bytes after the message")
