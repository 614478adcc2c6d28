"""Foxglove view messages in bulk: the recorder's per-tick poses, transforms and control
samples encoded by numpy in protobuf's wire format, and written as MCAP message records without
a Python object per message (byte for byte what ``protobuf`` and ``mcap``'s ``add_message``
write: ``tests/record/test_record_bulk_messages.py``, ``test_record_roundtrip.py``).
"""

from __future__ import annotations

import io
import struct
from typing import Any

import numpy as np
from mcap.records import MessageIndex
from mcap.writer import Writer

from studytool.record import schema as S

_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
"""An MCAP Message record's header: opcode, record length, channel id, sequence, log time,
publish time (the MCAP specification)."""


def add_messages(writer: Writer, messages: list[tuple[int, int, bytes]]) -> None:
    """``writer.add_message(channel, ns, data, ns)`` for each ``(channel, ns, data)``, in order.

    The recorder writes four Foxglove view messages per view tick; one ``add_message`` call
    costs several microseconds of Python (a record object, six small writes, index
    bookkeeping), a third of a simulated study's recording time. This does the same
    bookkeeping of the ``mcap`` writer (statistics, the open chunk's message index and
    times) and writes each record's bytes in one call: the file is byte for byte the one
    ``add_message`` writes (``tests/record/test_record_bulk_messages.py``). When the
    installed ``mcap`` does not have the internals this relies on (checked, not assumed),
    or the batch could close a chunk, it falls back to ``add_message``.
    """
    stats = getattr(writer, "_Writer__statistics", None)
    cb = getattr(writer, "_Writer__chunk_builder", None)
    limit = getattr(writer, "_Writer__chunk_size", None)
    rw = getattr(cb, "record_writer", None)
    buf = getattr(rw, "_buffer", None)
    size = sum(len(m[2]) + 31 for m in messages)
    if (
        stats is None
        or cb is None
        or not isinstance(limit, int)
        or not isinstance(buf, io.BytesIO)
        or not isinstance(getattr(cb, "message_indices", None), dict)
        or buf.tell() + size > limit
    ):
        for ch, ns, data in messages:
            writer.add_message(ch, ns, data, ns)
        return
    pack = _MESSAGE_HEADER.pack
    indices = cb.message_indices
    counts = stats.channel_message_counts
    for ch, ns, data in messages:
        # Writer.add_message: file statistics
        if stats.message_count == 0:
            stats.message_start_time = ns
        else:
            stats.message_start_time = min(ns, stats.message_start_time)
        stats.message_end_time = max(ns, stats.message_end_time)
        counts[ch] += 1
        stats.message_count += 1
        # ChunkBuilder.add_message: the chunk's times and message index, then the record
        if cb.num_messages == 0:
            cb.message_start_time = ns
        else:
            cb.message_start_time = min(cb.message_start_time, ns)
        cb.message_end_time = max(cb.message_end_time, ns)
        if not indices.get(ch):
            indices[ch] = MessageIndex(channel_id=ch, records=[])
        indices[ch].records.append((ns, buf.tell()))
        cb.num_messages += 1
        buf.write(pack(0x05, 22 + len(data), ch, 0, ns, ns))
        buf.write(data)


def _control_dtype() -> np.dtype[Any]:
    """Fixed-size wire layout of ``studytool.ControlSample`` with every field present.

    Protobuf encoding (proto3, explicit values): a double field n is the tag byte
    ``(n << 3) | 1`` and 8 little-endian bytes; a bool is ``(n << 3) | 0`` and one varint byte
    (0/1); a message field is ``(n << 3) | 2``, a one-byte length and the message. Vector6 is
    six doubles (6 x 9 = 54 bytes). Built vectorised for a whole batch at flush time.
    """
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    pos = 0

    def put(name: str, fmt: str, size: int) -> None:
        nonlocal pos
        names.append(name)
        formats.append(fmt)
        offsets.append(pos)
        pos += size

    put("tag_t", "u1", 1)
    put("t_s", "<f8", 8)
    for ch in S.VEC6_CHANNELS:
        put(f"tag_{ch}", "u1", 1)
        put(f"len_{ch}", "u1", 1)
        for j in range(6):
            put(f"tag_{ch}_{j}", "u1", 1)
            put(f"{ch}_{j}", "<f8", 8)
    put("tag_contact", "u1", 1)
    put("in_contact", "u1", 1)
    for name in ("distance", "force", "progress"):
        put(f"tag_{name}", "u1", 1)
        put(name, "<f8", 8)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})


