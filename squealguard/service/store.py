"""The event store: every event, twist estimate and damage increment, durably.

SQLite in WAL mode, one commit per event, written before any sink publishes
the event. A recording is identified by a fingerprint of its content and its
vehicle (``squealguard.service.identity.recording_id``), so a replay of the same
file finds its earlier run: its events are replaced, never added twice, and the
wheel's cumulative damage is the sum over the stored closed events.

The same physical drive stored from two files (the MCAP and the BLF of one test,
a re-export) is recognised by :meth:`EventStore.identify_drive` (same vehicle and
wheel id, overlapping time, the same samples) and counted once: the later one gets
``recordings.duplicate_of`` (the recording counted instead); its events stay in
the store but every reader of a wheel's life (:meth:`EventStore.wheel_damage`,
:meth:`EventStore.wheels`, :meth:`EventStore.events`,
:meth:`EventStore.recording_stats`) leaves them out unless asked to include them.
The rules: ``docs/identity.md``. A run that died (SIGKILL, power loss) leaves its recording in
state ``running`` with the process id; the next open reports it as
``interrupted`` and its partial events stay visible, marked as such.

A run during which a sink (Zenoh, Rerun) failed keeps its status (``complete``
or ``partial``: the stored events are all there) but is never plain: its
``detail`` says ``sink zenoh failed in on_block: …`` and ``sink_errors`` holds the
failures as JSON (:attr:`RecordingRow.sink_failed`, :attr:`RecordingRow.status_text`).

The store is never silently recreated: a file that is not a squealguard store,
is corrupt or is locked gives a clear error. Every SQLite failure of a public method
becomes one :class:`StoreError` line naming the store file and what to do (disk full,
read-only, locked, damaged: docs/faults.md); a write that fails is rolled back whole.
A store that cannot be written (a read-only file, directory or mount) is opened read-only
by the reading commands (``create=False``). A new store is created in one transaction
under SQLite's write lock, so that a second writer arriving meanwhile waits for it
instead of finding a file without tables.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import os
import socket
import sqlite3
import struct
import sys
import time
from array import array
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar
from urllib.request import pathname2url

import numpy as np

from squealguard.detectors.events import Event
from squealguard.errors import InputError
from squealguard.service.identity import (
    MIN_OVERLAP_FRACTION,
    SKETCH_MIN_POINTS,
    SameDrive,
    compare_sketches,
    overlap_ns,
    same_samples,
)
from squealguard.service.identity import recording_id as _recording_id
from squealguard.service.life_summary import LIFE_SUMMARY_VERSION, LifeSummary, StaleSummaryError, summarise
from squealguard.sinks.guard import SinkFailure

#: 2: recording ids hash content and vehicle; ``recordings`` has ``content_id``, ``start_ns``, ``end_ns``,
#: ``duplicate_of`` and ``sketch``.
#: 3: a squeal's time series live in ``event_tracks`` (the payload keeps a null in their place), a summary of each
#: recording's life per wheel in ``life_summaries``, ``recordings.event_count``; indices for the commands' queries.
#: Older stores are migrated in place when opened writable (:meth:`EventStore._migrate`); older squealguard
#: versions refuse a newer store (they would count duplicate drives twice, or miss the tracks).
SCHEMA_VERSION = 3
#: File name of the default store, in the user's data directory (:func:`default_store_path`).
DEFAULT_STORE_NAME = "events.db"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS recordings (
    recording_id TEXT PRIMARY KEY,
    path TEXT NOT NULL,
    size_bytes INTEGER,
    vehicle TEXT,
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'partial', 'interrupted')),
    detail TEXT,
    pid INTEGER,
    host TEXT,
    started_utc TEXT NOT NULL,
    finished_utc TEXT,
    sink_errors TEXT,
    content_id TEXT,
    start_ns INTEGER,
    end_ns INTEGER,
    duplicate_of TEXT,
    sketch TEXT,
    event_count INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS events (
    event_id TEXT PRIMARY KEY,
    recording_id TEXT NOT NULL REFERENCES recordings(recording_id),
    kind TEXT NOT NULL,
    wheel TEXT NOT NULL,
    wheel_id TEXT,
    start_ns INTEGER NOT NULL,
    end_ns INTEGER,
    resonant INTEGER,
    damage REAL,
    payload TEXT NOT NULL
);
"""
#: Schema version 3: the tables and indices added to a version 2 store (also part of a new store).
_SCHEMA_3 = """
CREATE TABLE IF NOT EXISTS event_tracks (
    event_id TEXT PRIMARY KEY,
    tracks TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS life_summaries (
    recording_id TEXT NOT NULL,
    wheel_id TEXT NOT NULL,
    events INTEGER NOT NULL,
    squeal_events INTEGER NOT NULL,
    damage REAL NOT NULL,
    unknown_damage_events INTEGER NOT NULL,
    life TEXT NOT NULL,
    PRIMARY KEY (wheel_id, recording_id)
);
CREATE INDEX IF NOT EXISTS life_by_recording ON life_summaries (recording_id);
CREATE INDEX IF NOT EXISTS events_by_wheel_time ON events (wheel_id, start_ns, event_id);
CREATE INDEX IF NOT EXISTS events_by_recording_wheel ON events (recording_id, wheel_id, start_ns);
CREATE INDEX IF NOT EXISTS events_by_time ON events (start_ns, event_id);
CREATE INDEX IF NOT EXISTS recordings_by_vehicle ON recordings (vehicle, start_ns);
CREATE INDEX IF NOT EXISTS recordings_duplicates ON recordings (duplicate_of) WHERE duplicate_of IS NOT NULL;
"""
#: Indices of earlier versions that version 3 replaces: ``events_by_wheel_time`` and ``events_by_recording_wheel``
#: begin with ``events_by_wheel`` and ``events_by_recording``; ``events_risk`` (the risk's payload fields) is no
#: longer read: the risk reads ``life_summaries``.
_OLD_INDICES = ("events_by_wheel", "events_by_recording", "events_risk")
#: Rows per transaction when a version 2 store's tracks are moved (:meth:`EventStore._move_tracks`).
_MIGRATION_CHUNK = 2000

#: Per recording and wheel: how many brake applications the run saw (the denominator of the noise
#: occurrence in ``squealguard report`` and of the damage rate per application), how much data it read
#: and from when (the recording's first timestamp, ns since the epoch), and the distance covered by the
#: wheel speed (km, NULL without a wheel speed channel: the damage rate per km). Written by every run
#: (the pipeline, the batch coordinator). Added without a schema version change: created when first
#: written (``CREATE TABLE IF NOT EXISTS``), absent in older stores; ``distance_km`` is added to an older
#: table when first written (``ALTER TABLE``).
_STATS_SCHEMA = """
CREATE TABLE IF NOT EXISTS recording_stats (
    recording_id TEXT NOT NULL REFERENCES recordings(recording_id),
    wheel TEXT NOT NULL,
    wheel_id TEXT,
    brake_applications INTEGER NOT NULL,
    data_seconds REAL,
    start_ns INTEGER,
    distance_km REAL,
    PRIMARY KEY (recording_id, wheel)
)
"""
_STATS_INDEX = "CREATE INDEX IF NOT EXISTS recording_stats_by_wheel ON recording_stats (wheel_id)"
_STATS_DISTANCE_COLUMN = "ALTER TABLE recording_stats ADD COLUMN distance_km REAL"
#: Per recording and wheel, every brake application the run saw with its brake state (mean pressure, speed at
#: its start and end, mean disc temperature): the denominators of ``squealguard report``'s occurrence per
#: brake-application class (drag/deceleration × cold/warm/hot, docs/report.md). Written at the end of a run
#: (the pipeline, the batch coordinator); additive like ``recording_stats`` (absent in older stores: the
#: report then gives only the absolute occurrence per class).
_APPLICATIONS_SCHEMA = """
CREATE TABLE IF NOT EXISTS brake_applications (
    recording_id TEXT NOT NULL REFERENCES recordings(recording_id),
    wheel TEXT NOT NULL,
    idx INTEGER NOT NULL,
    start_ns INTEGER,
    end_ns INTEGER,
    pressure_mean_bar REAL,
    speed_start_kmh REAL,
    speed_end_kmh REAL,
    temperature_mean_c REAL,
    PRIMARY KEY (recording_id, wheel, idx)
)
"""
_APPLICATION_KEYS = ("start_ns", "end_ns", "pressure_mean_bar", "speed_start_kmh", "speed_end_kmh",
                     "temperature_mean_c")


#: ``recordings.sink_errors``: JSON list of the run's sink failures (``SinkFailure.to_dict``), NULL if none.
#: Added without a schema version change: older stores get the column when first opened (``ALTER TABLE``);
#: older squealguard versions name the columns they read and write, and ignore it.
_SINK_ERRORS_COLUMN = "ALTER TABLE recordings ADD COLUMN sink_errors TEXT"
#: Columns of ``recordings`` added by schema version 2 (``ALTER TABLE`` on a version 1 store): the content
#: fingerprint, the span of the data read (ns since the epoch), the recording counted instead of this one when
#: both are the same drive (NULL: this one counts) and the sample sketch (``identity.SampleSketch``, JSON).
_IDENTITY_COLUMNS = {"content_id": "TEXT", "start_ns": "INTEGER", "end_ns": "INTEGER", "duplicate_of": "TEXT",
                     "sketch": "TEXT"}
