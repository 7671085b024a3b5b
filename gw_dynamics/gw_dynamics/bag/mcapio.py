"""Fast MCAP writing and tolerant reading for gw-pointing bags (no rclpy).

The official ``mcap`` Python writer builds every record field by field. Measured with
``scripts/bench.sh --mcap-writer`` (2026-12-18, 2 cores, a slow hour: ``timeit
sum(range(1000))`` 27 us against ~10 normally; best of 3 x 20000 messages), microseconds per
message, this writer / ``mcap.writer.Writer``: 164-byte messages unchunked (the shards) 2.5 /
13.8, chunked zstd (the merged bag) 5.2 / 15.9; 1 kB messages 4.0 / 10.1 and 6.4 / 12.1, so
1.9-5.5x faster. At the run's ~10^4 messages/s the library's writer would cost a large part
of a core. This module writes the hot
records (Message, Chunk, Message Index) with one ``struct.pack`` each and uses the ``mcap``
library's record classes for everything written once (Header, Schema, Channel, Metadata,
Statistics, indexes, Footer), so the files follow the MCAP specification exactly; tests read
them back with ``mcap``'s indexed reader and with ``rosbags``.

- :class:`McapWriter`: chunked (zstd), with message indexes, chunk indexes, statistics and
  summary offsets, i.e. what ``ros2 bag info``, Foxglove and seeking readers expect. With
  ``chunked=False`` it writes messages straight into the data section (the per-node shards:
  fastest, and a killed writer leaves every flushed message readable).
  Every file carries its data section's CRC in its Data End record (chunks their own).
- :func:`iter_records`: every Schema, Channel, Message and Metadata record of a file in file
  order, decompressing chunks; a file cut short ends the iteration, a damaged chunk is
  skipped, a data section that fails its CRC is said (the reason is reported) instead of
  raising.
"""
from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from gw_dynamics.framework.outdir import OutputWriteError, as_write_error
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)

MAGIC = b'\x89MCAP0\r\n'
_MSG = struct.Struct('<BQHIQQ')        # opcode, record length, channel, sequence, log, publish
_REC = struct.Struct('<BQ')
_CHUNK_HEAD = struct.Struct('<QQQI')   # start, end, uncompressed size, uncompressed crc
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_IDX = struct.Struct('<QQ')


def _build(record) -> bytes:
    b = RecordBuilder()
    record.write(b)
    return bytes(b.end())


