"""MCAP written in bulk: every message record of a chunk assembled by numpy, not one Python call per message.

``mcap.writer.Writer.add_message`` and ``json.dumps`` run once per message in Python; a synthetic test
has two drives publishing one message per sample at 1 kHz, 384 000 messages in the default campaign.
Written in bulk, the default campaign's synthesis took 7.3 s instead of 8.0-9.2 s; with long items merged
by runs (:func:`interleave`) and the DAQ's blocks written by orjson (``pipeline.io.rawlog``), 6.7 s.

:func:`write_bulk` writes the same file, byte for byte (``tests/test_mcap_bulk.py`` holds it to the
library's writer): magic, header, the schemas and channels at the head of the first chunk, zstd chunks cut where the
library cuts them (after the record that takes the chunk past ``chunk_size``), a message index per channel
after each chunk, and the summary (schemas, channels, statistics, chunk indexes, summary offsets, footer with
its CRC).  The records other than messages and message indexes are the library's own record classes.

Underneath, :class:`Pieces` are byte strings one after another in one buffer, and :func:`interleave` merges
lists of them, short items by labelling every output byte with its source, long ones by joining runs of
slices (:func:`concat` joins them item by item): it builds the message records, merges the channels in
log-time order and writes the per-sample JSON alike.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np
import orjson
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Schema,
    Statistics,
    SummaryOffset,
)

from pipeline.io.formats import MCAP_MAGIC

#: The library writer's default chunk size [bytes of uncompressed records].
CHUNK_SIZE = 1024 * 1024
#: A message record's fixed part: opcode, record length, channel id, sequence, log time, publish time (the
#: record length counts what follows its own field: the rest of this head, 22 bytes, and the payload).
MESSAGE_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                          ("log_time", "<u8"), ("publish_time", "<u8")])


@dataclass(frozen=True)
class Pieces:
    """Byte pieces, one per item, one after another in ``buffer``: item ``i`` is ``length[i]`` bytes."""

    buffer: np.ndarray          # uint8
    length: np.ndarray          # int64, one per item

    @property
    def start(self) -> np.ndarray:
        """Where each item starts in ``buffer``."""
        return _starts(self.length)

    @staticmethod
    def constant(text: bytes, n: int) -> Pieces:
        """The same ``text`` for each of ``n`` items."""
        return Pieces(np.tile(np.frombuffer(text, np.uint8), n), np.full(n, len(text), np.int64))

    @staticmethod
    def of_strings(strings: np.ndarray) -> Pieces:
        """A fixed-width bytes array (``dtype "S..."``, no NUL inside an item) as pieces, padding dropped."""
        n, width = strings.size, strings.dtype.itemsize
        matrix = np.ascontiguousarray(strings).view(np.uint8).reshape(n, width)
        keep = matrix != 0
        return Pieces(matrix[keep], keep.sum(axis=1, dtype=np.int64))

    @staticmethod
    def of_records(records: np.ndarray) -> Pieces:
        """A structured array's items, each its packed bytes."""
        return Pieces(np.ascontiguousarray(records).view(np.uint8).ravel(),
                      np.full(records.size, records.dtype.itemsize, np.int64))

    @staticmethod
    def of_numbers(values: np.ndarray) -> Pieces:
        """Numbers as ``json.dumps`` writes them.

        Booleans as ``true``/``false``, integers in decimal, floats as Python's ``repr`` (the shortest text
        that reads back the same double, which numpy writes alike), non-finite ones as ``NaN``, ``Infinity``,
        ``-Infinity``.
        """
        values = np.asarray(values)
        if values.dtype == np.bool_:
            return Pieces.of_strings(np.where(values, b"true", b"false"))
        if not np.issubdtype(values.dtype, np.floating):
            return Pieces.of_strings(values.astype(np.int64).astype("S"))
        text = values.astype(np.float64).astype("S")
        if not np.isfinite(values).all():
            text = text.astype(f"S{max(text.dtype.itemsize, 9)}")
            for numpy_text, json_text in ((b"nan", b"NaN"), (b"inf", b"Infinity"), (b"-inf", b"-Infinity")):
                text[text == numpy_text] = json_text
        return Pieces.of_strings(text)

    @staticmethod
    def of_finite_numbers(values: np.ndarray) -> Pieces:
        """Finite numbers as orjson writes them, a fast :meth:`of_numbers` in another spelling.

        Integers in decimal, doubles as the shortest text that reads back the same double, spelt as orjson
        spells it (``0.00001`` where ``json.dumps`` writes ``1e-05``).
        """
        raw = np.frombuffer(orjson.dumps(np.ascontiguousarray(values), option=orjson.OPT_SERIALIZE_NUMPY), np.uint8)
        raw = raw[1:-1]                                              # the array's brackets
        comma = raw == ord(",")
        length = np.diff(np.concatenate([[-1], np.flatnonzero(comma), [raw.size]])) - 1
        return Pieces(raw[~comma], length if values.size else np.zeros(0, np.int64))

    @staticmethod
    def of_list(items: Sequence[bytes]) -> Pieces:
        """A list of byte strings as pieces."""
        return Pieces(np.frombuffer(b"".join(items), np.uint8), np.fromiter(map(len, items), np.int64, len(items)))

    def take(self, order: np.ndarray) -> Pieces:
        """The items in ``order``: one gather of every byte."""
        return Pieces.gather(self.buffer, self.start[order], self.length[order])

    @staticmethod
    def gather(buffer: np.ndarray, start: np.ndarray, length: np.ndarray) -> Pieces:
        """The pieces ``buffer[start[i]:start[i] + length[i]]``, wherever they lie: one gather of every byte."""
        within = np.arange(int(length.sum()), dtype=np.int64) - np.repeat(_starts(length), length)
        return Pieces(buffer[np.repeat(start, length) + within], length)