#: SQL condition: the event's (or stats row's) recording counts towards a wheel's life (it is no duplicate).
_COUNTED = "recording_id NOT IN (SELECT recording_id FROM recordings WHERE duplicate_of IS NOT NULL)"
#: The payload fields a wheel's risk needs besides the columns (:meth:`EventStore.risk_events`), as SQL.
#: ``json_valid`` first: a damaged payload (docs/faults.md) is NULL there, not an SQLite error that would stop
#: every write and delete of its row and the creation of the index.
_RISK_FIELDS = tuple(f"CASE WHEN json_valid(payload) THEN json_extract(payload, '$.data.{key}') END"
                     for key in ("damage_by_sn_curve", "damage_unknown_reason", "twin_notes", "twist_source",
                                 "twist_measured_rad"))
#: The payload keys that hold a squeal's time series (``[[t_s, value], …]``, ≈ 80 % of a squeal's record): stored
#: in ``event_tracks`` (one JSON object per event), a null in their place in the payload; left out by
#: ``events(tracks=False)``.
_TRACK_KEYS = ("frequency_track", "twist_track")


log = logging.getLogger(__name__)


class StoreError(InputError):
    """The event store cannot be used (locked, corrupt, not a store, full, read-only)."""


#: Largest time the store keeps (ns since the epoch): SQLite integers are 64-bit signed; a time past
#: 2262 is a damaged input, never a drive.
MAX_TIME_NS = 2**63 - 1
#: SQL condition: an event's ``damage`` column holds a number (a damaged store may hold text there).
_NUMERIC_DAMAGE = "typeof(damage) IN ('real', 'integer')"
#: Stores up to this size are checked whole (``PRAGMA quick_check``) when opened; larger ones where they are read.
QUICK_CHECK_MAX_BYTES = 128 * 1024 * 1024
#: ``detail`` of a run whose process died (found ``running`` with a dead process id).
INTERRUPTED_DETAIL = "the run stopped before the end (killed or crashed); its events so far are kept"
#: What a public method was doing, for its error message (default: ``in NAME()``).
_DOING = {"begin_recording": "starting a run", "write_event": "writing an event", "write_events": "writing events",
          "finish_recording": "finishing a run", "identify_drive": "recording the run's span",
          "write_recording_stats": "writing the run's statistics", "events": "reading events",
          "recordings": "reading recordings", "risk_events": "reading a wheel's events",
          "wheel_damage": "reading a wheel's damage", "wheels": "reading the wheels"}


def store_error(path: Path, exc: BaseException, doing: str = "", timeout_s: float | None = None) -> StoreError:
    """One line for an SQLite failure of the store at ``path``: what happened and what to do."""
    text = str(exc) or type(exc).__name__
    low = text.lower()
    where = f" while {doing}" if doing else ""
    if isinstance(exc, OverflowError):
        return StoreError(f"{path}: a value too large for the store{where} ({text}): a damaged input; nothing of it "
                          "was written")
    if "full" in low:  # SQLITE_FULL: "database or disk is full"
        return StoreError(f"{path}: the disk is full{where} ({text}); the store is consistent (the unfinished write "
                          "was rolled back, what was stored before is kept): free space, then run again")
    if "readonly" in low or "read-only" in low:
        return StoreError(f"{path}: the event store is read-only{where} ({text}): make the file and its directory "
                          "writable, or give another --store (events, wheel and report can still read it)")
    if "locked" in low or "busy" in low:
        waited = "" if timeout_s is None else f", waited {timeout_s:g} s"
        return StoreError(f"{path}: the event store is locked by another process{where} ({text}{waited}): "
                          "wait for the other writer to finish, or give another --store")
    if "not a database" in low:
        return StoreError(f"{path}: not a usable event store ({text}); it was left untouched")
    if "malformed" in low or "corrupt" in low:
        return StoreError(f"{path}: the event store is damaged ({text}); it was left untouched; recover what it "
                          f"holds with: sqlite3 {path} .recover | sqlite3 {path.with_suffix('.recovered.db')}")
    if "unable to open" in low:
        return StoreError(f"{path}: cannot open the event store ({text}): check that the file and its directory "
                          "exist and are readable")
    if "disk i/o" in low:
        return StoreError(f"{path}: input/output error on the event store{where} ({text}): check the disk or mount")
    return StoreError(f"{path}: the event store failed{where}: {type(exc).__name__}: {text}")


_F = TypeVar("_F", bound=Callable[..., Any])


