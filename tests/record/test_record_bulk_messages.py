"""The recorder's bulk message writer writes exactly the bytes ``mcap``'s ``add_message`` does."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from studytool.record.viewenc import add_messages


def _writer(buf: io.BytesIO, chunk_size: int) -> tuple[Writer, list[int]]:
    w = Writer(buf, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="test", library="test")
    sid = w.register_schema(name="raw", encoding="jsonschema", data=b"{}")
    return w, [w.register_channel(f"/c{i}", "json", sid) for i in range(3)]


def _messages(channels: list[int], n: int, seed: int) -> list[tuple[int, int, bytes]]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        ch = channels[int(rng.integers(0, len(channels)))]
        out.append(
            (ch, 1_000_000 * k + int(rng.integers(0, 999)), rng.bytes(int(rng.integers(0, 90))))
        )
    return out


@pytest.mark.parametrize("chunk_size", [1 << 30, 600])  # 600: the batches close chunks (fallback)
def test_bulk_messages_are_byte_identical_to_add_message(chunk_size: int) -> None:
    files = []
    for bulk in (False, True):
        buf = io.BytesIO()
        w, channels = _writer(buf, chunk_size)
        for batch in range(4):
            msgs = _messages(channels, 50, seed=batch)
            if bulk:
                add_messages(w, msgs)
            else:
                for ch, ns, data in msgs:
                    w.add_message(ch, ns, data, ns)
            w.add_message(channels[0], 10**9 + batch, b"single", 10**9 + batch)  # mixed in
            if batch == 1:
                w.flush()  # a chunk boundary in between
        w.finish()
        files.append(buf.getvalue())
    assert files[0] == files[1]
    # the installed mcap has what the fast path relies on (so it, not the fallback, ran)
    probe, _ = _writer(io.BytesIO(), chunk_size)
    assert hasattr(probe, "_Writer__statistics") and hasattr(probe, "_Writer__chunk_builder")
    messages = list(make_reader(io.BytesIO(files[1])).iter_messages())
    assert len(messages) == 4 * 51
