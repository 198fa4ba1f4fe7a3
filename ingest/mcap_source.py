"""MCAP recordings: read as a stream of sample blocks, and written.

:class:`McapSource` reads and :class:`McapWriter` writes the squealguard
recording format (the message schema and names are in :mod:`squealguard.ingest.schema`).
The source reads the squealguard recording format (``squealguard.SampleBlock`` protobuf
messages, ``docs/recording-format.md``) and ``foxglove.RawAudio`` channels
(microphones recorded with Foxglove tools).

How damage is handled:

- The chunk index (summary section) is used when the file has one: chunks are
  read one at a time, a chunk that cannot be read or fails its CRC is skipped
  with an :class:`~ingest.source.Issue` naming its number and byte offset, and
  the affected channels get a :class:`~ingest.blocks.Gap`; later chunks are
  still read. A time window reads only the chunks whose time range overlaps it.
- Without a readable footer and summary (a truncated or unfinished recording),
  or from a non-seekable stream, the file is read sequentially with
  ``mcap.stream_reader.StreamReader`` up to the damage.
- An empty file or one without the MCAP magic raises
  :class:`~ingest.errors.EmptyFileError` / :class:`~ingest.errors.NotMcapError`.
"""

from __future__ import annotations

import difflib
import heapq
import io
import json
import math
import re
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.reader import FOOTER_SIZE
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from mcap.summary import Summary
from mcap.writer import CompressionType, Writer
from squealguard.ingest.blocks import NS_PER_S, SampleBlock, StreamItem
from squealguard.ingest.errors import EmptyFileError, IngestError, NotMcapError
from squealguard.ingest.mapping import ChannelMapping, Target
from squealguard.ingest.schema import (
    CHANNEL_METADATA_KEYS,
    ENCODING_NAMES,
    ENCODINGS,
    FAST_RATE_RANGE_HZ,
    FILE_DESCRIPTOR_SET,
    JSON_METADATA_KEYS,
    METADATA_RUN,
    METADATA_VEHICLE,
    METADATA_WHEEL_PREFIX,
    NUMERIC_METADATA_KEYS,
    ROLES,
    RUN_METADATA_KEYS,
    SCHEMA_NAME,
    VEHICLE_METADATA_KEYS,
    WHEEL_METADATA_KEYS,
    SampleBlockMessage,
    encoding_for,
    topic_for,
)
from squealguard.ingest.source import (
    ANY_VALUES,
    MAX_TIME_NS,
    ChannelInfo,
    Source,
    SourceReport,
    StreamChecker,
    TimeWindow,
    format_time_ns,
    sample_rate_problem,
    suspect_values,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: ``SampleBlock.degraded`` of a block with saturated integer samples.
CLIPPED = ("clipped",)
RAW_AUDIO_SCHEMA = "foxglove.RawAudio"


class CountingReader:
    """A file wrapper that counts the bytes read (so tests can check a window reads little).

    Not an ``io.RawIOBase``: mcap's ``StreamReader`` would wrap that in a
    ``BufferedReader`` whose read-ahead would spoil the byte offsets.
    """

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self.bytes_read = 0
        self._position = 0
        try:
            self._seekable = stream.seekable()
        except (AttributeError, OSError):
            self._seekable = False

    def read(self, size: int = -1) -> bytes:
        data = self._stream.read(size)
        self.bytes_read += len(data)
        self._position += len(data)
        return data

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        self._position = self._stream.seek(offset, whence)
        return self._position

    def tell(self) -> int:
        return self._position

    def seekable(self) -> bool:
        return self._seekable


class RefusedBlock(ValueError):
    """A message that decodes but cannot be used (e.g. an implausible sample rate); ``kind`` names the issue."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def _record_size(record: Any) -> int | None:
    """Bytes a parsed Metadata record takes in the file (opcode and length included); None for other records."""
    if not isinstance(record, Metadata):
        return None
    size = 9 + 4 + len(record.name.encode()) + 4
    return size + sum(8 + len(k.encode()) + len(v.encode()) for k, v in record.metadata.items())


def metadata_problems(records: dict[str, dict[str, str]]) -> list[str]:
    """Damage visible in squealguard's metadata records (docs/recording-format.md 1.3).

    Missing keys are allowed (other writers leave out what they do not know); a damaged record shows
    as a key one or two characters away from a documented key that is missing, a number or JSON value
    that does not parse, a record name close to (but not) a documented one, or a wheel the run record
    lists without its wheel record.
    """
    problems: list[str] = []
    known_names = (METADATA_RUN, METADATA_VEHICLE)
    for name, values in records.items():
        if name in known_names:
            keys = RUN_METADATA_KEYS if name == METADATA_RUN else VEHICLE_METADATA_KEYS
        elif name.startswith(METADATA_WHEEL_PREFIX):
            keys = WHEEL_METADATA_KEYS
        else:
            close = difflib.get_close_matches(name, [*known_names, METADATA_WHEEL_PREFIX], n=1, cutoff=0.85)
            if close:
                problems.append(f"metadata record {name!r} is not a documented name (damaged {close[0]!r}?); "
                                f"it is not used")
            continue
        for key in values:
            if key in keys:
                continue
            missing = [k for k in keys if k not in values]
            close = difflib.get_close_matches(key, missing, n=1, cutoff=0.8)
            if close:
                problems.append(f"metadata record {name!r}: key {key!r} is not documented and {close[0]!r} is "
                                f"missing (damaged key?); {close[0]!r} is unknown")
        for key in NUMERIC_METADATA_KEYS:
            if key in keys and key in values:
                try:
                    float(values[key])
                except ValueError:
                    problems.append(f"metadata record {name!r}: {key} = {values[key][:40]!r} is not a number")
        for key in JSON_METADATA_KEYS:
            if key in keys and key in values:
                try:
                    json.loads(values[key])
                except ValueError as exc:
                    problems.append(f"metadata record {name!r}: {key} is not valid JSON ({exc})")
    listed = records.get(METADATA_RUN, {}).get("wheels", "")
    for wheel in (w.strip() for w in listed.split(",")):
        if wheel and METADATA_WHEEL_PREFIX + wheel not in records:
            problems.append(f"metadata record {METADATA_WHEEL_PREFIX + wheel!r} is missing although "
                            f"{METADATA_RUN} lists wheel {wheel!r}")
    return problems


_UNKNOWN = object()
#: A message as the reader handles it: (log_time, channel_id, sequence, data).
Msg = tuple[int, int, int, bytes]
_MESSAGE_HEADER = struct.Struct("<HIQQ")
_RECORD_HEADER = struct.Struct("<BQ")
#: Opcodes of the data section, where the sequential reader resynchronises after damage.
_DATA_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK, Opcode.MESSAGE_INDEX,
                           Opcode.ATTACHMENT, Opcode.METADATA, Opcode.DATA_END, Opcode.FOOTER, Opcode.CHUNK_INDEX,
                           Opcode.STATISTICS, Opcode.METADATA_INDEX, Opcode.ATTACHMENT_INDEX, Opcode.SUMMARY_OFFSET})
_RESYNC_OPCODES = re.compile(b"[" + re.escape(bytes([Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK,
                                                     Opcode.ATTACHMENT, Opcode.METADATA])) + b"]")


def _decompressed(chunk: Chunk) -> bytes:
    """The uncompressed records of a chunk (ValueError if it does not decompress to its stated size)."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk decompresses to {len(data)} bytes, its header says {chunk.uncompressed_size}")
    return data