def _translated(method: _F) -> _F:
    """``method`` with every SQLite failure (and an integer SQLite cannot hold) raised as a :class:`StoreError`."""
    doing = _DOING.get(method.__name__, f"in {method.__name__}()")

    @functools.wraps(method)
    def wrapper(self: EventStore, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except (sqlite3.Error, OverflowError) as exc:
            raise store_error(self.path, exc, doing, self.timeout_s) from None

    return wrapper  # type: ignore[return-value]


def _translate_public_methods(cls: type) -> type:
    """Every public method of ``cls`` through :func:`_translated` (also the ones added later)."""
    for name, value in list(vars(cls).items()):
        if callable(value) and not name.startswith("_") and not isinstance(value, staticmethod | classmethod):
            setattr(cls, name, _translated(value))
    return cls


def time_ns_or_none(value: Any, what: str, path: Path | str = "") -> int | None:
    """``value`` as a time the store can keep (an int in 0 … :data:`MAX_TIME_NS`), None (with a warning) if not."""
    if value is None:
        return None
    try:
        number = int(value)
    except (TypeError, ValueError, OverflowError):
        number = None
    if number is None or not 0 <= number <= MAX_TIME_NS:
        log.warning("%s: %s %r is not a time the store can keep (ns since the epoch, up to %d): not stored",
                    path, what, value, MAX_TIME_NS)
        return None
    return number


def _json_or_none(text: Any, kind: type) -> Any:
    """``text`` parsed as JSON if it is a ``kind`` (dict, list), else None (a damaged stored field)."""
    try:
        value = json.loads(text) if isinstance(text, str) else None
    except ValueError:
        return None
    return value if isinstance(value, kind) else None


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _extracted(payload: Any) -> list[Any] | None:
    """The values ``events(data_keys=…)`` had SQLite take out of a payload (``[null, [v1, v2, …]]``), None if it
    did not (a damaged payload, given whole)."""
    if not (isinstance(payload, str) and payload.startswith("[null,")):
        return None
    value = _json_or_none(payload, list)
    return value[1] if value is not None and len(value) == 2 and isinstance(value[1], list) else None


def _plain_key(key: str) -> bool:
    """Whether ``key`` can go into an SQLite JSON path as it is (letters, digits, underscores)."""
    return key.isidentifier() and key.isascii()


def _strict_object(text: Any) -> dict[str, Any] | None:
    """``text`` parsed as a JSON object without NaN or Infinity in it, else None (a damaged payload)."""
    constants: list[str] = []
    try:
        value = json.loads(text, parse_constant=constants.append) if isinstance(text, str) else None
    except (ValueError, RecursionError):
        return None
    return value if isinstance(value, dict) and not constants else None


def _split_tracks(record: dict[str, Any]) -> bytes | str | None:
    """Take an event record's time series (``_TRACK_KEYS``) out of it, a null in their place (so the keys keep
    their order); the series packed (:func:`_pack_tracks`), else as one JSON object; None if it has none."""
    data = record.get("data")
    if not isinstance(data, dict):
        return None
    tracks = {key: data[key] for key in _TRACK_KEYS if data.get(key) is not None}
    if not tracks:
        return None
    for key in tracks:
        data[key] = None
    return _pack_tracks(tracks) or json.dumps(tracks, allow_nan=False)


#: ``event_tracks.tracks`` packed (a BLOB): this prefix, then per series its key (1 byte of length, UTF-8), its
#: number of points (uint32) and its points as little-endian float64 (t, value) pairs: 2.5× smaller and ≈ 5× faster
#: to read than the same series as JSON text, and exact (a float64 is a float64). Series of anything else (ints,
#: nulls, other shapes) are kept as JSON text; the upgrade of a version 2 store writes JSON text (SQLite moves it).
_TRACKS_MAGIC = b"SGT1"
_BIG_ENDIAN = sys.byteorder == "big"


def _pack_tracks(tracks: dict[str, Any]) -> bytes | None:
    """``tracks`` ({key: [[t, value], …]}) packed, or None unless every point is a pair of finite floats."""
    parts = [_TRACKS_MAGIC]
    for key, points in tracks.items():
        name = key.encode()
        if not isinstance(points, list) or len(name) > 255 or not all(
                type(p) is list and len(p) == 2 and type(p[0]) is float and type(p[1]) is float for p in points):
            return None
        values = array("d", [v for p in points for v in p])
        if not all(map(math.isfinite, values)):
            return None
        if _BIG_ENDIAN:
            values.byteswap()
        parts += [bytes([len(name)]), name, struct.pack("<I", len(points)), values.tobytes()]
    return b"".join(parts)


def _unpack_tracks(blob: bytes, arrays: bool = False) -> dict[str, Any] | None:
    """The series of a packed ``event_tracks.tracks`` (:func:`_pack_tracks`), as lists of [t, value] or (with
    ``arrays``) float64 arrays of shape (n, 2); None if it is damaged."""
    if not blob.startswith(_TRACKS_MAGIC):
        return None
    out: dict[str, Any] = {}
    i = len(_TRACKS_MAGIC)
    try:
        while i < len(blob):
            size = blob[i]
            key = blob[i + 1:i + 1 + size].decode()
            (count,) = struct.unpack_from("<I", blob, i + 1 + size)
            i += 5 + size
            chunk = blob[i:i + 16 * count]
            if len(chunk) != 16 * count:
                return None
            i += 16 * count
            if arrays:
                out[key] = np.frombuffer(chunk, dtype="<f8").reshape(count, 2)
                continue
            values = array("d")
            values.frombytes(chunk)
            if _BIG_ENDIAN:
                values.byteswap()
            flat = values.tolist()
            out[key] = list(map(list, zip(flat[::2], flat[1::2], strict=True)))
    except (struct.error, UnicodeDecodeError, IndexError):
        return None
    return out


#: The first 16 bytes of every SQLite database file.
SQLITE_MAGIC = b"SQLite format 3\x00"


def is_event_store(path: str | Path) -> bool:
    """Whether ``path`` is a squealguard event store (read only: an SQLite file with its three tables).

    For a batch over a directory, to leave a store lying among the recordings alone.
    """
    try:
        with Path(path).open("rb") as handle:
            if handle.read(16) != SQLITE_MAGIC:
                return False
        url = pathname2url(str(Path(path).absolute()))
        db = sqlite3.connect(f"file:{url}?mode=ro", uri=True)
        try:
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        finally:
            db.close()
    except (OSError, sqlite3.DatabaseError):
        return False
    return {"meta", "recordings", "events"} <= tables


def default_store_path() -> Path:
    """``$XDG_DATA_HOME/squealguard/events.db``, else ``~/.local/share/squealguard/events.db``."""
    base = os.environ.get("XDG_DATA_HOME") or ""
    root = Path(base) if Path(base).is_absolute() else Path.home() / ".local" / "share"  # the XDG rule
    return root / "squealguard" / DEFAULT_STORE_NAME


def fingerprint(path: str | Path, chunk_bytes: int = 1 << 20) -> str:
    """Content fingerprint of a recording: SHA-256 of its size and its bytes.

    The recording's id in the store also depends on its vehicle: :func:`recording_fingerprint`.
    """
    digest = hashlib.sha256()
    path = Path(path)
    digest.update(str(path.stat().st_size).encode())
    with path.open("rb") as handle:
        while block := handle.read(chunk_bytes):
            digest.update(block)
    return digest.hexdigest()[:32]


def recording_fingerprint(path: str | Path, vehicle: str) -> str:
    """The store's id of a recording: its content fingerprint and its vehicle (``identity.recording_id``)."""
    return _recording_id(fingerprint(path), vehicle)


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _pid_alive(pid: int | None, host: str | None) -> bool:
    if not pid or host != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class RecordingRow:
    recording_id: str
    path: str
    status: str
    detail: str | None
    started_utc: str
    finished_utc: str | None
    events: int
    vehicle: str | None = None
    sink_errors: tuple[dict[str, Any], ...] = ()
    duplicate_of: str | None = None  # the recording counted instead of this one (the same drive), None: counted
    start_ns: int | None = None  # span of the data read, ns since the epoch (None before the run ended)
    end_ns: int | None = None
    content_id: str | None = None  # the file's content fingerprint

    @property
    def is_duplicate(self) -> bool:
        """True if the recording is the same drive as another one, whose events count instead."""
        return self.duplicate_of is not None

    @property
    def sink_failed(self) -> bool:
        """True if a sink failed during the run (its events are stored all the same)."""
        return bool(self.sink_errors)

    @property
    def status_text(self) -> str:
        """The status as users read it: ``complete``, or ``complete, sink zenoh failed`` …"""
        if not self.sink_errors:
            return self.status
        names = ", ".join(dict.fromkeys(str(f.get("sink")) for f in self.sink_errors))
        return f"{self.status}, sink {names} failed"


@_translate_public_methods
class EventStore:
    """SQLite event store (WAL). Use as a context manager or call ``close``.

    Every public method raises :class:`StoreError` (one line naming the store) for an SQLite failure.
    """

    def __init__(self, path: str | Path | None = None, create: bool = True, timeout_s: float = 2.0) -> None:
        self.path = Path(path) if path is not None else default_store_path()
        self.timeout_s = timeout_s
        #: True when the store was opened read-only (a reading command on a store it cannot write).
        self.read_only = False
        self._dead_runs: set[str] = set()  # runs of dead processes, when read-only (not marked in the file)
        self._has_json: bool | None = None
        exists = self.path.exists() and self.path.stat().st_size > 0
        if not exists and not create:
            raise StoreError(f"{self.path}: no event store here (run a replay first or give --store)")
        if exists and create and not os.access(self.path, os.W_OK):
            raise StoreError(f"{self.path}: the event store is read-only (no write permission): make it writable, "
                             "or give another --store (events, wheel and report can still read it)")
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                try:
                    if exists and not create and not self._writable():
                        self._open_read_only()
                    else:
                        self._open_writable(exists, create)
                    break
                except sqlite3.OperationalError as exc:
                    # two connections switching a new file to WAL at once: SQLite answers one of them "locked"
                    # at once (no busy wait, it would deadlock); try again within the busy timeout
                    text = str(exc).lower()
                    if not ("locked" in text or "busy" in text) or time.monotonic() > deadline:
                        raise
                    self._db.close()
                    time.sleep(0.02)
                    exists = self.path.exists() and self.path.stat().st_size > 0
        except sqlite3.Error as exc:
            if getattr(self, "_db", None) is not None:
                self._db.close()
            raise store_error(self.path, exc, "opening it", timeout_s) from None
        except BaseException:
            if getattr(self, "_db", None) is not None:
                self._db.close()
            raise
        self.interrupted = self._mark_interrupted()

    def _writable(self) -> bool:
        """Whether this process may write the store file and create its WAL files beside it."""
        return os.access(self.path, os.W_OK) and os.access(self.path.parent, os.W_OK | os.X_OK)

    def _open_writable(self, exists: bool, create: bool) -> None:
        self._db = sqlite3.connect(self.path, timeout=self.timeout_s, isolation_level=None)
        self._db.execute(f"PRAGMA busy_timeout = {int(self.timeout_s * 1000)}")
        if not exists or not self._tables():
            # a new store, or an SQLite file without any table: one being created by another process
            # (a WAL header written, the schema not yet) or an empty database. Nothing in it to lose.
            if not create:
                raise StoreError(f"{self.path}: an SQLite file without tables, not an event store yet (being "
                                 "created by another process?); it was left untouched")
            self._set_wal()
            self._create_schema()
        self._check_existing()  # before anything writes to a file that may not be ours
        self._add_sink_errors_column()
        self._migrate()
        self._renew_summaries()
        self._set_wal()

    def _open_read_only(self) -> None:
        """Open a store this process cannot write: ``mode=ro``, else ``immutable`` (no WAL files can be created).

        ``immutable`` does not read a WAL file left beside the store (a writer that died, or one writing
        now): what is in it is missing, and a warning says so.
        """
        url = pathname2url(str(self.path.absolute()))
        last: sqlite3.Error | None = None
        for query in ("mode=ro", "immutable=1"):
            try:
                self._db = sqlite3.connect(f"file:{url}?{query}", uri=True, timeout=self.timeout_s,
                                           isolation_level=None)
                self._db.execute(f"PRAGMA busy_timeout = {int(self.timeout_s * 1000)}")
                self._tables()  # the first read: fails here if the WAL index cannot be had
            except sqlite3.OperationalError as exc:
                last = exc
                if getattr(self, "_db", None) is not None:
                    self._db.close()
                continue
            break
        else:
            assert last is not None
            raise last
        self.read_only = True
        wal = self.path.with_name(self.path.name + "-wal")
        if query == "immutable=1" and wal.exists() and wal.stat().st_size > 0:
            log.warning("%s: read-only, without its WAL file %s (its directory cannot be written): events written "
                        "since the store's last checkpoint may be missing", self.path, wal.name)
        else:
            log.info("%s: opened read-only (%s)", self.path, query)
        self._check_existing()
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(recordings)")}
        version = self._schema_version()
        if version < SCHEMA_VERSION or not {"sink_errors", "event_count", *_IDENTITY_COLUMNS} <= columns:
            raise StoreError(f"{self.path}: a store of an earlier squealguard (schema version {version}) must be "
                             "upgraded, which needs write access; make it writable once (any command upgrades it)")

    def _tables(self) -> set[str]:
        return {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}

    def _set_wal(self) -> None:
        mode = self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise StoreError(f"{self.path}: cannot switch the store to WAL mode (got {mode})")
        self._db.execute("PRAGMA synchronous = FULL")

    def _create_schema(self) -> None:
        """The tables and the meta rows, in one transaction under the write lock.

        A second process creating the same store at the same moment waits for the lock (the busy timeout),
        then finds the tables; every statement is idempotent.
        """
        with self._transaction():
            for statement in (_SCHEMA + ";" + _STATS_SCHEMA + ";" + _STATS_INDEX + ";" + _SCHEMA_3).split(";"):
                if statement.strip():
                    self._db.execute(statement)
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('application', 'squealguard')")
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('life_summary_version', ?)",
                             (str(LIFE_SUMMARY_VERSION),))

    def _schema_version(self) -> int:
        """The store's schema version (``meta``), checked: one line if it is missing or not a number."""
        row = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        if row is None:
            raise StoreError(f"{self.path}: no schema version in its meta table: not a complete squealguard event "
                             "store (damaged, or made by something else); it was left untouched")
        try:
            return int(row[0])
        except (TypeError, ValueError):
            raise StoreError(f"{self.path}: schema version {row[0]!r} in its meta table is not a number: a damaged "
                             "event store; it was left untouched") from None

    def _check_existing(self) -> None:
        tables = self._tables()
        if not {"meta", "recordings", "events"} <= tables:
            raise StoreError(f"{self.path}: an SQLite file but not a squealguard event store "
                             f"(tables: {', '.join(sorted(tables)) or 'none'}); it was left untouched")
        # quick_check reads every page (≈ 0.7 s per GB): at every open of a fleet's store that is the cost of the
        # command. Above QUICK_CHECK_MAX_BYTES damage is found where a query reads it (the same one line, from
        # store_error), before anything is written to the damaged page.
        small = self.path.stat().st_size <= QUICK_CHECK_MAX_BYTES
        status = self._db.execute("PRAGMA quick_check" if small else "PRAGMA schema_version").fetchone()[0]
        if small and status != "ok":
            raise StoreError(f"{self.path}: the event store is damaged ({status}); it was left untouched; recover "
                             f"what it holds with: sqlite3 {self.path} .recover | sqlite3 "
                             f"{self.path.with_suffix('.recovered.db')}")
        version = self._schema_version()
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path}: store schema version {version} is newer than this squealguard "
                             f"({SCHEMA_VERSION}); it was left untouched: use a squealguard that knows it")
        if version < 1:
            raise StoreError(f"{self.path}: store schema version {version} is not one squealguard ever wrote "
                             f"(1 … {SCHEMA_VERSION}): a damaged event store; it was left untouched")

    def _add_sink_errors_column(self) -> None:
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(recordings)")}
        if "sink_errors" not in columns:
            with self._transaction():
                self._db.execute(_SINK_ERRORS_COLUMN)

    def _migrate(self) -> None:
        """Bring an older store to :data:`SCHEMA_VERSION` in place, one version after the other."""
        self._migrate_to_2()
        if self._schema_version() < 3 or not self._has_table("life_summaries"):
            self._migrate_to_3()

    def _migrate_to_2(self) -> None:
        """Bring a version 1 store to version 2 in place: the identity columns, and the recording ids.

        Version 1 ids were the content fingerprint alone (``@start-end`` appended for a window); they become
        ``identity.recording_id(content, vehicle)`` with the same suffix, in ``recordings``, ``events`` and
        ``recording_stats``, so that a replay of a stored file finds its run. The span comes from
        ``recording_stats`` where there is one. Event ids stay (a rerun of the recording replaces them).
        """
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(recordings)")}
        version = int(self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0])
        if version >= 2 and set(_IDENTITY_COLUMNS) <= columns:
            return
        tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        with self._transaction():
            for name, kind in _IDENTITY_COLUMNS.items():
                if name not in columns:
                    self._db.execute(f"ALTER TABLE recordings ADD COLUMN {name} {kind}")
            if version < 2:
                rows = self._db.execute("SELECT recording_id, vehicle FROM recordings").fetchall()
                for old, vehicle in rows:
                    content, at, window = old.partition("@")
                    new = _recording_id(content, vehicle or "vehicle") + at + window
                    self._db.execute("UPDATE recordings SET recording_id = ?, content_id = ? WHERE recording_id = ?",
                                     (new, content, old))
                    self._db.execute("UPDATE events SET recording_id = ? WHERE recording_id = ?", (new, old))
                    if "recording_stats" in tables:
                        self._db.execute("UPDATE recording_stats SET recording_id = ? WHERE recording_id = ?",
                                         (new, old))
                if "recording_stats" in tables:
                    self._db.execute(
                        "UPDATE recordings SET start_ns = (SELECT MIN(s.start_ns) FROM recording_stats s WHERE "
                        "s.recording_id = recordings.recording_id), end_ns = (SELECT MIN(s.start_ns) + "
                        "CAST(MAX(s.data_seconds) * 1e9 AS INTEGER) FROM recording_stats s WHERE "
                        "s.recording_id = recordings.recording_id) WHERE start_ns IS NULL")
            self._db.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")

    def _migrate_to_3(self) -> None:
        """Bring a version 2 store to version 3 in place: tracks in their own table, per-wheel life summaries.

        Each step can be interrupted (a kill, a full disk) and is taken up again by the next open: the tracks
        move in transactions of :data:`_MIGRATION_CHUNK` events (an event whose payload still holds its
        tracks is read as before); the version is set last, with the summaries, in one transaction.
        """
        log.warning("%s: upgrading the event store to schema version %d (the events' time series move to their "
                    "own table; a summary per recording and wheel): once, and it takes a while on a large store",
                    self.path, SCHEMA_VERSION)
        t0 = time.monotonic()
        with self._transaction():
            if "event_count" not in {row[1] for row in self._db.execute("PRAGMA table_info(recordings)")}:
                self._db.execute("ALTER TABLE recordings ADD COLUMN event_count INTEGER NOT NULL DEFAULT 0")
            for statement in _SCHEMA_3.split(";"):
                if statement.strip():
                    self._db.execute(statement)
            for name in _OLD_INDICES:
                self._db.execute(f"DROP INDEX IF EXISTS {name}")
            if self._has_table("recording_stats"):
                self._db.execute(_STATS_INDEX)
        moved = self._move_tracks() if self._json_functions() else self._move_tracks_parsed()
        with self._transaction():
            self._db.execute("UPDATE recordings SET event_count = (SELECT COUNT(*) FROM events e WHERE "
                             "e.recording_id = recordings.recording_id)")
            summaries = self._rebuild_summaries()
            self._db.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
            self._db.execute("INSERT OR REPLACE INTO meta VALUES ('life_summary_version', ?)",
                             (str(LIFE_SUMMARY_VERSION),))
        log.warning("%s: upgraded to schema version %d in %.1f s (%d events' tracks moved, %d summaries)", self.path,
                    SCHEMA_VERSION, time.monotonic() - t0, moved, summaries)

    def _move_tracks(self) -> int:
        """Move the tracks still in the events' payloads to ``event_tracks`` (by SQLite's JSON functions, in
        transactions of :data:`_MIGRATION_CHUNK` rows); how many events had some.

        Payloads that are not strict JSON (damaged: not JSON, NaN or Infinity in them) are left as they are.
        """
        has_tracks = ("json_valid(payload) AND instr(payload, 'NaN') = 0 AND instr(payload, 'Infinity') = 0 AND ("
                      + " OR ".join(f"json_type(payload, '$.data.{key}') = 'array'" for key in _TRACK_KEYS) + ")")
        tracks = ", ".join(f"'{key}', json_extract(payload, '$.data.{key}')" for key in _TRACK_KEYS)
        nulls = ", ".join(f"'$.data.{key}', NULL" for key in _TRACK_KEYS)
        moved = 0
        last = self._db.execute("SELECT COALESCE(MIN(rowid), 0) - 1 FROM events").fetchone()[0]
        top = self._db.execute("SELECT COALESCE(MAX(rowid), 0) FROM events").fetchone()[0]
        while last < top:
            upto = last + _MIGRATION_CHUNK
            with self._transaction():
                moved += self._db.execute(
                    f"INSERT OR REPLACE INTO event_tracks (event_id, tracks) SELECT event_id, json_object({tracks}) "
                    f"FROM events WHERE rowid > ? AND rowid <= ? AND {has_tracks}", (last, upto)).rowcount
                self._db.execute(f"UPDATE events SET payload = json_replace(payload, {nulls}) WHERE rowid > ? AND "
                                 f"rowid <= ? AND {has_tracks}", (last, upto))
            last = upto
        return moved

    def _renew_summaries(self) -> None:
        """Rewrite every life summary once when they were written by another :data:`LIFE_SUMMARY_VERSION`
        (``meta.life_summary_version``), so that readers never rebuild them from the events one by one."""
        row = self._db.execute("SELECT value FROM meta WHERE key = 'life_summary_version'").fetchone()
        if row is not None and row[0] == str(LIFE_SUMMARY_VERSION):
            return
        t0 = time.monotonic()
        with self._transaction():
            summaries = self._rebuild_summaries()
            self._db.execute("INSERT OR REPLACE INTO meta VALUES ('life_summary_version', ?)",
                             (str(LIFE_SUMMARY_VERSION),))
        log.info("%s: %d life summaries rewritten for summary version %d in %.1f s", self.path, summaries,
                 LIFE_SUMMARY_VERSION, time.monotonic() - t0)

    def _rebuild_summaries(self) -> int:
        """Every ``life_summaries`` row from the stored events, in one pass (inside a transaction); how many."""
        self._db.execute("DELETE FROM life_summaries")
        counts = {(r, w): [n, squeal, []] for r, w, n, squeal in self._db.execute(
            "SELECT recording_id, wheel_id, COUNT(*), COALESCE(SUM(kind = 'squeal'), 0) FROM events "
            "WHERE wheel_id IS NOT NULL GROUP BY recording_id, wheel_id")}
        for rid, wheel_id, damage in self._db.execute(
                f"SELECT recording_id, wheel_id, damage FROM events WHERE wheel_id IS NOT NULL AND {_NUMERIC_DAMAGE}"):
            counts[rid, wheel_id][2].append(float(damage))
        lives: dict[tuple[str, str], LifeSummary] = {}
        for wheel_id, in self._db.execute("SELECT DISTINCT wheel_id FROM events WHERE wheel_id IS NOT NULL").fetchall():
            for event in self._risk_rows("wheel_id = ?", (wheel_id,), wheel_id):
                lives.setdefault((event["recording_id"], wheel_id), LifeSummary()).add_event(event)
        self._db.executemany(
            "INSERT INTO life_summaries (recording_id, wheel_id, events, squeal_events, damage, unknown_damage_events, "
            "life) VALUES (?, ?, ?, ?, ?, ?, ?)",
            [(rid, wheel_id, n, squeal, math.fsum(damages), life.closed_events - life.known_events,
              json.dumps(life.to_json()))
             for (rid, wheel_id), (n, squeal, damages) in sorted(counts.items())
             for life in [lives.get((rid, wheel_id), LifeSummary())]])
        return len(counts)

    def _move_tracks_parsed(self) -> int:
        """:meth:`_move_tracks` where SQLite has no JSON functions: the payloads parsed in Python."""
        moved = 0
        last = -1
        while True:
            with self._transaction():
                rows = self._db.execute("SELECT rowid, event_id, payload FROM events WHERE rowid > ? ORDER BY rowid "
                                        "LIMIT ?", (last, _MIGRATION_CHUNK)).fetchall()
                for rowid, event_id, payload in rows:
                    record = _strict_object(payload)
                    split = _split_tracks(record) if record is not None else None
                    if split is not None:
                        self._db.execute("UPDATE events SET payload = ? WHERE rowid = ?",
                                         (json.dumps(record, allow_nan=False), rowid))
                        self._db.execute("INSERT OR REPLACE INTO event_tracks (event_id, tracks) VALUES (?, ?)",
                                         (event_id, split))
                        moved += 1
            if len(rows) < _MIGRATION_CHUNK:
                return moved
            last = rows[-1][0]

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        """One write transaction: all of it, or (on any failure, a full disk at COMMIT too) none of it.

        ``BEGIN IMMEDIATE`` takes the write lock, waiting up to the busy timeout for another writer.
        """
        if self.read_only:
            raise StoreError(f"{self.path}: the event store was opened read-only (its file or directory cannot be "
                             "written): make them writable, or give another --store")
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
            self._db.execute("COMMIT")
        except BaseException:
            self._rollback()
            raise

    def _rollback(self) -> None:
        """Undo the open transaction, if SQLite has not already (it does on a full disk at COMMIT)."""
        if self._db.in_transaction:
            try:
                self._db.execute("ROLLBACK")
            except sqlite3.Error as exc:  # the first failure is the one to report
                log.debug("%s: rollback failed: %s", self.path, exc)

    def _mark_interrupted(self) -> list[RecordingRow]:
        rows = self._db.execute(
            "SELECT recording_id, pid, host FROM recordings WHERE status = 'running'").fetchall()
        dead = [rid for rid, pid, host in rows if not _pid_alive(pid, host)]
        if dead and self.read_only:  # said, not written: the file cannot be
            self._dead_runs = set(dead)
        elif dead:
            with self._transaction():
                self._db.executemany("UPDATE recordings SET status = 'interrupted', detail = ? WHERE recording_id = ?",
                                     [(INTERRUPTED_DETAIL, rid) for rid in dead])
        return [row for rid in dead for row in self.recordings(rid)]

    # -- writing -------------------------------------------------------------
    def begin_recording(self, recording_id: str, path: str, vehicle: str, size_bytes: int | None = None) -> None:
        """Start (or restart) a run of a recording: earlier events of it are replaced."""
        with self._transaction():
            self._db.execute("DELETE FROM event_tracks WHERE event_id IN (SELECT event_id FROM events WHERE "
                             "recording_id = ?)", (recording_id,))
            self._db.execute("DELETE FROM events WHERE recording_id = ?", (recording_id,))
            self._db.execute("DELETE FROM life_summaries WHERE recording_id = ?", (recording_id,))
            self._db.execute(
                "INSERT OR REPLACE INTO recordings (recording_id, path, size_bytes, vehicle, status, detail, pid, "
                "host, started_utc, finished_utc) VALUES (?, ?, ?, ?, 'running', NULL, ?, ?, ?, NULL)",
                (recording_id, str(path), size_bytes, vehicle, os.getpid(), socket.gethostname(), _now()))

    def write_event(self, recording_id: str, event: Event, wheel_id: str | None = None) -> None:
        """Write (or update) one event durably.

        Raises
        ------
        StoreError
            For an event time the store cannot hold (a damaged input; nothing is written), and every
            SQLite failure (full disk, locked, read-only: the write is rolled back whole).
        """
        self._write_rows(recording_id, [self._event_row(recording_id, event, wheel_id)])

    def write_events(self, recording_id: str, events: Sequence[tuple[Event, str | None]]) -> None:
        """Write (or update) several events of one run in one transaction: all of them, or none.

        ``events``: (event, wheel id) pairs. The batch coordinator commits a recording's events this way
        (one fsync instead of one per event); the live pipeline writes each event as it comes
        (:meth:`write_event`).

        Raises
        ------
        StoreError
            As :meth:`write_event`; an absurd time in any event stores none of them.
        """
        self._write_rows(recording_id, [self._event_row(recording_id, event, wheel_id) for event, wheel_id in events])

    def _write_rows(self, recording_id: str, rows: list[tuple[Any, ...]]) -> None:
        """The events, their tracks, the summaries of the wheels they touch and the run's event count: one
        transaction."""
        with self._transaction():
            # an event written again may have been stored under another wheel (or run): that summary changes too
            touched = {(recording_id, row[4]) for row in rows}
            ids = [row[0] for row in rows]
            for i in range(0, len(ids), 500):
                part = ids[i:i + 500]
                touched |= set(self._db.execute(f"SELECT recording_id, wheel_id FROM events WHERE event_id IN "
                                                f"({', '.join('?' * len(part))})", part).fetchall())
            self._db.executemany(
                "INSERT OR REPLACE INTO events (event_id, recording_id, kind, wheel, wheel_id, start_ns, end_ns, "
                "resonant, damage, payload) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", [row[:10] for row in rows])
            self._db.executemany("DELETE FROM event_tracks WHERE event_id = ?",
                                 [(row[0],) for row in rows if row[10] is None])
            self._db.executemany("INSERT OR REPLACE INTO event_tracks (event_id, tracks) VALUES (?, ?)",
                                 [(row[0], row[10]) for row in rows if row[10] is not None])
            for rid, wheel_id in sorted((r, w) for r, w in touched if w is not None):
                self._refresh_summary(rid, wheel_id)
            for rid in sorted({r for r, _ in touched}):
                self._db.execute("UPDATE recordings SET event_count = (SELECT COUNT(*) FROM events WHERE "
                                 "recording_id = ?) WHERE recording_id = ?", (rid, rid))

    def _refresh_summary(self, recording_id: str, wheel_id: str) -> None:
        """Rewrite the ``life_summaries`` row of a recording's wheel from its stored events (inside a transaction)."""
        counts = self._db.execute(
            "SELECT COUNT(*), COALESCE(SUM(kind = 'squeal'), 0) FROM events WHERE recording_id = ? AND wheel_id = ?",
            (recording_id, wheel_id)).fetchone()
        self._db.execute("DELETE FROM life_summaries WHERE recording_id = ? AND wheel_id = ?", (recording_id, wheel_id))
        if not counts[0]:
            return
        events = self._risk_rows("recording_id = ? AND wheel_id = ?", (recording_id, wheel_id), wheel_id)
        life = summarise(events)
        damage = math.fsum(float(d) for (d,) in self._db.execute(
            f"SELECT damage FROM events WHERE recording_id = ? AND wheel_id = ? AND {_NUMERIC_DAMAGE}",
            (recording_id, wheel_id)))
        self._db.execute(
            "INSERT INTO life_summaries (recording_id, wheel_id, events, squeal_events, damage, unknown_damage_events, "
            "life) VALUES (?, ?, ?, ?, ?, ?, ?)",
            (recording_id, wheel_id, counts[0], counts[1], damage, life.closed_events - life.known_events,
             json.dumps(life.to_json())))

    def _event_row(self, recording_id: str, event: Event, wheel_id: str | None) -> tuple[Any, ...]:
        """The ``events`` row of an event and its tracks' JSON (or None), checked (absurd times are a
        :class:`StoreError`)."""
        for what, t_ns in (("start", event.start_ns), ("end", event.end_ns)):
            if t_ns is not None and not (isinstance(t_ns, int) and 0 <= t_ns <= MAX_TIME_NS):
                raise StoreError(f"{self.path}: event {event.event_id} ({event.kind} on {event.wheel}) has an "
                                 f"absurd {what} time {t_ns!r} ns (a damaged input); it was not stored")
        damage = event.data.get("damage")
        if damage is not None and not _is_number(damage):
            damage = None  # NaN or inf: unknown (the payload says null), never a number that poisons the sum
        resonant = event.data.get("resonant")
        record = event.to_dict()
        tracks = _split_tracks(record)
        payload = json.dumps(record, allow_nan=False)
        return (event.event_id, recording_id, event.kind, event.wheel, wheel_id, event.start_ns, event.end_ns,
                None if resonant is None else int(bool(resonant)),
                None if damage is None or event.is_open else float(damage), payload, tracks)

    def finish_recording(self, recording_id: str, partial: bool, detail: str | None = None,
                         sink_errors: Sequence[SinkFailure] = (), interrupted: bool = False) -> None:
        """Mark a run ``complete``, ``partial`` or ``interrupted`` and note the sinks that failed during it.

        ``interrupted``: the run stopped before the end of its input (an error, Ctrl-C, SIGTERM); its open
        events stay open (their damage is not known), ``detail`` says why. The failures are written to
        ``sink_errors`` and appended to ``detail`` (``sink zenoh failed in on_block: …``), so that no reader
        takes the run for a plain success.
        """
        failures = [f.to_dict() for f in sink_errors]
        notes = ([detail] if detail else []) + [f.describe() for f in sink_errors]
        status = "interrupted" if interrupted else "partial" if partial else "complete"
        with self._transaction():
            self._db.execute(
                "UPDATE recordings SET status = ?, detail = ?, finished_utc = ?, sink_errors = ? "
                "WHERE recording_id = ?",
                (status, "; ".join(notes) or None, _now(), json.dumps(failures) if failures else None, recording_id))

    def adopt_recording_id(self, old: str, new: str) -> bool:
        """Rename a stored run ``old`` to ``new`` (a recording id whose spelling changed), unless ``new`` exists.

        So that a rerun finds (and replaces) a run stored under the earlier spelling instead of counting it
        twice. Returns True if a run was renamed.
        """
        if old == new:
            return False
        have = {r[0] for r in self._db.execute("SELECT recording_id FROM recordings WHERE recording_id IN (?, ?)",
                                                (old, new))}
        if old not in have or new in have:
            return False
        with self._transaction():
            self._db.execute("UPDATE recordings SET recording_id = ? WHERE recording_id = ?", (new, old))
            self._db.execute("UPDATE events SET recording_id = ? WHERE recording_id = ?", (new, old))
            self._db.execute("UPDATE life_summaries SET recording_id = ? WHERE recording_id = ?", (new, old))
            self._db.execute("UPDATE recordings SET duplicate_of = ? WHERE duplicate_of = ?", (new, old))
            if self._has_table("recording_stats"):
                self._db.execute("UPDATE recording_stats SET recording_id = ? WHERE recording_id = ?", (new, old))
            if self._has_table("brake_applications"):
                self._db.execute("UPDATE brake_applications SET recording_id = ? WHERE recording_id = ?", (new, old))
        return True

    def identify_drive(self, recording_id: str, start_ns: int | None, end_ns: int | None,
                       sketch: dict[str, Any] | None = None, content_id: str | None = None) -> SameDrive | None:
        """Record a finished run's span and sample sketch, and find out whether it is a drive already stored.

        Same drive (docs/identity.md): another recording of the same vehicle, not itself a duplicate, with a
        wheel id in common (``recording_stats`` or events), whose span overlaps this one's by at least
        ``MIN_OVERLAP_FRACTION`` of the shorter span, and whose sample sketch agrees with this one's
        (``identity.same_samples``; when the sketches have fewer than ``SKETCH_MIN_POINTS`` instants in
        common, time and ids alone decide). Then one of the two gets ``duplicate_of``: this one, unless it
        covers clearly more of the drive (more than max(1 s, 1 %) longer), then the one stored before.

        Returns
        -------
        SameDrive or None
            Which two recordings are the same drive and which one counts; None if this one is a drive of its own.
        """
        start_ns = time_ns_or_none(start_ns, "the run's start", self.path)  # a damaged input's absurd times
        end_ns = time_ns_or_none(end_ns, "the run's end", self.path)
        with self._transaction():
            self._db.execute("UPDATE recordings SET start_ns = ?, end_ns = ?, sketch = ?, "
                             "content_id = COALESCE(?, content_id) WHERE recording_id = ?",
                             (start_ns, end_ns, json.dumps(sketch) if sketch else None, content_id, recording_id))
        if start_ns is None or end_ns is None or end_ns <= start_ns:
            return None
        row = self._db.execute("SELECT vehicle, path FROM recordings WHERE recording_id = ?",
                               (recording_id,)).fetchone()
        if row is None:
            return None
        vehicle, path = row
        mine = self._wheel_ids_of(recording_id)
        candidates = self._db.execute(
            "SELECT recording_id, path, start_ns, end_ns, sketch FROM recordings WHERE recording_id != ? AND "
            "vehicle IS ? AND duplicate_of IS NULL AND start_ns IS NOT NULL AND end_ns IS NOT NULL "
            "AND start_ns < ? AND end_ns > ? ORDER BY started_utc, recording_id",
            (recording_id, vehicle, end_ns, start_ns)).fetchall()
        span = end_ns - start_ns
        for other_id, other_path, other_start, other_end, other_sketch in candidates:
            if not mine & self._wheel_ids_of(other_id):
                continue
            common = overlap_ns((start_ns, end_ns), (other_start, other_end))
            other_span = other_end - other_start
            if common < MIN_OVERLAP_FRACTION * min(span, other_span):
                continue
            theirs = json.loads(other_sketch) if other_sketch else None
            if same_samples(sketch, theirs) is False:
                continue  # the same time, other samples: another drive (a wrong clock, simulated drives)
            compared, agree = compare_sketches(sketch, theirs)
            longer = span - other_span > max(1_000_000_000, 0.01 * other_span)
            counted, duplicate = ((recording_id, path), (other_id, other_path)) if longer else \
                ((other_id, other_path), (recording_id, path))
            with self._transaction():
                self._db.execute("UPDATE recordings SET duplicate_of = ? WHERE recording_id = ? OR duplicate_of = ?",
                                 (counted[0], duplicate[0], duplicate[0]))
            return SameDrive(path, other_path, counted[0], duplicate[0], counted[1], duplicate[1], common / 1e9,
                             compared if compared >= SKETCH_MIN_POINTS else 0, agree)
        return None

    def _wheel_ids_of(self, recording_id: str) -> set[str]:
        ids = {r[0] for r in self._db.execute(
            "SELECT DISTINCT wheel_id FROM events WHERE recording_id = ? AND wheel_id IS NOT NULL", (recording_id,))}
        if self._has_table("recording_stats"):
            ids |= {r[0] for r in self._db.execute(
                "SELECT DISTINCT wheel_id FROM recording_stats WHERE recording_id = ? AND wheel_id IS NOT NULL",
                (recording_id,))}
        return ids

    def _has_table(self, name: str) -> bool:
        return self._db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?",
                                (name,)).fetchone() is not None

    def write_recording_stats(self, recording_id: str, wheels: dict[str, tuple[str | None, int]],
                              data_seconds: float | None = None, start_ns: int | None = None,
                              distance_km: dict[str, float | None] | None = None) -> None:
        """Brake applications per wheel of a recording's run: {wheel: (wheel id, applications)}.

        ``distance_km``: {wheel: km covered by its wheel speed, None without one}. Replaces what an
        earlier run of the recording stored (``recording_stats``, created if missing).
        """
        distance_km = {w: (km if _is_number(km) else None) for w, km in (distance_km or {}).items()}
        start_ns = time_ns_or_none(start_ns, "the run's first timestamp", self.path)
        if data_seconds is not None and not _is_number(data_seconds):
            data_seconds = None
        with self._transaction():
            self._db.execute(_STATS_SCHEMA)
            self._db.execute(_STATS_INDEX)
            if "distance_km" not in {row[1] for row in self._db.execute("PRAGMA table_info(recording_stats)")}:
                self._db.execute(_STATS_DISTANCE_COLUMN)
            self._db.execute("DELETE FROM recording_stats WHERE recording_id = ?", (recording_id,))
            self._db.executemany(
                "INSERT INTO recording_stats (recording_id, wheel, wheel_id, brake_applications, data_seconds, "
                "start_ns, distance_km) VALUES (?, ?, ?, ?, ?, ?, ?)",
                [(recording_id, wheel, wheel_id, int(count), data_seconds, start_ns, distance_km.get(wheel))
                 for wheel, (wheel_id, count) in sorted(wheels.items())])

    def write_brake_applications(self, recording_id: str, applications: dict[str, list[dict[str, Any]]]) -> None:
        """Every brake application of a run, per wheel (``BrakeContext.application_rows``); replaces an earlier
        run's. Values that are no number (NaN, inf) are stored as NULL."""
        rows = []
        for wheel, apps in sorted(applications.items()):
            for app in apps:
                values = [app.get(k) for k in _APPLICATION_KEYS]
                values = [v if _is_number(v) else None for v in values]
                rows.append((recording_id, wheel, int(app["index"]), *values))
        with self._transaction():
            self._db.execute(_APPLICATIONS_SCHEMA)
            self._db.execute("DELETE FROM brake_applications WHERE recording_id = ?", (recording_id,))
            self._db.executemany(
                f"INSERT INTO brake_applications (recording_id, wheel, idx, {', '.join(_APPLICATION_KEYS)}) "
                f"VALUES (?, ?, ?, {', '.join('?' for _ in _APPLICATION_KEYS)})", rows)

    # -- reading -------------------------------------------------------------
    def brake_applications(self) -> list[dict[str, Any]] | None:
        """Rows of ``brake_applications`` (recording_id, wheel, index and the brake state), duplicates left out;
        None for a store that has no such table (written before issue 17)."""
        if not self._has_table("brake_applications"):
            return None
        keys = ("recording_id", "wheel", "index", *_APPLICATION_KEYS)
        rows = self._db.execute(f"SELECT recording_id, wheel, idx, {', '.join(_APPLICATION_KEYS)} FROM "
                                f"brake_applications WHERE {_COUNTED} ORDER BY recording_id, wheel, idx")
        return [dict(zip(keys, row, strict=True)) for row in rows]

    def recording_stats(self, include_duplicates: bool = False, wheel_id: str | None = None) -> list[dict[str, Any]]:
        """Rows of ``recording_stats`` (recording_id, wheel, wheel_id, brake_applications, data_seconds, start_ns,
        distance_km), only those of ``wheel_id`` if given.

        Empty for a store that has none (stores written before every run wrote them); ``distance_km`` is
        None where it was not recorded. Rows of duplicate recordings (the same drive as another one,
        ``RecordingRow.duplicate_of``) are left out unless ``include_duplicates``: a wheel's exposure counts
        each drive once.
        """
        exists = self._db.execute(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'recording_stats'").fetchone()
        if not exists:
            return []
        keys = ("recording_id", "wheel", "wheel_id", "brake_applications", "data_seconds", "start_ns")
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(recording_stats)")}
        keys += ("distance_km",) if "distance_km" in columns else ()
        conditions = ([] if include_duplicates else [_COUNTED]) + ([] if wheel_id is None else ["wheel_id = ?"])
        where = f" WHERE {' AND '.join(conditions)}" if conditions else ""
        rows = self._db.execute(f"SELECT {', '.join(keys)} FROM recording_stats{where} ORDER BY recording_id, wheel",
                                () if wheel_id is None else (wheel_id,))
        missing = {} if "distance_km" in columns else {"distance_km": None}
        return [dict(zip(keys, row, strict=True)) | missing for row in rows]

    def recording(self, recording_id: str) -> RecordingRow | None:
        """One stored run (None if there is none): one row read, whatever the store's size."""
        rows = self.recordings(recording_id)
        return rows[0] if rows else None

    def recordings(self, recording_id: str | None = None) -> list[RecordingRow]:
        """Every stored run, oldest first (only ``recording_id``'s if given)."""
        where, args = ("WHERE r.recording_id = ? ", (recording_id,)) if recording_id is not None else ("", ())
        rows = self._db.execute(
            "SELECT r.recording_id, r.path, r.status, r.detail, r.started_utc, r.finished_utc, "
            "r.event_count, r.vehicle, r.sink_errors, "
            "r.duplicate_of, r.start_ns, r.end_ns, r.content_id "
            f"FROM recordings r {where}ORDER BY r.started_utc", args).fetchall()
        out = []
        for row in rows:
            status, detail = row[2], row[3]
            if row[0] in self._dead_runs:  # read-only: what the next writable open will mark
                status, detail = "interrupted", INTERRUPTED_DETAIL
            out.append(RecordingRow(row[0], row[1], status, detail, *row[4:8],
                                    sink_errors=self._sink_errors_of(row[0], row[8]), duplicate_of=row[9],
                                    start_ns=row[10], end_ns=row[11], content_id=row[12]))
        return out

    def _sink_errors_of(self, recording_id: str, text: str | None) -> tuple[dict[str, Any], ...]:
        if not text:
            return ()
        try:
            failures = json.loads(text)
        except ValueError:
            failures = None
        if not isinstance(failures, list) or not all(isinstance(f, dict) for f in failures):
            log.warning("%s: recording %s: its stored sink errors are damaged (not a JSON list of objects)",
                        self.path, recording_id)
            return ({"sink": "?", "method": "?", "error": "damaged record in the store"},)
        return tuple(failures)

    def events(self, wheel_id: str | None = None, since_ns: int | None = None, kind: str | None = None,
               recording_id: str | None = None, include_duplicates: bool = False,
               tracks: bool = True, last: int | None = None,
               data_keys: Sequence[str] | None = None, track_arrays: bool = False) -> list[dict[str, Any]]:
        """Stored events (as dictionaries), oldest first, with their recording's status.

        Events of duplicate recordings (the same drive as another stored one, ``RecordingRow.duplicate_of``)
        are left out unless ``include_duplicates``; with it, every event also has ``duplicate_of`` (None, or
        the recording counted instead of its own). A wheel's life is computed from the default.
        ``tracks=False`` leaves a squeal's time series out (``_TRACK_KEYS``, ≈ 80 % of a squeal's record, in
        the table ``event_tracks``, not read then): for tables and reports over many events. ``last``: only
        the latest ``last`` events of the selection (still oldest first): a table that stays short.
        ``data_keys``: only these keys of each event's ``data`` (absent or null ones left out; SQLite takes
        them out of the payload, Python parses only them), and of the rest of the record only ``event_id``,
        ``kind``, ``wheel``, ``start_ns`` and ``end_ns``: for a reader of a few fields of many events (``advise``).
        ``track_arrays``: each time series as a float64 array of shape (n, 2) (read in place from its packed
        form) instead of a list of [t, value] lists, for numeric readers; a series stored as JSON text is
        converted (``numpy.asarray``: a null becomes NaN), one that is not (n, 2) is left a list.
        """
        keys = list(data_keys) if data_keys is not None else None
        track_keys = [k for k in _TRACK_KEYS if keys is None or k in keys]
        tracks = tracks and bool(track_keys)
        payload = "e.payload"
        if keys and self._json_functions():  # one parse in SQLite: a JSON array of the values (two paths at least)
            paths = ", ".join(f"'$.data.{key}'" for key in (keys * 2 if len(keys) == 1 else keys) if _plain_key(key))
            if len(paths.split(", ")) >= 2 and all(_plain_key(k) for k in keys):
                # a payload that is not an event object (damaged) is given whole, for _event_of to mark
                payload = ("CASE WHEN json_valid(e.payload) AND json_type(e.payload, '$.data') = 'object' "
                           "THEN json_array(NULL, json_extract(e.payload, "
                           f"{paths})) ELSE e.payload END")
        track_column = "t.tracks" if tracks else "NULL"
        join = " LEFT JOIN event_tracks t ON t.event_id = e.event_id" if tracks else ""
        query = (f"SELECT {payload}, {track_column}, e.recording_id, r.status, e.wheel_id, r.duplicate_of, "
                 "e.event_id, e.kind, e.wheel, e.start_ns, e.end_ns, e.damage, e.resonant FROM events e "
                 f"JOIN recordings r ON r.recording_id = e.recording_id{join} WHERE 1 = 1")
        if not include_duplicates:
            query += " AND r.duplicate_of IS NULL"
        args: list[Any] = []
        for clause, value in (("e.wheel_id = ?", wheel_id), ("e.start_ns >= ?", since_ns), ("e.kind = ?", kind),
                              ("e.recording_id = ?", recording_id)):
            if value is not None:
                query += f" AND {clause}"
                args.append(value)
        if last is not None:
            query += " ORDER BY e.start_ns DESC, e.event_id DESC LIMIT ?"
            args.append(max(int(last), 0))
        else:
            query += " ORDER BY e.start_ns, e.event_id"
        rows = self._db.execute(query, args).fetchall()
        if last is not None:
            rows.reverse()
        out = []
        for payload, track_json, rid, status, wid, duplicate_of, *columns in rows:
            values = _extracted(payload) if keys is not None else None
            if values is not None:
                event_id, kind_, wheel, start_ns, end_ns = columns[:5]
                event = {"event_id": event_id, "kind": kind_, "wheel": wheel, "start_ns": start_ns,
                         "end_ns": end_ns, "data": {k: v for k, v in zip(keys, values, strict=False)
                                                    if v is not None}}
            else:
                event = self._event_of(payload, columns)
                if keys is not None and isinstance(event.get("data"), dict):
                    event["data"] = {k: event["data"][k] for k in keys if event["data"].get(k) is not None}
                    event = {k: event[k] for k in ("event_id", "kind", "wheel", "start_ns", "end_ns", "data",
                                                   "payload_damaged") if k in event}
            data = event.get("data")
            if isinstance(data, dict):
                if not tracks:
                    for key in _TRACK_KEYS:
                        data.pop(key, None)
                elif track_json is not None:
                    stored = self._tracks_of(columns[0], track_json, track_arrays)
                    for key in track_keys:
                        if stored.get(key) is not None:
                            data[key] = stored[key]
            if rid in self._dead_runs:
                status = "interrupted"
            event.update(recording_id=rid, recording_status=status, wheel_id=wid)
            if include_duplicates:
                event["duplicate_of"] = duplicate_of
            out.append(event)
        return out

    def _tracks_of(self, event_id: str, stored: bytes | str, arrays: bool = False) -> dict[str, Any]:
        """A stored ``event_tracks.tracks`` (packed, or JSON text) as {key: series}; empty (a warning) if damaged."""
        tracks = _unpack_tracks(stored, arrays) if isinstance(stored, bytes) else _json_or_none(stored, dict)
        if tracks is None:
            log.warning("%s: event %s: its stored time series are damaged: left out", self.path, event_id)
            return {}
        if arrays and not isinstance(stored, bytes):
            for key, series in tracks.items():
                try:
                    points = np.asarray(series, dtype=float)
                except (TypeError, ValueError):
                    continue
                if points.ndim == 2 and points.shape[1] == 2:
                    tracks[key] = points
        return tracks

    def _json_functions(self) -> bool:
        """Whether this SQLite has its JSON functions (built in since 3.38; optional before)."""
        if self._has_json is None:
            try:
                self._db.execute("SELECT json_valid('{}')").fetchone()
                self._has_json = True
            except sqlite3.OperationalError:
                self._has_json = False
        return self._has_json

    def _event_of(self, payload: str, columns: Sequence[Any]) -> dict[str, Any]:
        """A stored event's dictionary from its payload; from its columns (marked, with a warning) if damaged.

        Damaged: not JSON, not an object, ``data`` not an object, or a NaN/Infinity in it (the store writes
        strict JSON; those become null). ``payload_damaged`` then says what was wrong.
        """
        event_id, kind, wheel, start_ns, end_ns, damage, resonant = columns
        constants: list[str] = []

        def constant(name: str) -> None:
            constants.append(name)
            return None

        problem = None
        try:
            event = json.loads(payload, parse_constant=constant)
        except (TypeError, ValueError, RecursionError) as exc:
            event, problem = None, f"not JSON: {exc}"
        if problem is None and not (isinstance(event, dict) and isinstance(event.get("data"), dict)):
            problem = f"not an event object: {str(payload)[:40]!r}"
        if problem is None and constants:
            problem = f"{', '.join(sorted(set(constants)))} in it (now null)"
        if problem is None:
            return event
        log.warning("%s: event %s: its stored payload is damaged (%s); shown from its columns only", self.path,
                    event_id, problem)
        if problem.endswith("(now null)"):
            event["payload_damaged"] = problem
            return event
        data: dict[str, Any] = {"damage": damage if _is_number(damage) else None}
        if resonant is not None:
            data["resonant"] = bool(resonant)
        if data["damage"] is None and end_ns is not None and kind == "squeal":
            data["damage_unknown_reason"] = "the event's stored payload is damaged"
        return {"event_id": event_id, "kind": kind, "wheel": wheel, "channel": "", "start_ns": start_ns,
                "end_ns": end_ns, "start_s": start_ns / 1e9 if _is_number(start_ns) else None,
                "end_s": end_ns / 1e9 if _is_number(end_ns) else None, "degraded": ["payload_damaged"],
                "provenance": [], "data": data, "payload_damaged": problem}

    def risk_events(self, wheel_id: str) -> list[dict[str, Any]]:
        """A wheel's squeal events with only what its risk needs (``squealguard.service.risk``), oldest first.

        The shape of :meth:`events` (``kind``, ``wheel_id``, ``event_id``, ``recording_id``, ``start_ns``,
        ``end_ns``, ``data``), but ``data`` holds only ``damage`` (the column), and ``damage_by_sn_curve``,
        ``twist_source`` and ``twist_measured_rad`` for a known damage or ``damage_unknown_reason`` and
        ``twin_notes`` for an unknown one, taken out of
        the payload by SQLite (``json_extract``). Duplicate recordings are left out, as in :meth:`events`.
        Open events (``end_ns`` None) are included: the risk lists them. The risk itself reads the summaries
        (:meth:`wheel_life`), which the store builds from these rows, one recording at a time.
        """
        return self._risk_rows(f"wheel_id = ? AND {_COUNTED}", (wheel_id,), wheel_id)

    def _risk_rows(self, where: str, args: Sequence[Any], wheel_id: str) -> list[dict[str, Any]]:
        """The squeal events matching ``where`` as :meth:`risk_events` gives them."""
        by_curve, reason, notes, source, measured = _RISK_FIELDS
        query = (
            f"SELECT event_id, recording_id, start_ns, end_ns, damage, {by_curve}, {reason}, {notes}, {source}, "
            f"{measured} FROM events WHERE {where} AND kind = 'squeal' ORDER BY start_ns, event_id")
        try:
            rows = self._db.execute(query, args).fetchall()
        except sqlite3.OperationalError as exc:  # an SQLite without its JSON functions: parse the payloads
            if "json_extract" not in str(exc) and "json_valid" not in str(exc):
                raise
            return self._risk_rows_parsed(where, args, wheel_id)
        out = []
        for event_id, rid, start_ns, end_ns, damage, curves_json, why, notes_json, source, measured in rows:
            if damage is not None and not _is_number(damage):  # a damaged store: unknown, never a number
                log.warning("%s: event %s: its stored damage %r is not a number (damaged store): unknown",
                            self.path, event_id, damage)
                damage, why, curves_json = None, f"the stored damage {damage!r} is not a number", None
            data: dict[str, Any] = {"damage": damage}
            if damage is not None:  # with where its twist came from (what the damage rests on)
                data.update(damage_by_sn_curve=_json_or_none(curves_json, dict), twist_source=source,
                            twist_measured_rad=measured)
            elif end_ns is not None:
                data["damage_unknown_reason"] = why
                if notes_json is not None:  # a list (JSON text); a bare string of an older writer is one note
                    data["twin_notes"] = _json_or_none(notes_json, list) if notes_json.startswith("[") else [notes_json]
            out.append({"kind": "squeal", "wheel_id": wheel_id, "event_id": event_id, "recording_id": rid,
                        "start_ns": start_ns, "end_ns": end_ns, "data": data})
        return out

    def _risk_rows_parsed(self, where: str, args: Sequence[Any], wheel_id: str) -> list[dict[str, Any]]:
        """:meth:`_risk_rows` where SQLite has no JSON functions: the payloads parsed in Python."""
        out = []
        for payload, *columns in self._db.execute(
                "SELECT payload, event_id, kind, wheel, start_ns, end_ns, damage, resonant, recording_id FROM events "
                f"WHERE {where} AND kind = 'squeal' ORDER BY start_ns, event_id", args):
            event = self._event_of(payload, columns[:7])
            event.update(recording_id=columns[7], wheel_id=wheel_id, end_ns=columns[4], start_ns=columns[3])
            event["data"]["damage"] = columns[5] if _is_number(columns[5]) else None
            out.append(event)
        return out

    def wheel_life(self, wheel_id: str, excluding_recording: str | None = None) -> LifeSummary:
        """The summary of a wheel's counted squeal events (its risk's input), merged from one stored row per
        recording (``life_summaries``, rewritten with the recording's events); optionally but one recording's.

        Duplicate recordings are left out, as in :meth:`events`. Exact: the same sums as over the events.
        """
        life = LifeSummary()
        for rid, text in self._db.execute(
                f"SELECT recording_id, life FROM life_summaries WHERE wheel_id = ? AND recording_id IS NOT ? AND "
                f"{_COUNTED} ORDER BY recording_id", (wheel_id, excluding_recording)).fetchall():
            life.merge(self._life_of(rid, wheel_id, text))
        return life

    def _life_of(self, recording_id: str, wheel_id: str, text: str) -> LifeSummary:
        """A stored summary; rebuilt from the recording's events (with a warning) if it is damaged."""
        try:
            return LifeSummary.from_json(json.loads(text), recording_id)
        except StaleSummaryError:  # written by another version of the store: rebuilt, nothing is damaged
            return summarise(self._risk_rows("recording_id = ? AND wheel_id = ?", (recording_id, wheel_id),
                                             wheel_id))
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            log.warning("%s: the life summary of recording %s, wheel %s is damaged (%s): rebuilt from its events",
                        self.path, recording_id, wheel_id, exc)
            return summarise(self._risk_rows("recording_id = ? AND wheel_id = ?", (recording_id, wheel_id),
                                             wheel_id))

    def event_recordings(self, event_ids: list[str]) -> dict[str, str]:
        """Event id → recording id of the stored events among ``event_ids`` (to spot id collisions)."""
        out: dict[str, str] = {}
        for i in range(0, len(event_ids), 500):
            part = event_ids[i:i + 500]
            query = f"SELECT event_id, recording_id FROM events WHERE event_id IN ({', '.join('?' * len(part))})"
            out.update(dict(self._db.execute(query, part).fetchall()))
        return out

    def wheel_damage(self, wheel_id: str, excluding_recording: str | None = None) -> float:
        """Cumulative Miner damage of a wheel over every stored closed event (optionally but one recording's).

        Duplicate recordings (the same drive stored twice) are left out: each drive counts once. From the
        wheel's summaries (one row per recording).
        """
        return math.fsum(float(d) for (d,) in self._db.execute(
            f"SELECT damage FROM life_summaries WHERE wheel_id = ? AND recording_id IS NOT ? AND {_COUNTED}",
            (wheel_id, excluding_recording)))

    def wheel_unknown_damage_events(self, wheel_id: str, excluding_recording: str | None = None) -> int:
        """Stored closed squeal events of a wheel whose damage is unknown (NULL), optionally but one recording's.

        Duplicate recordings are left out, as in :meth:`wheel_damage`.
        """
        return int(self._db.execute(
            "SELECT COALESCE(SUM(unknown_damage_events), 0) FROM life_summaries WHERE wheel_id = ? AND "
            f"recording_id IS NOT ? AND {_COUNTED}", (wheel_id, excluding_recording)).fetchone()[0])

    def wheels(self) -> list[tuple[str, float, int]]:
        """(wheel id, cumulative damage, number of squeal events) of every wheel; duplicate recordings left out."""
        return [(w, float(d), int(n)) for w, d, n in self._db.execute(
            "SELECT wheel_id, COALESCE(SUM(damage), 0), SUM(squeal_events) FROM life_summaries "
            f"WHERE {_COUNTED} GROUP BY wheel_id ORDER BY wheel_id")]

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> EventStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
