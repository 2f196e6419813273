"""Vectorised byte encoding: T protobuf messages or MCAP records built at once from numpy arrays.

Recording writes a whole episode at its end, so every message of one kind is encoded in one pass: a `ByteRows`
is a sequence of column blocks, each a (T, w) uint8 matrix plus a mask of the bytes each row uses (rows may differ
in length where a varint does). Joining the blocks and keeping the masked bytes row by row gives the T messages
back to back, with no per-message Python work.
"""

from __future__ import annotations

import struct

import numpy as np

# Protobuf wire types.
VARINT, FIXED64, LEN, FIXED32 = 0, 1, 2, 5
_SHIFTS = np.arange(10, dtype=np.uint64) * np.uint64(7)  # a uint64 varint has at most 10 bytes


class ByteRows:
    """T byte strings built block by block; `tobytes()` is their concatenation, `lengths()` their sizes."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._blocks: list[np.ndarray] = []  # (w,) constant on every row, or (T, w)
        self._masks: list[np.ndarray | None] = []  # None: every byte of the block is used
        self._width = 0
        self._length: np.ndarray | int = 0  # bytes used per row so far

    def _append(self, block: np.ndarray, mask: np.ndarray | None, used: np.ndarray | int) -> ByteRows:
        self._blocks.append(block)
        self._masks.append(mask)
        self._width += block.shape[-1]
        self._length = self._length + used
        return self

    def raw(self, data: bytes) -> ByteRows:
        """The same bytes on every row."""
        return self._append(np.frombuffer(data, np.uint8), None, len(data)) if data else self

    def fixed(self, values: np.ndarray, dtype: str) -> ByteRows:
        """Little-endian fixed-width values, (T,) or (T, k), e.g. dtype '<f8', '<u4', '<u8'."""
        arr = np.ascontiguousarray(np.asarray(values).reshape(self.n, -1), dtype=dtype)
        return self.block(arr.view(np.uint8).reshape(self.n, -1))

    def varint(self, values: np.ndarray) -> ByteRows:
        """Protobuf base-128 varints of non-negative integers (T,), shortest form."""
        v = np.asarray(values).astype(np.uint64).reshape(self.n)
        top = int(v.max()) if self.n else 0
        shifts = _SHIFTS[: max(1, (top.bit_length() + 6) // 7)]
        groups = v[:, None] >> shifts
        used = groups != 0
        used[:, 0] = True
        more = np.zeros_like(used)
        more[:, :-1] = used[:, 1:]
        block = ((groups & np.uint64(0x7F)) | (more.astype(np.uint64) << np.uint64(7))).astype(np.uint8)
        if used.all():
            return self._append(block, None, len(shifts))
        return self._append(block, used, used.sum(axis=1))

    def block(self, matrix: np.ndarray) -> ByteRows:
        """A (T, w) uint8 matrix whose bytes every row uses in full (e.g. `FixedFields.encode`)."""
        return self._append(matrix, None, matrix.shape[1])

    def extend(self, other: ByteRows) -> ByteRows:
        """Append another ByteRows of the same length row by row."""
        assert other.n == self.n
        for block, mask in zip(other._blocks, other._masks):
            self._blocks.append(block)
            self._masks.append(mask)
        self._width += other._width
        self._length = self._length + other._length
        return self

    def lengths(self) -> np.ndarray:
        """Bytes used by each row, (T,) int64."""
        return np.broadcast_to(np.asarray(self._length, dtype=np.int64), (self.n,))

    def tobytes(self) -> bytes:
        """All rows, back to back."""
        if self.n == 0 or self._width == 0:
            return b""
        matrix = np.empty((self.n, self._width), np.uint8)
        mask = None if all(m is None for m in self._masks) else np.ones((self.n, self._width), bool)
        col = 0
        for block, block_mask in zip(self._blocks, self._masks):
            width = block.shape[-1]
            matrix[:, col : col + width] = block
            if block_mask is not None:
                mask[:, col : col + width] = block_mask
            col += width
        return matrix.tobytes() if mask is None else matrix[mask].tobytes()

    def rows(self) -> list[bytes]:
        """Each row as its own bytes (for tests and small batches)."""
        data, ends = self.tobytes(), np.cumsum(self.lengths())
        return [data[a:b] for a, b in zip(np.concatenate([[0], ends[:-1]]), ends)]


class FixedFields:
    """Protobuf fields of fixed width (keys, fixed32, doubles, bools, fixed-size sub-messages) laid out once as a
    packed numpy dtype, so T messages are filled with a few array assignments and decoded with `np.frombuffer`."""

    def __init__(self) -> None:
        self._names: list[str] = []
        self._formats: list[np.dtype] = []
        self._offsets: list[int] = []
        self.keys: dict[str, bytes] = {}  # constant byte runs (field keys, lengths, fixed strings) by dtype name
        self.size = 0
        self._template: np.ndarray | None = None  # one message with every key set, built on first use

    def _add(self, name: str, dtype: np.dtype) -> None:
        self._template = None
        self._names.append(name)
        self._formats.append(dtype)
        self._offsets.append(self.size)
        self.size += dtype.itemsize

    def const(self, data: bytes) -> FixedFields:
        name = f"key{len(self.keys)}"
        self.keys[name] = data
        self._add(name, np.dtype((np.uint8, (len(data),))))
        return self

    def doubles(self, number: int, name: str, count: int = 1) -> FixedFields:
        """A double (count 1) or a packed repeated double field of exactly `count` values."""
        if count == 1:
            self.const(tag(number, FIXED64))._add(name, np.dtype("<f8"))
        else:
            self.const(tag(number, LEN) + varint_bytes(8 * count))._add(name, np.dtype(("<f8", (count,))))
        return self

    def fixed32(self, number: int, name: str) -> FixedFields:
        self.const(tag(number, FIXED32))._add(name, np.dtype("<u4"))
        return self

    def boolean(self, number: int, name: str) -> FixedFields:
        """A bool written explicitly as one varint byte (0 or 1)."""
        self.const(tag(number, VARINT))._add(name, np.dtype("u1"))
        return self

    def string(self, number: int, text: str) -> FixedFields:
        data = text.encode()
        return self.const(tag(number, LEN) + varint_bytes(len(data)) + data)

    def message(self, number: int, sub: FixedFields, prefix: str) -> FixedFields:
        """An embedded fixed-size message; its value fields are named `prefix + name`."""
        self.const(tag(number, LEN) + varint_bytes(sub.size))
        start = self.size
        for name, fmt, off in zip(sub._names, sub._formats, sub._offsets):
            if name in sub.keys:
                self.keys[f"key{len(self.keys)}"] = sub.keys[name]
                name = f"key{len(self.keys) - 1}"
            else:
                name = prefix + name
            self._names.append(name)
            self._formats.append(fmt)
            self._offsets.append(start + off)
        self.size += sub.size
        self._template = None
        return self

    @property
    def dtype(self) -> np.dtype:
        return np.dtype({"names": self._names, "formats": self._formats, "offsets": self._offsets, "itemsize": self.size})

    def encode(self, n: int, values: dict[str, np.ndarray | float]) -> np.ndarray:
        """(n, size) uint8: n messages with the given value fields (every value field must be given)."""
        missing = set(self._names) - set(self.keys) - set(values)
        if missing:
            raise ValueError(f"no values given for {sorted(missing)}")
        if self._template is None:
            self._template = np.zeros(1, self.dtype)
            for name, data in self.keys.items():
                self._template[name] = np.frombuffer(data, np.uint8)
        out = np.repeat(self._template, n)
        for name, value in values.items():
            out[name] = value
        return out.view(np.uint8).reshape(n, self.size)

    def decode(self, data: bytes) -> np.ndarray:
        """Structured array of back-to-back messages; ValueError if the bytes do not follow this layout."""
        if len(data) % self.size:
            raise ValueError(f"{len(data)} bytes is not a whole number of {self.size}-byte messages")
        out = np.frombuffer(data, self.dtype)
        for name, key in self.keys.items():
            if not (out[name] == np.frombuffer(key, np.uint8)).all():
                raise ValueError("a field key or length differs from the expected layout")
        return out


def tag(field: int, wire_type: int) -> bytes:
    """A protobuf field key."""
    return varint_bytes(field << 3 | wire_type)


def varint_bytes(value: int) -> bytes:
    """One protobuf varint."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def pb_doubles(rows: ByteRows, field: int, values: np.ndarray) -> ByteRows:
    """A packed repeated double field with k values per row, or a single double field when values is (T,)."""
    values = np.asarray(values)
    if values.ndim == 1:
        return rows.raw(tag(field, FIXED64)).fixed(values, "<f8")
    return rows.raw(tag(field, LEN) + varint_bytes(8 * values.shape[1])).fixed(values, "<f8")