def chunk_records(chunk: Chunk, validate_crc: bool = True) -> list[Msg | Schema | Channel]:
    """The messages (as :data:`Msg` tuples), Schema and Channel records of a chunk.

    Like ``mcap.stream_reader.breakup_chunk``, but parses the message headers with
    one ``struct`` call each (the per-message cost is most of the read time).

    Raises
    ------
    ValueError
        On a CRC mismatch or a record that runs past the end of the chunk.
    """
    data = _decompressed(chunk)
    if validate_crc and chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise ValueError(f"chunk CRC mismatch: stored 0x{chunk.uncompressed_crc:08x}, computed 0x{crc:08x}")
    view = memoryview(data)
    records: list[Msg | Schema | Channel] = []
    position, size = 0, len(data)
    unpack_record, unpack_message = _RECORD_HEADER.unpack_from, _MESSAGE_HEADER.unpack_from
    while position < size:
        opcode, length = unpack_record(view, position)
        body = position + 9
        position = body + length
        if position > size:
            raise ValueError(f"record at byte {body - 9} of the chunk runs past its end")
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, _ = unpack_message(view, body)
            records.append((log_time, channel_id, sequence, bytes(view[body + 22:position])))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            stream = ReadDataStream(io.BytesIO(view[body:position]))
            records.append(Schema.read(stream) if opcode == Opcode.SCHEMA else Channel.read(stream))
    return records


def chunk_definitions(chunk: Chunk) -> list[Schema | Channel]:
    """The Schema and Channel records of a chunk (its messages skipped; no CRC check).

    Raises
    ------
    ValueError
        If the chunk does not decompress or a record runs past its end.
    """
    data = _decompressed(chunk)
    view = memoryview(data)
    out: list[Schema | Channel] = []
    position, size = 0, len(data)
    unpack_record = _RECORD_HEADER.unpack_from
    while position + 9 <= size:
        opcode, length = unpack_record(view, position)
        body = position + 9
        position = body + length
        if position > size:
            raise ValueError(f"record at byte {body - 9} of the chunk runs past its end")
        if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            stream = ReadDataStream(io.BytesIO(view[body:position]))
            out.append(Schema.read(stream) if opcode == Opcode.SCHEMA else Channel.read(stream))
    return out


@dataclass
class Definitions:
    """What a sequential scan of a file without a summary found (:meth:`McapSource._scan_definitions`)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[tuple[int, Metadata]] = field(default_factory=list)  # (byte offset, record)
    damage: list[tuple[int, str, int | None]] = field(default_factory=list)  # (offset, problem, resumed at)


def _message_class(schema: Schema) -> Any:
    """Protobuf message class of a schema from its FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    pending = {f.name: f for f in fds.file}
    added: set[str] = set()

    def add(name: str) -> None:
        if name in added or name not in pending:
            return
        for dependency in pending[name].dependency:
            add(dependency)
        pool.Add(pending[name])
        added.add(name)

    for name in list(pending):
        add(name)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


