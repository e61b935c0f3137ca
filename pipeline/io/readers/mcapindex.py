"""An MCAP file's JSON messages read through its index, a channel at a time, instead of one Python call each.

``mcap.reader.McapReader.iter_messages`` walks every record in Python and ``json.loads`` each message; a
60 s synthetic test (two drives at one message per sample) took 2.3-2.5 s to read that way, 1.4 s this way.

Where the file has a summary with chunk indexes and every chunk has message indexes, :func:`json_channels`
reads each chunk once, finds a channel's messages from its message index, takes their headers (log and
publish time) with numpy, and decodes all of a channel's payloads with one
:func:`~pipeline.io.readers.base.json_loads` of ``[payload,payload,...]`` (orjson, or Python's reader for
what only it accepts).  The messages come in the order ``iter_messages(log_time_order=False)`` yields them:
the chunks in the order of their indexes, and within a chunk in the order the records were written.

Whatever this path cannot vouch for it leaves to the record-by-record reader (it returns ``None``): no
summary or indexes, a compression it does not know, a record that is not a message where the index points,
a count that disagrees with the statistics, a payload that is not JSON on its own.  That reader gives the
precise error, or reads what a damaged file still holds.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
from mcap.opcode import Opcode

from pipeline.io.mcapbulk import MESSAGE_HEAD, Pieces, concat
from pipeline.io.readers.base import json_loads


@dataclass(frozen=True)
class JsonChannel:
    """A channel's messages in file order: log and publish times [ns] and the decoded payloads."""

    log_time: np.ndarray
    publish_time: np.ndarray
    objects: list[Any]


def _decompress(chunk: Any) -> bytes | None:
    """A chunk's records, decompressed to at most its declared size (None: what this path does not read)."""
    from pipeline.io.guard import Limits
    from pipeline.io.readers.mcapcheck import decompress_bounded

    if chunk.compression not in ("", "zstd", "lz4"):
        return None
    Limits.from_env().check_block("an MCAP chunk", int(chunk.uncompressed_size), len(chunk.data))
    try:
        return decompress_bounded(chunk.data, chunk.compression, int(chunk.uncompressed_size))
    except Exception:
        return None


def _index_offsets(fh: BinaryIO, at: int) -> np.ndarray | None:
    """The message offsets (into the chunk's records) of the message index record at file offset ``at``."""
    fh.seek(at)
    head = fh.read(15)
    if len(head) < 15 or head[0] != Opcode.MESSAGE_INDEX:
        return None
    _, _, _, size = struct.unpack("<BQHI", head)
    entries = np.frombuffer(fh.read(size), "<u8")
    if entries.size * 8 != size:
        return None
    return np.sort(entries[1::2].astype(np.int64))


def _chunk_messages(fh: BinaryIO, index: Any, channel_ids: list[int]
                    ) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """Per channel of the chunk: log and publish times, and its payloads joined by commas as bytes."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk

    fh.seek(index.chunk_start_offset + 1 + 8)
    records = _decompress(Chunk.read(ReadDataStream(fh)))
    if records is None or len(records) != index.uncompressed_size:
        return None
    buf = np.frombuffer(records, np.uint8)
    out = {}
    for cid in channel_ids:
        if cid not in index.message_index_offsets:
            continue
        at = _index_offsets(fh, index.message_index_offsets[cid])
        if at is None or (at.size and at.max() + MESSAGE_HEAD.itemsize > buf.size):
            return None
        if not at.size:                       # an empty index: none of the channel's messages in this chunk
            continue
        head = buf[at[:, None] + np.arange(MESSAGE_HEAD.itemsize)].view(MESSAGE_HEAD).ravel()
        length = head["length"].astype(np.int64) - (MESSAGE_HEAD.itemsize - 9)
        if (np.any(head["op"] != Opcode.MESSAGE) or np.any(head["channel"] != cid) or np.any(length < 0)
                or np.any(at + MESSAGE_HEAD.itemsize + length > buf.size)):
            return None
        # the payloads, a comma after each
        payloads = Pieces.gather(buf, at + MESSAGE_HEAD.itemsize, length)
        joined = concat([payloads, Pieces.constant(b",", at.size)]).buffer
        out[cid] = (head["log_time"].astype(np.int64), head["publish_time"].astype(np.int64), joined)
    return out


def json_channels(fh: BinaryIO, summary: Any, topics: set[str]) -> dict[str, JsonChannel] | None:
    """Every JSON channel of ``topics`` (one channel per topic) read through the index, or None."""
    by_topic: dict[str, list[int]] = {}
    for ch in summary.channels.values():
        if ch.topic in topics:
            by_topic.setdefault(ch.topic, []).append(ch.id)
    ids = [v[0] for v in by_topic.values() if len(v) == 1
           and summary.channels[v[0]].message_encoding == "json"]
    if not ids or not summary.chunk_indexes or any(not c.message_index_offsets for c in summary.chunk_indexes):
        return None
    parts: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {cid: [] for cid in ids}
    for index in summary.chunk_indexes:
        got = _chunk_messages(fh, index, ids)
        if got is None:
            return None
        for cid, part in got.items():
            parts[cid].append(part)
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    out = {}
    for cid, ps in parts.items():
        n = sum(p[0].size for p in ps)
        if not n or (cid in counts and counts[cid] != n):
            return None
        try:
            objects = json_loads(b"[" + np.concatenate([p[2] for p in ps])[:-1].tobytes() + b"]")
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None
        if len(objects) != n:                 # a payload that holds a comma-separated run of values
            return None
        out[summary.channels[cid].topic] = JsonChannel(np.concatenate([p[0] for p in ps]),
                                                       np.concatenate([p[1] for p in ps]), objects)
    return out