def pb_string(rows: ByteRows, field: int, text: str) -> ByteRows:
    """The same string field on every row."""
    data = text.encode()
    return rows.raw(tag(field, LEN) + varint_bytes(len(data)) + data)


def pb_message(rows: ByteRows, field: int, sub: ByteRows) -> ByteRows:
    """An embedded message field: key, length, then the sub-message's bytes."""
    if isinstance(sub._length, int):  # every row the same length: a constant key and length
        return rows.raw(tag(field, LEN) + varint_bytes(sub._length)).extend(sub)
    return rows.raw(tag(field, LEN)).varint(sub.lengths()).extend(sub)


def pb_timestamp(ns: np.ndarray) -> ByteRows:
    """google.protobuf.Timestamp (seconds, nanos) of integer nanoseconds (T,)."""
    ns = np.asarray(ns, dtype=np.int64)
    rows = ByteRows(len(ns))
    rows.raw(tag(1, VARINT)).varint(ns // 1_000_000_000)
    return rows.raw(tag(2, VARINT)).varint(ns % 1_000_000_000)


# MCAP opcodes used by the writer (the records' byte layouts follow the MCAP specification).
OP_MESSAGE = 0x05
OP_MESSAGE_INDEX = 0x07
_MESSAGE_HEAD = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time


_MESSAGE_RECORD_HEAD = np.dtype(
    [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"), ("log", "<u8"), ("publish", "<u8")]
)


def mcap_message_records(
    channel_id: int, sequence: np.ndarray, log_time: np.ndarray, publish_time: np.ndarray, data: ByteRows
) -> ByteRows:
    """MCAP Message records (opcode, length, channel, sequence, log/publish time, data) for T messages."""
    head = np.empty(data.n, _MESSAGE_RECORD_HEAD)
    head["opcode"], head["length"], head["channel"] = OP_MESSAGE, _MESSAGE_HEAD + data.lengths(), channel_id
    head["sequence"], head["log"], head["publish"] = sequence, log_time, publish_time
    return ByteRows(data.n).block(head.view(np.uint8).reshape(data.n, -1)).extend(data)


def mcap_message_index(channel_id: int, log_time: np.ndarray, offsets: np.ndarray) -> bytes:
    """One MCAP MessageIndex record: (log time, offset in the uncompressed chunk) per message."""
    pairs = np.stack([np.asarray(log_time, np.uint64), np.asarray(offsets, np.uint64)], axis=1).astype("<u8")
    body = struct.pack("<HI", channel_id, pairs.nbytes) + pairs.tobytes()
    return struct.pack("<BQ", OP_MESSAGE_INDEX, len(body)) + body