class McapSource(Source):
    """An MCAP recording.

    Parameters
    ----------
    path
        The ``.mcap`` file.
    mapping
        Channel mapping (default: built-in rules for squealguard's recordings).
    window
        Time window; served from the chunk index when the file has one.
    validate_crcs
        Check chunk CRCs (default True): a corrupt chunk becomes a Gap, not garbage.
    stream
        Read from this (possibly non-seekable) binary stream instead of opening ``path``;
        ``path`` then only names it in messages. A non-seekable stream is read sequentially.
    """

    format_name = "mcap"

    def __init__(self, path: str | Path, *, mapping: ChannelMapping | None = None, window: TimeWindow | None = None,
                 validate_crcs: bool = True, stream: IO[bytes] | None = None, **_options: Any) -> None:
        super().__init__(str(path), mapping, window)
        self.path = Path(path)
        self.validate_crcs = validate_crcs
        self._stream = stream
        self.bytes_read = 0
        self._summary: Summary | None = None
        self._summary_problem = ""
        self._summary_damaged = False
        self._metadata: dict[str, dict[str, str]] | None = None
        self._definitions: Definitions | None = None
        self._record_problems: list[tuple[str, str]] = []
        self._message_classes: dict[int, Any] = {}
        self._targets: dict[tuple[int, str], Target] = {}
        self._audio_sequence: dict[int, int] = {}
        if stream is None:
            self._check_file()
            with open(self.path, "rb") as f:
                self._summary = self._read_summary(CountingReader(f))

    # ----------------------------------------------------------------- opening
    def _check_file(self) -> None:
        try:
            size = self.path.stat().st_size
        except FileNotFoundError:
            raise IngestError(f"{self.path}: no such file") from None
        if size == 0:
            raise EmptyFileError(f"{self.path}: empty file (0 bytes); expected an MCAP recording")
        with open(self.path, "rb") as f:
            head = f.read(MAGIC_SIZE)
        if head != MCAP_MAGIC:
            raise NotMcapError(f"{self.path}: not an MCAP file: starts with {head!r}, expected the MCAP magic "
                               f"{MCAP_MAGIC!r} (byte 0)")

    def _read_summary(self, f: CountingReader) -> Summary | None:
        """The summary section, or None (with the reason kept) if the file has no usable one."""
        try:
            end = f.seek(0, io.SEEK_END)
            if end < 2 * MAGIC_SIZE + FOOTER_SIZE:
                self._summary_problem = f"file is only {end} bytes: no footer"
                return None
            f.seek(end - MAGIC_SIZE)
            if f.read(MAGIC_SIZE) != MCAP_MAGIC:
                self._summary_problem = "no MCAP magic at the end of the file (truncated or unfinished recording)"
                self._summary_damaged = True
                return None
            f.seek(end - MAGIC_SIZE - FOOTER_SIZE)
            footer = next(StreamReader(f, skip_magic=True).records)
            if not isinstance(footer, Footer):
                self._summary_problem = f"expected a footer at byte {end - MAGIC_SIZE - FOOTER_SIZE}"
                return None
            if footer.summary_start == 0:
                self._summary_problem = "file has no summary section (unindexed)"
                return None
            f.seek(footer.summary_start)
            summary = Summary()
            for record in StreamReader(f, skip_magic=True).records:
                if isinstance(record, Schema):
                    summary.schemas[record.id] = record
                elif isinstance(record, Channel):
                    summary.channels[record.id] = record
                elif isinstance(record, ChunkIndex):
                    summary.chunk_indexes.append(record)
                elif isinstance(record, Statistics):
                    summary.statistics = record
                elif isinstance(record, Footer):
                    break
                elif type(record).__name__ == "MetadataIndex":
                    summary.metadata_indexes.append(record)  # type: ignore[arg-type]
                elif type(record).__name__ == "AttachmentIndex":
                    summary.attachment_indexes.append(record)  # type: ignore[arg-type]
        except Exception as exc:  # damaged footer or summary: fall back to a sequential read
            self._summary_problem = f"summary section unreadable ({type(exc).__name__}: {exc})"
            self._summary_damaged = True
            return None
        if not summary.chunk_indexes:
            self._summary_problem = "summary has no chunk index"
            return None
        return summary

    # ------------------------------------------------------------ description
    @property
    def indexed(self) -> bool:
        """Whether the chunk index is used (False: sequential read)."""
        return self._summary is not None

    @property
    def time_span_ns(self) -> tuple[int, int] | None:
        """(first, last) message log time from the summary, without reading a chunk; None when the file has no
        chunk index (a window is then found by reading from the start) or no messages."""
        summary = self._summary
        if summary is None or not summary.chunk_indexes:
            return None
        if summary.statistics is not None and summary.statistics.message_count:
            return summary.statistics.message_start_time, summary.statistics.message_end_time
        return (min(c.message_start_time for c in summary.chunk_indexes),
                max(c.message_end_time for c in summary.chunk_indexes))

    @property
    def channels(self) -> dict[str, ChannelInfo]:
        """The channels: from the summary, else (a truncated or unindexed file) from a sequential scan of the
        file's Schema and Channel records; empty for a non-seekable stream before it is read."""
        if self._summary is not None and self._summary.channels:
            channels, schemas = self._summary.channels, self._summary.schemas
            counts = self._summary.statistics.channel_message_counts if self._summary.statistics else {}
        else:
            definitions = self._scan_definitions()
            if definitions is None:
                return {}
            channels, schemas, counts = definitions.channels, definitions.schemas, {}
        out: dict[str, ChannelInfo] = {}
        for channel in channels.values():
            info = self._channel_info(channel, schemas.get(channel.schema_id), counts.get(channel.id, 0))
            if info is not None:
                out[info.name] = info
        return out

    def _scan_definitions(self) -> Definitions | None:
        """Schemas, channels and metadata records of a file without a usable summary, or whose summary does not
        repeat the channels (optional in MCAP), cached; None for a stream. Definitions come before the messages
        that use them, so what a cut file delivers is here."""
        if self._stream is not None:
            return None
        if self._definitions is None:
            with open(self.path, "rb") as f:
                self._definitions = self._definitions_of(CountingReader(f))
        return self._definitions

    def _definitions_of(self, reader: CountingReader) -> Definitions:
        """One pass over the records (chunks decompressed only to find their Schema and Channel records);
        a damaged record is passed over as the sequential read does (:meth:`_resync`)."""
        found = Definitions()
        file_end = reader.seek(0, io.SEEK_END)
        position = MAGIC_SIZE
        while position + 9 <= file_end:
            reader.seek(position)
            opcode, length = _RECORD_HEADER.unpack(reader.read(9))
            end = position + 9 + length
            problem = ""
            if opcode == Opcode.HEADER and position == MAGIC_SIZE and end <= file_end:
                position = end
                continue
            if opcode not in _DATA_OPCODES:
                problem = f"unknown opcode 0x{opcode:02x}"
            elif end > file_end:
                problem = f"the record claims {length} bytes, the file ends {file_end - position - 9} bytes later"
            if opcode in (Opcode.DATA_END, Opcode.FOOTER) and not problem:
                break
            if not problem and opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.CHUNK, Opcode.METADATA):
                try:
                    stream = ReadDataStream(io.BytesIO(reader.read(length)))
                    if opcode == Opcode.SCHEMA:
                        schema = Schema.read(stream)
                        found.schemas[schema.id] = schema
                    elif opcode == Opcode.CHANNEL:
                        channel = Channel.read(stream)
                        found.channels[channel.id] = channel
                    elif opcode == Opcode.METADATA:
                        found.metadata.append((position, Metadata.read(stream)))
                    else:
                        for record in chunk_definitions(Chunk.read(stream)):
                            if isinstance(record, Schema):
                                found.schemas[record.id] = record
                            else:
                                found.channels[record.id] = record
                except Exception as exc:  # damaged bytes raise all kinds of errors
                    if opcode != Opcode.CHUNK:  # a damaged chunk is the iteration's to report
                        problem = f"{type(exc).__name__}: {exc}"
            if not problem:
                position = end
                continue
            resume = self._resync(reader, position + 1, found.channels)
            if resume is None:
                if end <= file_end or not self._summary_damaged:  # a cut file is the iteration's to report
                    found.damage.append((position, problem, None))
                break
            found.damage.append((position, problem, resume[0]))
            position = resume[0]
        return found

    def _channel_info(self, channel: Channel, schema: Schema | None, count: int) -> ChannelInfo | None:
        kind = self._kind(channel, schema)
        if kind is None:
            return None
        unit = channel.metadata.get("unit", "") if kind == "sample_block" else "counts"
        target = self.mapping.for_topic(channel.topic, channel.metadata, unit, schema.name if schema else "")
        if target is None:
            return None
        try:
            rate = float(channel.metadata.get("sample_rate_hz", 0) or 0)
        except ValueError:
            rate = 0.0
        return ChannelInfo(name=target.channel, unit=target.unit, sample_rate_hz=rate, role=target.role,
                           wheel=target.wheel, source_name=channel.topic, kind=kind,
                           description=channel.metadata.get("description", ""), message_count=count)

    @staticmethod
    def _kind(channel: Channel, schema: Schema | None) -> str | None:
        if schema is None or channel.message_encoding != "protobuf" or schema.encoding != "protobuf":
            return None
        if schema.name == SCHEMA_NAME:
            return "sample_block"
        if schema.name == RAW_AUDIO_SCHEMA:
            return "audio"
        return None

    def metadata(self) -> dict[str, dict[str, str]]:
        """The file's metadata records by name (``squealguard.run``, ``squealguard.wheel.front``, …).

        A record that cannot be read is left out with an ``Issue`` (kind ``metadata``) naming it and its
        byte offset; the report is then partial (also the report of every later iteration).
        """
        if self._metadata is None:
            self._metadata = {}
            for record in self._scan_records((Metadata,)):
                assert isinstance(record, Metadata)
                self._metadata[record.name] = dict(record.metadata)
            for problem in metadata_problems(self._metadata):
                self._record_problem("metadata", f"{self.name}: {problem}")
        return self._metadata

    def attachment(self, name: str) -> bytes | None:
        """The data of the first attachment called ``name`` (e.g. ``ground_truth.json``), None if absent."""
        for record in self._scan_records((Attachment,)):
            assert isinstance(record, Attachment)
            if record.name == name:
                return record.data
        return None

    def _record_problem(self, kind: str, message: str) -> None:
        """Damage found outside an iteration: kept, and put in every iteration's report."""
        if (kind, message) not in self._record_problems:
            self._record_problems.append((kind, message))
            self.report.error(kind, message)

    def _scan_records(self, kinds: tuple[type, ...]) -> Iterator[Any]:
        """Records of the given kinds, through the summary's indexes or a sequential scan."""
        if self._stream is not None:
            return
        what = "metadata" if Metadata in kinds else "attachment"
        with open(self.path, "rb") as f:
            reader = CountingReader(f)
            summary = self._summary
            if summary is not None:
                indexes = []
                if Metadata in kinds:
                    indexes += summary.metadata_indexes
                if Attachment in kinds:
                    indexes += summary.attachment_indexes
                for index in indexes:
                    try:
                        reader.seek(index.offset)
                        record = next(StreamReader(reader, skip_magic=True).records)
                        if not isinstance(record, kinds):
                            raise ValueError(f"found a {type(record).__name__} record")
                        if record.name != index.name:
                            raise ValueError(f"the record is called {record.name!r}")
                        parsed = _record_size(record)
                        if parsed is not None and parsed != index.length:
                            raise ValueError(f"its fields fill {parsed} bytes, the record and its index say "
                                             f"{index.length} (a damaged length inside the record)")
                    except Exception as exc:  # damaged bytes raise all kinds of errors
                        self._record_problem(what, f"{self.name}: {what} record {index.name!r} at byte offset "
                                                   f"{index.offset} ({index.length} bytes) cannot be read: "
                                                   f"{type(exc).__name__}: {exc}; it is left out")
                        continue
                    yield record
                return
            if Metadata in kinds:
                definitions = self._scan_definitions()
                assert definitions is not None
                for start, problem, resume in definitions.damage:
                    if resume is None:
                        self._record_problem(what, f"{self.name}: {what} records: cannot read the record at byte "
                                                   f"offset {start} ({problem}); {what} records after it are left "
                                                   f"out")
                    else:
                        self._record_problem(what, f"{self.name}: {what} records: cannot read the record at byte "
                                                   f"offset {start} ({problem}); {what} records in bytes "
                                                   f"{start}..{resume} are left out")
                for _, record in definitions.metadata:
                    yield record
                return
            start = 0
            try:
                records = StreamReader(reader, emit_chunks=True).records
                while True:
                    start = reader.tell()
                    record = next(records, None)
                    if record is None:
                        break
                    if isinstance(record, kinds):
                        yield record
            except Exception as exc:
                truncated = self._summary_damaged and isinstance(exc, EndOfFile)
                self._record_problem(what, f"{self.name}: {what} records: cannot read the record at byte offset "
                                           f"{start} ({type(exc).__name__}: {exc}); {what} records after it are "
                                           f"{'not in the file (truncated)' if truncated else 'left out'}")

    # --------------------------------------------------------------- decoding
    def _decoder(self, channel: Channel, schema: Schema | None, report: SourceReport
                 ) -> Callable[[Msg], SampleBlock | None] | None:
        """A function that turns a message of ``channel`` into a block (None: channel skipped)."""
        kind = self._kind(channel, schema)
        if kind is None:
            what = f"schema {schema.name!r} ({schema.encoding})" if schema else "no schema"
            report.note(f"{self.name}: topic {channel.topic} ({what}, encoding {channel.message_encoding}) is not "
                        f"sampled data; skipped")
            return None
        assert schema is not None
        try:
            cls = self._message_classes.get(schema.id) or _message_class(schema)
        except Exception as exc:
            if kind == "sample_block":
                report.warning("schema", f"{self.name}: schema {schema.name} (id {schema.id}) does not parse "
                                         f"({exc}); using squealguard's own definition")
                cls = SampleBlockMessage
            else:
                report.error("schema", f"{self.name}: schema {schema.name} (id {schema.id}) does not parse ({exc}); "
                                       f"topic {channel.topic} skipped")
                return None
        self._message_classes[schema.id] = cls
        if kind == "sample_block":
            return self._block_decoder(channel, cls, report)
        return lambda message: self._decode_audio(channel, cls, message, report)

    def _target(self, channel: Channel, unit: str, schema_name: str, report: SourceReport) -> Target | None:
        key = (channel.id, unit)
        if key in self._targets:
            return self._targets[key]
        target = self.mapping.for_topic(channel.topic, channel.metadata, unit, schema_name)
        if target is not None:
            if target.note:
                report.warning("calibration", f"{self.name}: {target.note}", target.channel)
            stats = report.channel(target.channel)
            stats.role, stats.wheel, stats.source_name = target.role, target.wheel, channel.topic
        self._targets[key] = target  # type: ignore[assignment]
        return target

    def _block_decoder(self, channel: Channel, cls: Any, report: SourceReport
                       ) -> Callable[[Msg], SampleBlock | None]:
        """Decoder of ``squealguard.SampleBlock`` messages (the hot path: keep it lean)."""
        default_unit = channel.metadata.get("unit", "")
        encodings = ENCODINGS
        source = self.name
        trusted = SampleBlock.trusted
        multiply = np.multiply
        frombuffer = np.frombuffer
        float64 = np.float64
        int16 = ENCODINGS[1]
        maximum, minimum = np.maximum.reduce, np.minimum.reduce
        cache: dict[str, Target | None] = {}
        # the accelerometers' range (the usual case) checked inline; other roles through sample_rate_problem
        low_rate, high_rate = FAST_RATE_RANGE_HZ
        checked_roles = ("hub_accel", "caliper_accel", "microphone")
        value_ranges = {role: spec.values for role, spec in ROLES.items()}

        def decode(message: Msg) -> SampleBlock | None:
            block = cls.FromString(message[3])
            dtype = encodings.get(block.encoding)
            data = block.data
            if dtype is None:
                raise ValueError(f"unknown encoding {block.encoding} (known: {', '.join(ENCODING_NAMES.values())})")
            if len(data) % dtype.itemsize:
                raise ValueError(f"{len(data)} data bytes are not a whole number of "
                                 f"{ENCODING_NAMES[block.encoding]} samples")
            raw = frombuffer(data, dtype)
            count = block.sample_count
            if count and raw.shape[0] != count:
                raise ValueError(f"sample_count says {count}, data holds {raw.shape[0]} samples")
            rate = block.sample_rate_hz
            unit = block.unit or default_unit
            target = cache.get(unit, False)
            if target is False:
                target = cache[unit] = self._target(channel, unit, SCHEMA_NAME, report)
            if target is None:
                return None
            if block.t0_ns > MAX_TIME_NS:
                raise RefusedBlock("timestamp", f"{target.channel}: t0_ns {block.t0_ns} is beyond year 2262 "
                                                f"(int64 ns since the epoch); block dropped")
            if not low_rate <= rate <= high_rate or target.role not in checked_roles:
                problem = sample_rate_problem(rate, target.role)
                if problem is not None:
                    raise RefusedBlock("sample-rate", f"{target.channel}: {problem}; block dropped")
            scale = block.scale or 1.0
            offset = block.offset
            gain, bias = target.gain * scale, target.gain * offset + target.bias
            if gain == 1.0 and bias == 0.0 and dtype == float64:
                samples = raw
            else:
                samples = multiply(raw, gain, dtype=float64)
                if bias:
                    samples += bias
            degraded = ()
            if raw.shape[0]:
                if dtype is int16:
                    raw_max, raw_min = int(maximum(raw)), int(minimum(raw))
                    if raw_max == 32767 or raw_min == -32768:
                        degraded = CLIPPED  # a saturated INT16 reading (docs/recording-format.md)
                    ends = (raw_min * gain + bias, raw_max * gain + bias)
                    low, high = min(ends), max(ends)
                    if math.isnan(ends[0]) or math.isnan(ends[1]):
                        low = high = math.nan
                else:
                    low, high = float(minimum(samples)), float(maximum(samples))  # NaN if any sample is
                values_low, values_high = value_ranges.get(target.role, ANY_VALUES)
                if not (values_low <= low and high <= values_high):
                    degraded += suspect_values(samples, target.channel, target.role, (values_low, values_high),
                                               f"block {block.sequence} at {format_time_ns(block.t0_ns)}", report,
                                               source)
            return trusted(target.channel, target.unit, block.t0_ns, rate, samples, block.sequence, source, degraded)

        return decode

    def _decode_audio(self, channel: Channel, cls: Any, message: Msg, report: SourceReport) -> SampleBlock | None:
        audio = cls.FromString(message[3])
        if audio.format != "pcm-s16":
            raise ValueError(f"audio format {audio.format!r} not supported (expected 'pcm-s16')")
        n_channels = max(int(audio.number_of_channels), 1)
        problem = sample_rate_problem(float(audio.sample_rate), "microphone")
        if problem is not None:
            raise RefusedBlock("sample-rate", f"{channel.topic}: {problem}; block dropped")
        if len(audio.data) % (2 * n_channels):
            raise ValueError(f"{len(audio.data)} bytes are not whole frames of {n_channels} int16 channels")
        target = self._target(channel, "counts", RAW_AUDIO_SCHEMA, report)
        if target is None:
            return None
        which = target.rule.audio_channel if target.rule is not None else 0
        if which >= n_channels:
            raise ValueError(f"mapping asks for audio channel {which}, the message has {n_channels}")
        raw = np.frombuffer(audio.data, "<i2").reshape(-1, n_channels)[:, which]
        if audio.HasField("timestamp"):
            t0_ns = audio.timestamp.seconds * NS_PER_S + audio.timestamp.nanos
        else:
            t0_ns = message[0]
        sequence = message[2] or self._audio_sequence.get(channel.id, 0)
        self._audio_sequence[channel.id] = sequence + 1
        return SampleBlock(target.channel, target.unit, t0_ns, float(audio.sample_rate), target.apply(raw),
                           sequence, self.name)

    # -------------------------------------------------------------- iteration
    def _items(self, report: SourceReport) -> Iterator[StreamItem]:
        self._targets.clear()
        self._audio_sequence.clear()
        for kind, message in self._record_problems:
            report.error(kind, message)
        checker = StreamChecker(report, self.name)
        if self._stream is not None:
            reader = CountingReader(self._stream)
            if reader.seekable():
                self._summary = self._read_summary(reader)
                reader.seek(0)
            yield from self._iter_file(reader, report, checker)
            self.bytes_read = reader.bytes_read
            return
        with open(self.path, "rb") as f:
            reader = CountingReader(f)
            yield from self._iter_file(reader, report, checker)
            self.bytes_read = reader.bytes_read

    def _iter_file(self, reader: CountingReader, report: SourceReport, checker: StreamChecker) -> Iterator[StreamItem]:
        if self._summary is not None:
            report.note(f"{self.name}: read through the chunk index ({len(self._summary.chunk_indexes)} chunks)")
            items = self._iter_indexed(reader, self._summary, report, checker)
        else:
            if self._summary_damaged:
                report.warning("no-summary", f"{self.name}: {self._summary_problem}; reading sequentially")
            elif self._summary_problem:
                report.note(f"{self.name}: {self._summary_problem}; read sequentially")
            items = self._iter_sequential(reader, report, checker)
        yield from items
        yield from checker.finish()

    def _deliver(self, messages: list[Msg], where: str, channels: dict[int, Channel],
                 schemas: dict[int, Schema], decoders: dict[int, Any], window: TimeWindow,
                 report: SourceReport, checker: StreamChecker) -> Iterator[StreamItem]:
        """Blocks of ``messages`` (one chunk, in log-time order) that the window keeps."""
        start, end = window.start_ns, window.end_ns
        check = checker.block
        tag = f" ({where})"
        for message in messages:
            decode = decoders.get(message[1], _UNKNOWN)
            if decode is _UNKNOWN:
                channel = channels.get(message[1])
                if channel is None:
                    report.error("bad-message", f"{self.name}: {where}: message for channel id {message[1]} "
                                                f"whose Channel record was not read (damaged?); skipped")
                    continue
                decode = decoders[message[1]] = self._decoder(channel, schemas.get(channel.schema_id),
                                                                      report)
            if decode is None:
                continue
            try:
                block = decode(message)
            except Exception as exc:  # a damaged message: skip it, the checker marks the gap
                topic = channels[message[1]].topic
                kind = exc.kind if isinstance(exc, RefusedBlock) else "bad-message"
                report.error(kind, f"{self.name}: {where}: message {message[2]} of {topic} at "
                                   f"{format_time_ns(message[0])}: {exc}; skipped", topic)
                continue
            if block is None:
                continue
            t0 = block.t0_ns
            if (start is not None and t0 < start) or (end is not None and t0 >= end):
                continue
            yield from check(block, tag)

    def _window(self, first_ns: int | None) -> TimeWindow:
        window = self.window.resolve(first_ns)
        self.report.window_ns = (window.start_ns, window.end_ns)
        return window

    def _iter_indexed(self, reader: CountingReader, summary: Summary, report: SourceReport,
                      checker: StreamChecker) -> Iterator[StreamItem]:
        first = summary.statistics.message_start_time if summary.statistics else \
            min(c.message_start_time for c in summary.chunk_indexes)
        window = self._window(first)
        chunks = sorted(enumerate(summary.chunk_indexes), key=lambda e: (e[1].message_start_time,
                                                                          e[1].chunk_start_offset))
        chunks = [(number, index) for number, index in chunks
                  if (window.start_ns is None or index.message_end_time >= window.start_ns)
                  and (window.end_ns is None or index.message_start_time < window.end_ns)]
        decoders: dict[int, Any] = {}
        heap: list[tuple[int, int, Msg, str]] = []
        order = 0
        position = 0
        channels, schemas = summary.channels, summary.schemas

        def load(number: int, index: ChunkIndex) -> tuple[list[Msg], str]:
            return (self._read_chunk(reader, number, index, summary, report, checker),
                    f"chunk {number} at byte {index.chunk_start_offset}")

        while position < len(chunks) or heap:
            if not heap:
                number, index = chunks[position]
                position += 1
                messages, where = load(number, index)
                if not messages:
                    continue
                if position >= len(chunks) or chunks[position][1].message_start_time >= messages[-1][0]:
                    # the next chunk starts after this one: no merge needed (the usual case)
                    yield from self._deliver(messages, where, channels, schemas, decoders, window, report, checker)
                    continue
                for message in messages:
                    heapq.heappush(heap, (message[0], order, message, where))
                    order += 1
                continue
            while position < len(chunks) and chunks[position][1].message_start_time <= heap[0][0]:
                number, index = chunks[position]
                position += 1
                messages, where = load(number, index)
                for message in messages:
                    heapq.heappush(heap, (message[0], order, message, where))
                    order += 1
            _, _, message, where = heapq.heappop(heap)
            yield from self._deliver([message], where, channels, schemas, decoders, window, report, checker)

    def _read_chunk(self, reader: CountingReader, number: int, index: ChunkIndex, summary: Summary,
                    report: SourceReport, checker: StreamChecker) -> list[Msg]:
        """Messages of one chunk in log-time order; [] (with an issue and gaps) if it is damaged."""
        try:
            reader.seek(index.chunk_start_offset)
            stream = ReadDataStream(reader)  # type: ignore[arg-type]
            opcode = stream.read1()
            length = stream.read8()
            if opcode != Opcode.CHUNK:
                raise ValueError(f"expected a chunk record (opcode 0x{Opcode.CHUNK:02x}), found opcode 0x{opcode:02x}")
            if length != index.chunk_length - 9:
                raise ValueError(f"chunk record is {length} bytes, the index says {index.chunk_length - 9}")
            chunk = Chunk.read(stream)
            if len(chunk.data) != index.compressed_size:
                raise ValueError(f"{len(chunk.data)} bytes of chunk data, expected {index.compressed_size} "
                                 f"(file truncated?)")
            records = chunk_records(chunk, validate_crc=self.validate_crcs)
        except Exception as exc:  # damaged bytes raise all kinds of errors; the chunk is skipped
            reason = f"corrupt chunk {number} at byte {index.chunk_start_offset}"
            report.error("corrupt-chunk",
                         f"{self.name}: chunk {number} at byte offset {index.chunk_start_offset} "
                         f"({index.chunk_length} bytes, messages {format_time_ns(index.message_start_time)} .. "
                         f"{format_time_ns(index.message_end_time)}) cannot be read: {type(exc).__name__}: {exc}; "
                         f"chunk skipped, later chunks are read")
            channel_ids = list(index.message_index_offsets) or list(summary.channels)
            for channel_id in channel_ids:
                channel = summary.channels.get(channel_id)
                if channel is None:
                    continue
                info = self._channel_info(channel, summary.schemas.get(channel.schema_id), 0)
                if info is not None:
                    checker.mark_damage(info.name, reason, index.message_end_time)
            return []
        messages = []
        for record in records:
            if type(record) is tuple:
                messages.append(record)
            elif isinstance(record, Schema):  # a summary need not repeat the schemas and channels
                summary.schemas.setdefault(record.id, record)
            else:
                summary.channels.setdefault(record.id, record)
        messages.sort(key=itemgetter(0))
        return messages

    def _iter_sequential(self, reader: CountingReader, report: SourceReport,
                         checker: StreamChecker) -> Iterator[StreamItem]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        decoders: dict[int, Any] = {}
        window: TimeWindow | None = None if self.window.relative else self._window(None)
        if not self.window.is_open:
            report.note(f"{self.name}: no chunk index: the time window is found by reading sequentially")
        records = StreamReader(reader, emit_chunks=True).records  # type: ignore[arg-type]
        number = 0
        last_time: int | None = None
        while True:
            start = reader.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            except EndOfFile as exc:
                resume = self._resync(reader, start + 1, channels) if reader.seekable() else None
                if resume is not None:  # a damaged length, not the end of the file: go on after it
                    offset, kind = resume
                    report.error("corrupt-record", f"{self.name}: the record at byte offset {start} claims more "
                                                   f"bytes than the file has ({exc or 'end of file'}); bytes "
                                                   f"{start}..{offset} skipped, reading resumes at the {kind} "
                                                   f"record at byte {offset}")
                    for channel in channels.values():
                        info = self._channel_info(channel, schemas.get(channel.schema_id), 0)
                        if info is not None:
                            checker.mark_damage(info.name, f"damaged record at byte {start} (bytes "
                                                           f"{start}..{offset} skipped)", last_time or 0)
                    reader.seek(offset)
                    records = StreamReader(reader, skip_magic=True, emit_chunks=True).records  # type: ignore
                    continue
                reader.seek(0, io.SEEK_END) if reader.seekable() else None
                end = reader.tell()
                lost_until = self._truncated_chunk_end(reader, start)
                lost = f" (a chunk with messages up to {format_time_ns(lost_until)})" if lost_until else ""
                report.error("truncated", f"{self.name}: file ends at byte {end} inside the record that starts at "
                                          f"byte {start}{lost} (truncated; no footer); what was read before is "
                                          f"delivered")
                for channel in channels.values():
                    info = self._channel_info(channel, schemas.get(channel.schema_id), 0)
                    if info is not None:
                        checker.mark_damage(info.name, f"file truncated at byte {end}",
                                            lost_until or last_time or 0)
                break
            except Exception as exc:
                resume = self._resync(reader, start + 1, channels) if reader.seekable() else None
                if resume is None:
                    report.error("corrupt-record", f"{self.name}: cannot read the record at byte offset {start}: "
                                                   f"{type(exc).__name__}: {exc}; no readable record after it, "
                                                   f"reading stops here, what was read before is delivered")
                    break
                offset, kind = resume
                report.error("corrupt-record", f"{self.name}: cannot read the record at byte offset {start}: "
                                               f"{type(exc).__name__}: {exc}; bytes {start}..{offset} skipped, "
                                               f"reading resumes at the {kind} record at byte {offset}")
                for channel in channels.values():
                    info = self._channel_info(channel, schemas.get(channel.schema_id), 0)
                    if info is not None:
                        checker.mark_damage(info.name, f"damaged record at byte {start} (bytes {start}..{offset} "
                                                       f"skipped)", last_time or 0)
                reader.seek(offset)
                records = StreamReader(reader, skip_magic=True, emit_chunks=True).records  # type: ignore[arg-type]
                continue
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Chunk):
                where = f"chunk {number} at byte {start}"
                try:
                    inner = chunk_records(record, validate_crc=self.validate_crcs)
                except Exception as exc:
                    report.error("corrupt-chunk",
                                 f"{self.name}: chunk {number} at byte offset {start} (messages "
                                 f"{format_time_ns(record.message_start_time)} .. "
                                 f"{format_time_ns(record.message_end_time)}) cannot be read: "
                                 f"{type(exc).__name__}: {exc}; chunk skipped")
                    for channel in channels.values():
                        info = self._channel_info(channel, schemas.get(channel.schema_id), 0)
                        if info is not None:
                            checker.mark_damage(info.name, f"corrupt chunk {number} at byte {start}",
                                                record.message_end_time)
                    number += 1
                    continue
                number += 1
                messages = []
                for item in inner:
                    if isinstance(item, Schema):
                        schemas[item.id] = item
                    elif isinstance(item, Channel):
                        channels[item.id] = item
                    elif type(item) is tuple:
                        messages.append(item)
                messages.sort(key=itemgetter(0))
                if messages:
                    if window is None:
                        window = self._window(messages[0][0])
                    last_time = messages[-1][0]
                    yield from self._deliver(messages, where, channels, schemas, decoders, window, report, checker)
            elif isinstance(record, Message):
                if window is None:
                    window = self._window(record.log_time)
                last_time = record.log_time
                message = (record.log_time, record.channel_id, record.sequence, record.data)
                yield from self._deliver([message], f"message at byte {start}", channels, schemas, decoders,
                                         window, report, checker)
            elif isinstance(record, DataEnd | Footer):
                continue

    def _resync(self, reader: CountingReader, position: int, channels: dict[int, Channel]
                ) -> tuple[int, str] | None:
        """The next readable record at or after ``position``: (byte offset, record kind), None if there is none.

        A candidate must have a known data-section opcode and a length that fits in the file; a chunk
        must also decompress and pass its CRC, a message must belong to a channel already read, and any
        other record must parse and be followed by a plausible record header.
        """
        try:
            file_end = reader.seek(0, io.SEEK_END)
            window = 1 << 20
            while position < file_end - 9:
                reader.seek(position)
                data = reader.read(window + 9)
                for match in _RESYNC_OPCODES.finditer(data, 0, max(len(data) - 9, 0) + 1):
                    offset = position + match.start()
                    kind = self._record_at(reader, offset, file_end, channels)
                    if kind is not None:
                        return offset, kind
                position += window
        except OSError:
            return None
        return None

    @staticmethod
    def _record_at(reader: CountingReader, offset: int, file_end: int, channels: dict[int, Channel]) -> str | None:
        """Kind of a plausible, readable record at ``offset`` (see :meth:`_resync`), else None."""
        reader.seek(offset)
        head = reader.read(9)
        if len(head) < 9:
            return None
        opcode, length = _RECORD_HEADER.unpack(head)
        end = offset + 9 + length
        if end > file_end:
            return None
        if opcode == Opcode.MESSAGE:
            if length < 22 or end + 9 > file_end:
                return None
            channel_id = int.from_bytes(reader.read(2), "little")
            if channel_id not in channels:
                return None
        elif length > 64 * 1024 * 1024 and opcode != Opcode.CHUNK:
            return None
        try:
            reader.seek(offset)
            record = next(StreamReader(reader, skip_magic=True, emit_chunks=True).records)  # type: ignore[arg-type]
            if isinstance(record, Chunk):
                chunk_records(record)
                if record.uncompressed_crc == 0 and not record.data:
                    return None
                return "chunk"
            if end + 9 <= file_end:  # a record is followed by another one (or the footer)
                reader.seek(end)
                following, following_length = _RECORD_HEADER.unpack(reader.read(9))
                if following not in _DATA_OPCODES or end + 9 + following_length > file_end:
                    return None
            elif not isinstance(record, DataEnd | Footer):
                return None
        except Exception:  # not a record after all
            return None
        return type(record).__name__.lower()

    @staticmethod
    def _truncated_chunk_end(reader: CountingReader, start: int) -> int | None:
        """``message_end_time`` of a chunk cut short at ``start`` (None if not a chunk or unreadable)."""
        if not reader.seekable():
            return None
        try:
            reader.seek(start)
            head = reader.read(9 + 16)
            if len(head) < 25 or head[0] != Opcode.CHUNK:
                return None
            return int.from_bytes(head[17:25], "little")
        except OSError:
            return None


