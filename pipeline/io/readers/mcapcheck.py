"""An MCAP file's integrity, checked before any message of it is decoded.

:func:`verify` walks the file's top-level records (opcode and length, nothing decoded) and checks what the
file declares against what it holds, before anything is allocated for it:

- each chunk: its compression is known, its declared uncompressed size is within the memory limit and
  within the compression ratio limit of its stored size (:class:`pipeline.io.guard.Limits`: a decompression
  bomb is refused before it is decompressed), it decompresses to exactly that size (bounded: no decompressor
  is asked for more than the declared size), and its CRC-32, where the writer stored one (non-zero), matches;
- the data section's CRC-32 (the ``DataEnd`` record), where stored, matches the bytes from the magic to it;
- every chunk index in the summary points at a chunk the walk found (an index that points into another
  record would have the readers decode bytes that are not a chunk).

A mismatch refuses the file with one line naming it and the chunk's (or record's) offset.  A file that ends
early (truncated) is not refused here: the readers keep the messages before the damage and say so.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

from pipeline.errors import FormatError
from pipeline.io.guard import Limits, mapped

_CHUNK, _CHUNK_INDEX, _FOOTER, _DATA_END = 0x06, 0x08, 0x02, 0x0F
_MAGIC_LEN = 8
_KNOWN = ("", "zstd", "lz4")


def decompress_bounded(data: Any, compression: str, size: int) -> bytes:
    """A chunk's records decompressed to at most ``size`` bytes (more is a damaged chunk, never allocated).

    Raises
    ------
    ValueError
        The compression is unknown, the stream is damaged, or it does not hold exactly ``size`` bytes.
    """
    if compression == "":
        out = bytes(data)
    elif compression == "zstd":
        import zstandard

        # a frame may declare its own content size, which ``decompress`` would allocate whatever its
        # ``max_output_size``: the stream reader is asked for one byte more than the chunk declares, no more
        with zstandard.ZstdDecompressor().stream_reader(bytes(data), read_across_frames=True) as r:
            out = r.read(size + 1)
    elif compression == "lz4":
        import lz4.frame

        d = lz4.frame.LZ4FrameDecompressor()
        out = d.decompress(bytes(data), max_length=size + 1)
    else:
        msg = f"unknown compression {compression!r}"
        raise ValueError(msg)
    if len(out) != size:
        msg = f"decompresses to {len(out)} bytes, its header declares {size}"
        raise ValueError(msg)
    return out


def _chunk(buf: Any, at: int, end: int, path: Path, limits: Limits) -> None:
    """Check the chunk record whose body runs from ``at`` to ``end``."""
    where = f"{path}: chunk at offset {at - 9}"
    if end - at < 32:
        msg = f"{where}: a chunk header of {end - at} bytes is too short"
        raise FormatError(msg)
    _, _, size, crc, clen = struct.unpack_from("<QQQII", buf, at)
    p = at + 32
    if p + clen + 8 > end:
        msg = f"{where}: its compression name runs past the record"
        raise FormatError(msg)
    compression = bytes(buf[p:p + clen]).decode("utf-8", "replace")
    p += clen
    (rlen,) = struct.unpack_from("<Q", buf, p)
    p += 8
    if p + rlen > end:
        msg = f"{where}: its records ({rlen} bytes) run past the record"
        raise FormatError(msg)
    if compression not in _KNOWN:
        msg = f"{where}: unknown compression {compression!r} (expected none, zstd or lz4)"
        raise FormatError(msg)
    limits.check_block(where, size, rlen)
    if crc == 0 and compression == "":
        if rlen != size:
            msg = f"{where}: holds {rlen} bytes, its header declares {size}"
            raise FormatError(msg)
        return
    try:
        data = decompress_bounded(buf[p:p + rlen], compression, size)
    except Exception as err:         # zstandard.ZstdError, RuntimeError of lz4, ValueError
        msg = f"{where}: damaged ({compression or 'uncompressed'}): {err}"
        raise FormatError(msg) from None
    if crc and zlib.crc32(data) != crc:
        msg = f"{where}: CRC mismatch (stored {crc:#010x}, computed {zlib.crc32(data):#010x}): the chunk is corrupt"
        raise FormatError(msg)


def verify(path: Path, limits: Limits | None = None) -> list[str]:
    """Check an MCAP file's chunks, data-section CRC and chunk indexes; return notes (truncation).

    Raises
    ------
    FormatError
        A chunk that is corrupt (CRC, size, compression), a decompression bomb, a data section whose CRC does
        not match, or a chunk index that points where no chunk starts.
    """
    limits = limits or Limits.from_env()
    path = Path(path)
    with mapped(path) as buf:
        return [] if buf is None else _walk(buf, path, limits)


def _walk(buf: Any, path: Path, limits: Limits) -> list[str]:
    size = len(buf)
    pos = _MAGIC_LEN
    chunks: set[int] = set()
    indexed: list[int] = []
    while pos + 9 <= size:
        op, length = struct.unpack_from("<BQ", buf, pos)
        end = pos + 9 + length
        if end > size:
            return [f"the record at offset {pos} runs past the end of the file (truncated)"]
        if op == _CHUNK:
            _chunk(buf, pos + 9, end, path, limits)
            chunks.add(pos)
        elif op == _CHUNK_INDEX and length >= 24:     # message start and end time, then the chunk's offset
            indexed.append(struct.unpack_from("<Q", buf, pos + 9 + 16)[0])
        elif op == _DATA_END and length >= 4:
            (crc,) = struct.unpack_from("<I", buf, pos + 9)
            if crc and zlib.crc32(buf[:pos]) != crc:
                msg = (f"{path}: data section CRC mismatch (stored {crc:#010x}, the DataEnd record at offset {pos}): "
                       "the file is corrupt")
                raise FormatError(msg)
        elif op == _FOOTER:
            break
        pos = end
    stray = [o for o in indexed if o not in chunks]
    if stray:
        msg = f"{path}: the summary's chunk index points at offset {stray[0]}, where no chunk starts (a damaged index)"
        raise FormatError(msg)
    return []