CONTROL_DTYPE = _control_dtype()


def encode_control_samples(rows: np.ndarray, in_contact: np.ndarray) -> bytes:
    """Serialized ``studytool.ControlSample`` messages, one per row of ``rows`` (sample rows
    in ``FLOAT_COLUMNS`` order), concatenated; each is ``CONTROL_DTYPE.itemsize`` bytes."""
    out = np.zeros(len(rows), dtype=CONTROL_DTYPE)
    out["tag_t"] = (1 << 3) | 1
    out["t_s"] = rows[:, 0]
    for k, ch in enumerate(S.VEC6_CHANNELS):
        out[f"tag_{ch}"] = ((2 + k) << 3) | 2
        out[f"len_{ch}"] = 54
        for j in range(6):
            out[f"tag_{ch}_{j}"] = ((1 + j) << 3) | 1
            out[f"{ch}_{j}"] = rows[:, 15 + 6 * k + j]
    out["tag_contact"] = 7 << 3
    out["in_contact"] = in_contact != 0
    for n, (name, col) in enumerate((("distance", 45), ("force", 46), ("progress", 47))):
        out[f"tag_{name}"] = ((8 + n) << 3) | 1
        out[name] = rows[:, col]
    return out.tobytes()


def varint(value: int) -> bytes:
    """Protobuf base-128 varint of a non-negative integer."""
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def string_field(number: int, text: str) -> bytes:
    raw = text.encode()
    return bytes([(number << 3) | 2]) + varint(len(raw)) + raw


def timestamp_field(number: int, ns: int) -> bytes:
    """A ``google.protobuf.Timestamp`` field (seconds = 1, nanos = 2; zeros omitted)."""
    sec, nanos = divmod(ns, 1_000_000_000)
    body = (b"\x08" + varint(sec) if sec else b"") + (b"\x10" + varint(nanos) if nanos else b"")
    return bytes([(number << 3) | 2]) + varint(len(body)) + body


def _pose_dtype() -> np.dtype[Any]:
    """Wire layout of a ``foxglove.Vector3`` field then a ``foxglove.Quaternion`` field (as in
    ``foxglove.Pose`` position/orientation or ``FrameTransform`` translation/rotation): tag,
    length, then the doubles with their tags (3 x 9 = 27 and 4 x 9 = 36 bytes)."""
    names = ["tag_p", "len_p"]
    formats: list[str] = ["u1", "u1"]
    for j in range(3):
        names += [f"tp{j}", f"p{j}"]
        formats += ["u1", "<f8"]
    names += ["tag_q", "len_q"]
    formats += ["u1", "u1"]
    for j in range(4):
        names += [f"tq{j}", f"q{j}"]
        formats += ["u1", "<f8"]
    sizes = {"u1": 1, "<f8": 8}
    offsets = []
    pos = 0
    for f in formats:
        offsets.append(pos)
        pos += sizes[f]
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})


POSE_DTYPE = _pose_dtype()
POSE_SIZE = POSE_DTYPE.itemsize  # 67 bytes


def encode_pose_blocks(poses: np.ndarray, *, outer: tuple[int, int]) -> np.ndarray:
    """(N, 7) ``x, y, z, qx, qy, qz, qw`` -> N wire blocks (structured array, 67 bytes each)
    of a Vector3 field with tag ``outer[0]`` and a Quaternion field with tag ``outer[1]``."""
    out = np.zeros(len(poses), dtype=POSE_DTYPE)
    out["tag_p"], out["len_p"] = outer[0], 27
    out["tag_q"], out["len_q"] = outer[1], 36
    for j in range(3):
        out[f"tp{j}"] = ((j + 1) << 3) | 1
        out[f"p{j}"] = poses[:, j]
    for j in range(4):
        out[f"tq{j}"] = ((j + 1) << 3) | 1
        out[f"q{j}"] = poses[:, 3 + j]
    return out