class McapWriter:
    def __init__(self, path: str | Path, *, chunked: bool = True, chunk_size: int = 4 << 20,
                 compression: str = 'zstd', flush_bytes: int = 64 << 10,
                 profile: str = 'ros2', library: str = 'gw-pointing'):
        self.path = Path(path)
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise as_write_error(exc, self.path) from exc
        self._failed: OutputWriteError | None = None
        self._pos = 0
        # the data section's CRC-32 (magic to Data End, as MCAP defines it), for Data End:
        # a byte changed after writing (a disk or a copy) is found by the reader
        self._data_crc: int | None = 0
        self._buf = bytearray()
        self.chunked = chunked
        self.chunk_size = chunk_size
        self.flush_bytes = flush_bytes
        if compression not in ('zstd', ''):
            raise ValueError(f'unsupported compression {compression!r}')
        self.compression = compression if chunked else ''
        self._zstd = None
        if self.compression == 'zstd':
            import zstandard
            self._zstd = zstandard.ZstdCompressor(level=3)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk = bytearray()
        self._chunk_index: dict[int, list] = defaultdict(list)
        self._chunk_t0 = None
        self._chunk_t1 = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self.counts: dict[int, int] = defaultdict(int)
        self.message_count = 0
        self.t_start = None
        self.t_end = 0
        self.metadata_count = 0
        self._closed = False
        self._raw(MAGIC + _build(Header(profile=profile, library=library)))

    # ---------------------------------------------------------------- low level
    def _raw(self, data) -> None:
        self._buf += data
        if len(self._buf) >= self.flush_bytes:
            self._flush()

    def _flush(self) -> None:
        # A failed write (disk full, quota, I/O error) leaves the file as far as it got: a
        # readable prefix (iter_records reads up to the cut). The writer then refuses any
        # further write, so no later flush appends to a record cut in the middle (or repeats
        # bytes already written) and damages what precedes.
        if self._failed is not None:
            raise self._failed
        mv = memoryview(self._buf)
        if self._data_crc is not None:
            self._data_crc = zlib.crc32(mv, self._data_crc)
        try:
            while mv:
                n = os.write(self._fd, mv)
                mv = mv[n:]
        except OSError as exc:
            self._failed = as_write_error(exc, self.path)
            self._buf = bytearray()
            raise self._failed from exc
        self._pos += len(self._buf)
        self._buf = bytearray()

    @property
    def failed(self) -> OutputWriteError | None:
        """The write error that stopped this writer, if any."""
        return self._failed

    @property
    def _tell(self) -> int:
        return self._pos + len(self._buf)

    # ---------------------------------------------------------------- API
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        s = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas.append(s)
        self._write_definition(_build(s))
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict[str, str] | None = None) -> int:
        cid = len(self._channels)
        c = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                    metadata=dict(metadata or {}))
        self._channels.append(c)
        self._write_definition(_build(c))
        return cid

    def _write_definition(self, rec: bytes) -> None:
        # schema/channel records go into the current chunk (so a chunked reader finds them
        # before the chunk's messages) or straight into the data section
        if self.chunked:
            self._chunk += rec
        else:
            self._raw(rec)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        rec_head = _MSG.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                             publish_time)
        self.counts[channel_id] += 1
        self.message_count += 1
        if self.t_start is None or log_time < self.t_start:
            self.t_start = log_time
        if log_time > self.t_end:
            self.t_end = log_time
        if not self.chunked:
            self._raw(rec_head)
            self._raw(data)
            return
        if self._chunk_t0 is None or log_time < self._chunk_t0:
            self._chunk_t0 = log_time
        if log_time > self._chunk_t1:
            self._chunk_t1 = log_time
        self._chunk_index[channel_id].append((log_time, len(self._chunk)))
        self._chunk += rec_head
        self._chunk += data
        if len(self._chunk) >= self.chunk_size:
            self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        if self.chunked:
            self._finish_chunk()
        rec = _build(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=self._tell, length=len(rec), name=name))
        self._raw(rec)
        self.metadata_count += 1

    def flush(self) -> None:
        self._flush()

    def _finish_chunk(self) -> None:
        if not self._chunk:
            return
        raw = bytes(self._chunk)
        if self._zstd is not None:
            comp = self._zstd.compress(raw)
        else:
            comp = raw
        cname = self.compression.encode()
        t0 = self._chunk_t0 if self._chunk_t0 is not None else 0
        body = _CHUNK_HEAD.pack(t0, self._chunk_t1, len(raw), zlib.crc32(raw)) + \
            _U32.pack(len(cname)) + cname + _U64.pack(len(comp)) + comp
        start = self._tell
        self._raw(_REC.pack(Opcode.CHUNK, len(body)) + body)
        chunk_len = self._tell - start
        idx_start = self._tell
        offsets = {}
        for cid in sorted(self._chunk_index):
            entries = self._chunk_index[cid]
            arr = b''.join(_IDX.pack(t, o) for t, o in entries)
            content = _U16.pack(cid) + _U32.pack(len(arr)) + arr
            offsets[cid] = self._tell
            self._raw(_REC.pack(Opcode.MESSAGE_INDEX, len(content)) + content)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=self._chunk_t1, chunk_start_offset=start,
            chunk_length=chunk_len, message_index_offsets=offsets,
            message_index_length=self._tell - idx_start, compression=self.compression,
            compressed_size=len(comp), uncompressed_size=len(raw)))
        self._chunk = bytearray()
        self._chunk_index = defaultdict(list)
        self._chunk_t0 = None
        self._chunk_t1 = 0

    def close(self, fsync: bool = False) -> None:
        """Finish the file (summary, footer); ``fsync``: and make it durable before returning
        (the merged bag, before it is renamed into place). A writer stopped by a write error
        only closes its descriptor and raises that error again."""
        if self._closed:
            return
        if self._failed is not None:
            self.abandon()
            raise self._failed
        try:
            self._close(fsync)
        except BaseException:
            self.abandon()
            raise

    def _close(self, fsync: bool) -> None:
        if self.chunked:
            self._finish_chunk()
        self._flush()                           # the data section whole, in its CRC
        crc, self._data_crc = self._data_crc, None
        self._raw(_build(DataEnd(data_section_crc=crc)))
        summary_start = self._tell
        offsets = []

        def group(opcode, records):
            if not records:
                return
            g0 = self._tell
            for r in records:
                self._raw(_build(r))
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=g0,
                                         group_length=self._tell - g0))
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=self.metadata_count, chunk_count=len(self._chunk_indexes),
            message_start_time=self.t_start or 0, message_end_time=self.t_end,
            channel_message_counts=dict(self.counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = self._tell
        for o in offsets:
            self._raw(_build(o))
        # Footer with the summary CRC over summary start .. the footer's summary_crc field
        self._flush()
        footer_head = _REC.pack(Opcode.FOOTER, 20) + _U64.pack(summary_start) + _U64.pack(offset_start)
        with open(self.path, 'rb') as f:
            f.seek(summary_start)
            crc = zlib.crc32(f.read() + footer_head)
        self._raw(footer_head + _U32.pack(crc) + MAGIC)
        self._flush()
        if fsync:
            try:
                os.fsync(self._fd)
            except OSError as exc:
                self._failed = as_write_error(exc, self.path)
                raise self._failed from exc
        os.close(self._fd)
        self._closed = True

    def abandon(self) -> None:
        """Close without flushing the buffer or writing a summary, as a killed process leaves
        the file (crash-recovery tests; a write that failed)."""
        if self._closed:
            return
        os.close(self._fd)
        self._closed = True


# ------------------------------------------------------------------------------ reading
@dataclass
class ReadReport:
    # the file is not whole: cut short, a chunk damaged (skipped) or its data section failing
    # its CRC (every message read, one may be wrong); error says which
    truncated: bool = False
    error: str = ''
    metadata: dict = field(default_factory=dict)
    damaged: list[tuple[int, str]] = field(default_factory=list)   # byte offset, reason
    crc_mismatch: bool = False


@dataclass
class Msg:
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


def _parse_records(mv: memoryview, start: int, end: int, rep: ReadReport, *, top: bool):
    """Yield (opcode, content memoryview, byte offset) of the records in mv[start:end]."""
    o = start
    while o < end:
        if o + 9 > end:
            raise EOFError(f'record header cut at byte {o}')
        op, ln = _REC.unpack_from(mv, o)
        if o + 9 + ln > end:
            raise EOFError(f'record (opcode 0x{op:02x}, {ln} bytes) cut at byte {o}')
        yield op, mv[o + 9:o + 9 + ln], o
        o += 9 + ln
        if top and op == Opcode.FOOTER:
            return


def iter_records(path: str | Path, report: ReadReport | None = None) -> Iterator:
    """Schema, Channel, Metadata and :class:`Msg` records of an MCAP file, in file order."""
    rep = report if report is not None else ReadReport()
    with open(path, 'rb') as f:
        size = os.fstat(f.fileno()).st_size
        if size < len(MAGIC):
            rep.truncated, rep.error = True, 'file shorter than the MCAP magic'
            return
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        mv = memoryview(mm)
        try:
            if bytes(mv[:8]) != MAGIC:
                rep.truncated, rep.error = True, 'not an MCAP file (bad magic)'
                return
            ended, cut = False, ''
            try:
                ended = yield from _iter(mv, 8, size, rep, top=True)
            except (EOFError, ValueError, struct.error, zlib.error) as exc:
                cut = str(exc) or type(exc).__name__
            except Exception as exc:  # noqa: BLE001 - e.g. a decompressor's own error
                cut = f'{type(exc).__name__}: {exc}'
            # every cause, the damaged chunks first, then where the reading stopped
            causes = [_damage_text(rep.damaged)] if rep.damaged else []
            if cut:
                causes.append(cut)
            elif not ended:
                causes.append('the file ends without its Data End record (the writer did not '
                              'finish)')
            elif not _ends_with_footer(mv, size):
                # every message was read, but the summary's end is gone: other MCAP readers
                # (the mcap library's) refuse the file
                causes.append('the file is cut at its end: its footer and closing magic are '
                              'missing (every message before them was read)')
            if rep.crc_mismatch and not rep.damaged:
                causes.append('its data section does not match its CRC: a byte changed after '
                              'it was written (a disk or a copy error); every message was read, '
                              'but one of them may be wrong')
            if causes:
                rep.truncated = True
                rep.error = '; '.join(causes)
        finally:
            _close_map(mv, mm)


def _damage_text(damaged: list[tuple[int, str]]) -> str:
    if len(damaged) == 1:
        o, why = damaged[0]
        return (f'the chunk at byte {o} is damaged ({why}): its messages are skipped, the '
                'reading went on after it')
    at = ', '.join(str(o) for o, _ in damaged[:5]) + (', ...' if len(damaged) > 5 else '')
    return (f'{len(damaged)} chunks are damaged (at bytes {at}; the first: {damaged[0][1]}): '
            'their messages are skipped, the reading went on after each')


def _summary_definitions(mv, size: int) -> Iterator:
    """The Schema and Channel records of a complete file's summary section (none if its
    footer is gone): a reader that skipped the chunk that first defined them still decodes
    the later chunks' messages."""
    if not _ends_with_footer(mv, size):
        return
    from mcap.data_stream import ReadDataStream
    import io
    (start,) = _U64.unpack_from(mv, size - len(MAGIC) - 20)
    (crc,) = _U32.unpack_from(mv, size - len(MAGIC) - 4)
    tail = size - len(MAGIC) - 9 - 20
    if not len(MAGIC) <= start < tail:
        return                  # no summary section
    if crc and zlib.crc32(mv[start:size - len(MAGIC) - 4]) != crc:
        return                  # a damaged summary (its CRC: summary start to the footer's)
    found = []
    try:
        for op, c, _ in _parse_records(mv, start, tail, ReadReport(), top=False):
            if op in (Opcode.SCHEMA, Opcode.CHANNEL):
                rec = Schema if op == Opcode.SCHEMA else Channel
                found.append(rec.read(ReadDataStream(io.BytesIO(bytes(c)))))
    except Exception:  # noqa: BLE001 - best effort (the mcap library's EndOfFile, ...)
        return
    yield from found


def _ends_with_footer(mv, size: int) -> bool:
    """The file ends with a Footer record (opcode 0x02, 20 bytes) and the closing magic."""
    tail = size - len(MAGIC) - 9 - 20
    if tail < len(MAGIC) or bytes(mv[size - len(MAGIC):size]) != MAGIC:
        return False
    op, ln = _REC.unpack_from(mv, tail)
    return op == Opcode.FOOTER and ln == 20


def _close_map(mv, mm) -> None:
    """Release the view and close the map. A slice of it may still be referenced from a frame
    in a reference cycle that the garbage collector has not freed yet (seen in a Dask worker,
    whose collector runs less often): collect once and retry; if a view still lives the map
    closes when it goes. Never an error for the reader: every record was read or copied."""
    import gc
    for attempt in (0, 1):
        try:
            mv.release()
            mm.close()
            return
        except BufferError:
            if attempt == 0:
                gc.collect()


def _iter(mv, start, end, rep, top):
    from mcap.data_stream import ReadDataStream
    import io
    for op, c, offset in _parse_records(mv, start, end, rep, top=top):
        if op == Opcode.MESSAGE:
            ch, seq, lt, pt = struct.unpack_from('<HIQQ', c, 0)
            yield Msg(ch, seq, lt, pt, bytes(c[22:]))
        elif op == Opcode.CHUNK:
            try:
                raw = _chunk_records(c)
            except Exception as exc:  # noqa: BLE001 - also the decompressors' own errors
                if not top:
                    raise
                # a chunk whose record framing holds but whose content does not (a flipped
                # byte: its CRC or its decompression fails): skipped, the next record read;
                # the schemas and channels it may have defined come from the summary
                rep.damaged.append((offset, str(exc) or type(exc).__name__))
                if len(rep.damaged) == 1:
                    yield from _summary_definitions(mv, end)
                continue
            yield from _iter(memoryview(raw), 0, len(raw), rep, top=False)
        elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
            stream = ReadDataStream(io.BytesIO(bytes(c)))
            rec = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.METADATA: Metadata}[op]
            yield rec.read(stream)
        elif op == Opcode.DATA_END and top:
            (crc,) = _U32.unpack_from(c, 0) if len(c) >= 4 else (0,)
            if crc and zlib.crc32(mv[:offset]) != crc:     # 0: the writer computed none
                rep.crc_mismatch = True
            return True
    return False


def _chunk_records(c) -> bytes:
    """The records of a Chunk record's content, decompressed and checked against its CRC
    (ValueError, EOFError or the decompressor's error when they are damaged)."""
    t0, t1, usize, crc = _CHUNK_HEAD.unpack_from(c, 0)
    (nlen,) = _U32.unpack_from(c, 28)
    comp = bytes(c[32:32 + nlen]).decode()
    (clen,) = _U64.unpack_from(c, 32 + nlen)
    data = c[40 + nlen:40 + nlen + clen]
    if len(data) != clen:
        raise EOFError('chunk data cut')
    if comp == 'zstd':
        import zstandard
        raw = zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=usize)
    elif comp == 'lz4':
        import lz4.frame
        raw = lz4.frame.decompress(bytes(data))
    elif comp == '':
        raw = bytes(data)
    else:
        raise ValueError(f'unsupported chunk compression {comp!r}')
    if len(raw) != usize:
        raise ValueError(f'chunk of {len(raw)} bytes, {usize} declared')
    if crc and zlib.crc32(raw) != crc:
        raise ValueError('chunk CRC mismatch')
    return raw