def open_mcap(path: str | Path, **options: Any) -> McapSource:
    """Opener registered as format ``mcap``."""
    options.pop("dbc", None)
    return McapSource(path, **options)


# ------------------------------------------------------------------ writing
#: Uncompressed chunk size of written recordings (zstd chunks of about this size, one index entry each).
MCAP_CHUNK_BYTES = 1024 * 1024


class McapWriter:
    """The squealguard recording format written: the counterpart of :class:`McapSource`.

    One ``squealguard.SampleBlock`` channel per signal (topic ``/<wheel>/<role>``,
    channel metadata :data:`~squealguard.ingest.schema.CHANNEL_METADATA_KEYS`),
    zstd chunks with a chunk index, metadata records and attachments. A context
    manager; :meth:`finish` writes the summary and the footer.

    Parameters
    ----------
    stream
        Binary file to write to (left open).
    library
        Name of the writing program, stored in the header.
    chunk_size
        Uncompressed bytes per chunk.
    """

    def __init__(self, stream: IO[bytes], library: str, chunk_size: int = MCAP_CHUNK_BYTES) -> None:
        self._writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=library)
        self._schema_id = self._writer.register_schema(name=SCHEMA_NAME, encoding="protobuf",
                                                       data=FILE_DESCRIPTOR_SET)
        self._channels: dict[int, tuple[float, float, float, str, int, np.dtype]] = {}

    def add_channel(self, wheel: str, role: str, *, unit: str, sample_rate_hz: float, scale: float, offset: float,
                    dtype: np.dtype | str, description: str) -> int:
        """Register the sample-block channel of a signal; returns its channel id.

        Raises
        ------
        ValueError
            If ``dtype`` has no ``SampleBlock`` encoding.
        """
        encoding = encoding_for(np.dtype(dtype))
        metadata = {"role": role, "wheel": wheel, "unit": unit, "sample_rate_hz": repr(float(sample_rate_hz)),
                    "scale": repr(float(scale)), "offset": repr(float(offset)), "encoding": ENCODING_NAMES[encoding],
                    "description": description}
        assert tuple(metadata) == CHANNEL_METADATA_KEYS
        channel_id = self._writer.register_channel(topic=topic_for(wheel, role), message_encoding="protobuf",
                                                   schema_id=self._schema_id, metadata=metadata)
        self._channels[channel_id] = (float(sample_rate_hz), float(scale), float(offset), unit, encoding,
                                      ENCODINGS[encoding])
        return channel_id

    def add_blocks(self, blocks: Iterable[tuple[int, int, int, np.ndarray]]) -> None:
        """Write blocks given as (channel id, sequence, t0_ns, raw samples), in (t0, channel) order.

        ``raw`` holds the samples in the channel's encoding; physical value = raw · scale + offset.
        """
        for channel_id, sequence, t0_ns, raw in sorted(blocks, key=lambda b: (b[2], b[0])):
            rate, scale, offset, unit, encoding, dtype = self._channels[channel_id]
            message = SampleBlockMessage(
                t0_ns=t0_ns, sample_rate_hz=rate, sequence=sequence, unit=unit, scale=scale, offset=offset,
                encoding=encoding, sample_count=int(raw.size), data=np.ascontiguousarray(raw, dtype=dtype).tobytes())
            self._writer.add_message(channel_id=channel_id, log_time=t0_ns, publish_time=t0_ns, sequence=sequence,
                                     data=message.SerializeToString())

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (``squealguard.run``, ``squealguard.vehicle``, ``squealguard.wheel.<wheel>``)."""
        self._writer.add_metadata(name, data)

    def add_attachment(self, name: str, data: bytes, media_type: str, log_time_ns: int) -> None:
        """An attachment such as ``ground_truth.json`` (read back with :meth:`McapSource.attachment`)."""
        self._writer.add_attachment(create_time=0, log_time=log_time_ns, name=name, media_type=media_type, data=data)

    def finish(self) -> None:
        self._writer.finish()

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.finish()


__all__ = ["MCAP_CHUNK_BYTES", "MCAP_MAGIC", "CountingReader", "McapSource", "McapWriter", "open_mcap"]