def _starts(length: np.ndarray) -> np.ndarray:
    out = np.zeros(length.size, np.int64)
    np.cumsum(length[:-1], out=out[1:])
    return out


def merged_column(which: np.ndarray, columns: Sequence[np.ndarray]) -> np.ndarray:
    """A value per item of several lists, merged as :func:`interleave` merges the items (int64).

    Item ``j`` takes the next value of ``columns[which[j]]``.
    """
    out = np.empty(which.size, np.int64)
    for k, col in enumerate(columns):
        out[which == k] = col
    return out


def interleave(parts: Sequence[Pieces], which: np.ndarray) -> Pieces:
    """The items of several lists merged: output item ``j`` is the next item of ``parts[which[j]]``.

    Short items (per-sample JSON, record heads) by labels: every byte is labelled with the list it comes
    from, and each list's bytes, already in order, are copied to its labels at once (a pass over the output
    per list).  Long items (the DAQ's blocks) by runs: each run of consecutive items from one list is one
    slice of its buffer, and the slices are joined (a copy of each byte, once).
    """
    length = merged_column(which, [p.length for p in parts])
    if which.size and int(length.sum()) >= _LONG_ITEM * which.size:
        return Pieces(_join_runs(parts, which), length)
    labels = np.repeat(which.astype(np.uint8 if len(parts) < 256 else np.int64), length)
    out = np.empty(labels.size, np.uint8)
    for k, p in enumerate(parts):
        out[labels == k] = p.buffer
    return Pieces(out, length)


#: Mean item length [bytes] from which :func:`interleave` joins runs of items instead of labelling bytes.
_LONG_ITEM = 256


def _join_runs(parts: Sequence[Pieces], which: np.ndarray) -> np.ndarray:
    """The bytes of :func:`interleave`, as the joined slices of the runs of items from one list each."""
    rank = merged_column(which, [np.arange(p.length.size) for p in parts])     # each item's place in its list
    first = np.flatnonzero(np.concatenate([[True], which[1:] != which[:-1]]))
    last = np.concatenate([first[1:], [which.size]]) - 1
    src = [np.concatenate([p.start, [p.buffer.size]]) for p in parts]
    views = [np.ascontiguousarray(p.buffer).data for p in parts]
    k_run = which[first]
    lo = np.empty(first.size, np.int64)
    hi = np.empty(first.size, np.int64)
    for k in range(len(parts)):
        sel = k_run == k
        lo[sel] = src[k][rank[first[sel]]]
        hi[sel] = src[k][rank[last[sel]] + 1]
    joined = b"".join([views[k][a:b] for k, a, b in zip(k_run.tolist(), lo.tolist(), hi.tolist(), strict=True)])
    return np.frombuffer(joined, np.uint8)                  # read-only: Pieces are never written to


def concat(parts: Sequence[Pieces]) -> Pieces:
    """Per item, ``parts[0]`` then ``parts[1]`` and so on."""
    n = parts[0].length.size
    merged = interleave(parts, np.tile(np.arange(len(parts)), n))
    return Pieces(merged.buffer, merged.length.reshape(n, len(parts)).sum(axis=1))


def json_objects(keys: Sequence[str], columns: Sequence[np.ndarray]) -> Pieces:
    """One JSON object per row: ``{"key":value,...}`` as ``json.dumps(..., separators=(",", ":"))`` writes it."""
    n = columns[0].size
    parts: list[Pieces] = []
    for i, (key, col) in enumerate(zip(keys, columns, strict=True)):
        parts.append(Pieces.constant((b"{" if i == 0 else b",") + b'"' + key.encode() + b'":', n))
        parts.append(Pieces.of_numbers(col))
    parts.append(Pieces.constant(b"}", n))
    return concat(parts)


@dataclass(frozen=True)
class Messages:
    """One channel's messages in the order it sends them: sequence, log and publish time [ns], payloads."""

    sequence: np.ndarray
    log_time: np.ndarray
    publish_time: np.ndarray
    data: Pieces


def _records(channel: int, msgs: Messages) -> Pieces:
    head = np.zeros(msgs.sequence.size, MESSAGE_HEAD)
    head["op"] = Opcode.MESSAGE
    head["length"] = MESSAGE_HEAD.itemsize - 9 + msgs.data.length
    head["channel"], head["sequence"] = channel, msgs.sequence
    head["log_time"], head["publish_time"] = msgs.log_time, msgs.publish_time
    return concat([Pieces.of_records(head), msgs.data])


def _cuts(size: np.ndarray, first: int, chunk_size: int) -> list[tuple[int, int]]:
    """The (start, stop) message ranges of the chunks.

    A chunk ends with the record that takes it past ``chunk_size`` (the first chunk starts ``first`` bytes in,
    after the schemas and channels).
    """
    end = np.cumsum(size)
    cuts, start, base = [], 0, first
    while start < size.size:
        before = end[start - 1] if start else 0
        stop = int(np.searchsorted(end, chunk_size - base + before, side="right")) + 1
        stop = min(stop, size.size)
        cuts.append((start, stop))
        start, base = stop, 0
    return cuts


def _message_indexes(channel: np.ndarray, log_time: np.ndarray, offset: np.ndarray, base: int
                     ) -> tuple[bytes, dict[int, int]]:
    """The chunk's message index records, and each record's offset from ``base``.

    One record per channel, in the order the channels first send in the chunk.
    """
    ids, first = np.unique(channel, return_index=True)
    out, where = bytearray(), {}
    for cid in ids[np.argsort(first)].tolist():
        sel = channel == cid
        entries = np.empty((int(sel.sum()), 2), "<u8")
        entries[:, 0], entries[:, 1] = log_time[sel], offset[sel]
        where[cid] = base + len(out)
        out += struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + entries.nbytes, cid, entries.nbytes)
        out += entries.tobytes()
    return bytes(out), where


def _record(*records: object) -> bytes:
    b = RecordBuilder()
    for r in records:
        r.write(b)                                                     # type: ignore[attr-defined]
    return b.end()


def write_bulk(fh: BinaryIO, *, library: str, channels: Sequence[tuple[str, str, tuple[str, str, bytes], Messages]],
               which: np.ndarray, chunk_size: int = CHUNK_SIZE) -> None:
    """Write an MCAP file to ``fh``: the channels, their messages, zstd chunks.

    ``channels``: (topic, message encoding, its schema: name, encoding, data, its messages); channel and
    schema ``i`` get the id ``i + 1``.  ``which``: the channel index of each message in the order they are
    written (each channel's messages in their own order).  The bytes are what ``mcap.writer.Writer`` writes
    when each channel's schema is registered just before it, then the messages added in that order.
    """
    schema_records = [Schema(id=i, name=n, encoding=e, data=d) for i, (_, _, (n, e, d), _) in enumerate(channels, 1)]
    channel_records = [Channel(id=i, topic=t, message_encoding=e, schema_id=i, metadata={})
                       for i, (t, e, _, _) in enumerate(channels, start=1)]
    lead = _record(*(r for pair in zip(schema_records, channel_records, strict=True) for r in pair))
    recs = interleave([_records(i, m) for i, (_, _, _, m) in enumerate(channels, start=1)], which)
    log_time = merged_column(which, [m.log_time for _, _, _, m in channels])
    channel = which.astype(np.int64) + 1
    header = MCAP_MAGIC + _record(Header(profile="", library=library))
    fh.write(header)
    indexes, pos = _write_chunks(fh, recs, lead, log_time, channel, chunk_size, len(header))
    data_end = _record(DataEnd(data_section_crc=0))
    fh.write(data_end)
    fh.write(_summary(pos + len(data_end), schema_records, channel_records, indexes, channel, log_time))


def _write_chunks(fh: BinaryIO, recs: Pieces, lead: bytes, log_time: np.ndarray, channel: np.ndarray, chunk_size: int,
                  pos: int) -> tuple[list[ChunkIndex], int]:
    """Write the messages' records ``recs`` as zstd chunks, each with its message indexes, from offset ``pos``.

    ``lead``: the schema and channel records, at the start of the first chunk.  Returns the chunk indexes and
    the offset after the last chunk.
    """
    starts = recs.start
    indexes = []
    for start, stop in _cuts(recs.length, len(lead), chunk_size):
        a, b = int(starts[start]), int(starts[stop - 1] + recs.length[stop - 1])
        head = lead if start == 0 else b""
        data = head + recs.buffer[a:b].tobytes()
        lt = log_time[start:stop]
        chunk = Chunk(message_start_time=int(lt.min()), message_end_time=int(lt.max()),
                      uncompressed_size=len(data), uncompressed_crc=zlib.crc32(data), compression="zstd",
                      data=zstandard.compress(data))
        chunk_bytes = _record(chunk)
        index_bytes, where = _message_indexes(channel[start:stop], lt, starts[start:stop] - a + len(head),
                                              pos + len(chunk_bytes))
        indexes.append(ChunkIndex(message_start_time=chunk.message_start_time,
                                  message_end_time=chunk.message_end_time, chunk_start_offset=pos,
                                  chunk_length=len(chunk_bytes), message_index_offsets=where,
                                  message_index_length=len(index_bytes), compression="zstd",
                                  compressed_size=len(chunk.data), uncompressed_size=len(data)))
        fh.write(chunk_bytes + index_bytes)
        pos += len(chunk_bytes) + len(index_bytes)
    return indexes, pos


def _summary(summary_start: int, schema_records: list[Schema], channel_records: list[Channel],
             indexes: list[ChunkIndex], channel: np.ndarray, log_time: np.ndarray) -> bytes:
    """The summary section from ``summary_start`` on, the footer and the closing magic.

    Its groups: schemas, channels, statistics, chunk indexes, then the summary offsets.
    """
    # the library counts per channel in the order the channels first send
    ids, first, n = np.unique(channel, return_index=True, return_counts=True)
    order = np.argsort(first)
    counts = dict(zip(ids[order].tolist(), n[order].tolist(), strict=True))
    stats = Statistics(message_count=int(channel.size), schema_count=len(schema_records),
                       channel_count=len(channel_records),
                       attachment_count=0, metadata_count=0, chunk_count=len(indexes),
                       message_start_time=int(log_time.min()) if log_time.size else 0,
                       message_end_time=int(log_time.max()) if log_time.size else 0,
                       channel_message_counts=counts)
    groups = [(Opcode.SCHEMA, _record(*schema_records)), (Opcode.CHANNEL, _record(*channel_records)),
              (Opcode.STATISTICS, _record(stats)), (Opcode.CHUNK_INDEX, _record(*indexes)),
              (Opcode.ATTACHMENT_INDEX, b""), (Opcode.METADATA_INDEX, b"")]
    summary, offsets = b"", []
    for op, body in groups:
        offsets.append(SummaryOffset(group_opcode=op, group_start=summary_start + len(summary),
                                     group_length=len(body)))
        summary += body
    offset_start = summary_start + len(summary)
    summary += _record(*offsets)
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
    return summary + _record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                    summary_crc=crc)) + MCAP_MAGIC
