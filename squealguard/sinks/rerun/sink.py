"""The Rerun sink: decimated signals, raw bands around events, spectrogram, event series, in batches.

Everything goes through ``send_columns`` in batches (a channel's blocks wait for ``batch_s`` of data time, 1 s
to a viewer and 10 s to a file, and are then done in one go; the spectrogram a few frames per call), never
sample by sample and never block by block; the entity tree is :mod:`.entities`, the text lines
:mod:`.format`, the target :mod:`.transport`.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import NDArray
from rerun.error_utils import catch_and_log_exceptions

from squealguard.detectors.events import (
    DAMAGE,
    DAMPING_RATIO,
    FREQUENCY_HZ,
    HUB_DAMPING_RATIO,
    HUB_FREQUENCY_HZ,
    RESONANT,
    TWIST_MEASURED_RAD,
    TWIST_PREDICTED_RAD,
    WHEEL_DAMAGE_TOTAL,
    Event,
)
from squealguard.ingest.blocks import NS_PER_S, Gap, SampleBlock
from squealguard.sinks.base import RunInfo, Sink
from squealguard.sinks.rerun.entities import (
    OPERATING_POINT,
    SPECTROGRAM_X_STRETCH,
    STATUS_ENTITY,
    TIMELINE,
    UNMAPPED_WHEEL,
    WheelEntities,
    build_blueprint,
    split_channel,
)
from squealguard.sinks.rerun.format import (
    HIGH_RISK_LEVELS,
    finite_number,
    format_event,
    format_risk,
    format_status,
    risk_key,
    time_value_pairs,
)
from squealguard.sinks.rerun.transport import DEFAULT_SPAWN_PORT, RerunTarget, open_stream
from squealguard.twin.resonance import RESONANCE_MAX_BANDWIDTHS

log = logging.getLogger(__name__)

APPLICATION_ID = "squealguard"

_RED = (230, 60, 60)
_ORANGE = (255, 165, 0)
_GREY = (210, 210, 210)
_BLUE = (80, 150, 255)
_MAGENTA = (255, 60, 255)
_YELLOW = (250, 220, 40)
_GREEN = (80, 200, 120)
_ROLE_COLORS = {"hub_accel": (80, 150, 255), "caliper_accel": (120, 220, 120), "microphone": (200, 160, 255)}
#: raw bands: a colour of their own per role, distinct from every envelope colour
_RAW_COLORS = {"hub_accel": (255, 165, 0), "caliper_accel": (255, 80, 170), "microphone": (250, 220, 40)}


@dataclass(frozen=True)
class RerunSinkConfig:
    """Tuning of the Rerun sink; the defaults are what ``docs/rerun.md`` describes.

    Attributes
    ----------
    fast_rate_hz
        Channels sampled faster than this are shown as a min/max envelope plus raw bands.
    envelope_bin_s
        Bin length of the min/max envelope (5 ms: 200 points/s per series).
    slow_max_rate_hz
        Slow channels are averaged down to at most this rate (100 Hz signals pass as they are).
    batch_s
        Data time collected per channel (blocks, then envelope, slow signal, raw band and spectrogram input
        computed in one go) before one ``send_columns`` call; also the most a live viewer lags behind.
        None: 1 s to a viewer (``connect``, ``spawn``), 10 s to a file (``save``: nobody waits for it, and
        fewer, larger calls cost less).
    raw
        Whether to log raw bands at all (they are most of the .rrd: ~3.7 MB per second of band at 51.2 kHz
        for two channels).
    raw_history_s
        Raw samples kept per fast channel so that a raw band can start before the event
        was confirmed.
    raw_pre_s, raw_post_s
        Raw band around each squeal event: from start − pre to end + post.
    raw_max_s
        Cap of one raw band (from its start).
    spectrogram
        Whether to log the spectrogram at all.
    spectrogram_roles
        Channel roles to take the spectrogram from, in order of preference.
    spectrogram_interval_s
        Data time between two spectrogram frames.
    spectrogram_window_s
        Time span shown by one frame.
    spectrogram_column_s
        Time per column (the PSD of the FFT frames in it is averaged); the default is the squeal detector's
        hop at 51.2 kHz (1024 samples, 20 ms), finer than a viewer shows nothing more.
    spectrogram_frames_per_call
        Spectrogram frames collected before one ``send_columns`` call.
    spectrogram_resolution_hz
        Target frequency resolution (the FFT length is the nearest power of two).
    spectrogram_max_hz
        Upper edge of the band shown.
    spectrogram_range_db
        Colour range in dB re 1 unit RMS (the same reference as ``level_db`` of squeal events).
    high_risk_levels
        Wheel risk levels (case-insensitive) logged as ERROR (the risk line, and a closed squeal's line).
    """

    fast_rate_hz: float = 1000.0
    envelope_bin_s: float = 0.005
    slow_max_rate_hz: float = 100.0
    batch_s: float | None = None
    raw: bool = True
    raw_history_s: float = 1.0
    raw_pre_s: float = 0.2
    raw_post_s: float = 0.2
    raw_max_s: float = 1.0
    spectrogram: bool = True
    spectrogram_roles: tuple[str, ...] = ("caliper_accel", "hub_accel", "microphone")
    spectrogram_interval_s: float = 1.0
    spectrogram_window_s: float = 4.0
    spectrogram_column_s: float = 0.02
    spectrogram_frames_per_call: int = 4
    spectrogram_resolution_hz: float = 50.0
    spectrogram_max_hz: float = 8000.0
    spectrogram_range_db: tuple[float, float] = (-40.0, 40.0)
    high_risk_levels: tuple[str, ...] = HIGH_RISK_LEVELS



def _as_time(ns: NDArray[np.int64]) -> NDArray[np.datetime64]:
    return np.ascontiguousarray(ns, dtype=np.int64).view("datetime64[ns]")


def _seconds_to_ns(t_s: NDArray[np.float64]) -> NDArray[np.int64]:
    return np.round(np.asarray(t_s, dtype=np.float64) * NS_PER_S).astype(np.int64)


#: Viridis as a degree-6 polynomial per channel (Matt Zucker's fit; within 4/255 of matplotlib's table):
#: importing matplotlib for one colour map would cost the replay a second and more.
_VIRIDIS_POLY = np.array([
    [0.2777273272234177, 0.005407344544966578, 0.3340998053353061],
    [0.1050930431085774, 1.404613529898575, 1.384590162594685],
    [-0.3308618287255563, 0.214847559468213, 0.09509516302823659],
    [-4.634230498983486, -5.799100973351585, -19.33244095627987],
    [6.228269936347081, 14.17993336680509, 56.69055260068105],
    [4.776384997670288, -13.74514537774601, -65.35303263337234],
    [-5.435455855934631, 4.645852612178535, 26.3124352495832]])


@functools.cache
def _viridis() -> NDArray[np.uint8]:
    """Viridis as a 256 × 3 uint8 table (Rerun 0.41 has no colour map for a single-channel Image)."""
    t = np.linspace(0.0, 1.0, 256)[:, None]
    rgb = sum(_VIRIDIS_POLY[k] * t**k for k in range(len(_VIRIDIS_POLY)))
    return np.ascontiguousarray(np.clip(np.round(rgb * 255.0), 0, 255), dtype=np.uint8)


def iso_time(t_ns: int) -> str:
    """``2026-06-01T08:00:07.160Z``: the full UTC time (ms) that starts every text row."""
    return f"{np.datetime_as_string(np.datetime64(int(t_ns), 'ns'), unit='ms')}Z"


# --------------------------------------------------------------------------------------------
# per-channel and per-wheel state


class _Batch:
    """Rows of one entity collected for one ``send_columns`` call."""

    __slots__ = ("first_ns", "last_ns", "path", "rows", "times", "values")

    def __init__(self, path: str) -> None:
        self.path = path
        self.times: list[NDArray[np.int64]] = []
        self.values: list[NDArray[np.float64]] = []
        self.first_ns = 0
        self.last_ns = 0
        self.rows = 0

    def add(self, times: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        if not self.rows:
            self.first_ns = int(times[0])
        self.last_ns = int(times[-1])
        self.times.append(times)
        self.values.append(values)
        self.rows += len(times)

    def take(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        times = self.times[0] if len(self.times) == 1 else np.concatenate(self.times)
        values = self.values[0] if len(self.values) == 1 else np.concatenate(self.values)
        self.times, self.values, self.rows = [], [], 0
        return times, values


@dataclass
class _Channel:
    """State of one input channel: its blocks wait in ``pending`` until a batch's worth of data time is there,
    then they are decimated, scanned for raw bands and fed to the spectrogram in one go (``_flush_channel``)."""

    wheel: str
    role: str
    fast: bool
    path: str
    pending: list[SampleBlock] = field(default_factory=list)
    pending_t0_ns: int = 0
    raw_batch: _Batch | None = None
    ring: deque[tuple[SampleBlock, int]] = field(default_factory=deque)  # (block, its end_ns), the last raw_history_s
    raw_until_ns: int = -(2**62)
    raw_last_ns: int | None = None
    period_ns: float = 0.0
    processed_ns: int = -(2**62)  # end of the last block processed


class _Spectrogram:
    """Scrolling spectrogram of one channel: columns of averaged Hann-window PSDs in dB, kept as RGB.

    Only the new columns of a frame go through the colour map; the older ones scroll left as they are.
    """

    def __init__(self, role: str, rate_hz: float, config: RerunSinkConfig) -> None:
        self.role = role
        self.rate_hz = rate_hz
        self.n_fft = max(16, int(2 ** round(math.log2(rate_hz / config.spectrogram_resolution_hz))))
        self.df = rate_hz / self.n_fft
        self.n_rows = min(self.n_fft // 2, int(config.spectrogram_max_hz / self.df)) + 1
        self.frames = max(1, round(config.spectrogram_column_s * rate_hz / self.n_fft))
        self.col_len = self.n_fft * self.frames
        self.col_ns = self.col_len * NS_PER_S / rate_hz
        self.n_cols = max(2, round(config.spectrogram_window_s * NS_PER_S / self.col_ns))
        self.window = np.hanning(self.n_fft)
        self.scale = 2.0 / float(self.window.sum()) ** 2  # |X|² → (tone RMS)²
        self.floor_db, self.top_db = config.spectrogram_range_db
        self.interval_ns = round(config.spectrogram_interval_s * NS_PER_S)
        #: the frame as RGB (rows × columns × 3); replaced, never written in place (sent frames keep theirs)
        self.image = self.rgb(np.full((self.n_rows, self.n_cols), self.floor_db, dtype=np.float32))
        self.pending: list[NDArray[np.float64]] = []
        self.pending_n = 0
        self.pending_t0_ns = 0
        self.expected_ns: int | None = None
        self.last_col_end_ns: int | None = None
        self.next_emit_ns: int | None = None
        self.new_columns = 0
        self.top_hz = (self.n_rows - 1) * self.df
        self.window_s = self.n_cols * self.col_ns / NS_PER_S
        self.format = rr.components.ImageFormat(width=self.n_cols, height=self.n_rows, color_model="RGB",
                                                channel_datatype="U8")
        #: frames computed and not yet sent: (time of the newest column's end, RGB image)
        self.outbox: list[tuple[int, NDArray[np.uint8]]] = []

    def rgb(self, image_db: NDArray[np.float32]) -> NDArray[np.uint8]:
        """dB values through the Viridis colour map, ``spectrogram_range_db`` spanning it."""
        index = np.clip((image_db - self.floor_db) * (255.0 / (self.top_db - self.floor_db)), 0.0, 255.0)
        return _viridis()[index.astype(np.uint8)]

    def _scroll_in(self, columns_rgb: NDArray[np.uint8]) -> None:
        n = columns_rgb.shape[1]
        if n >= self.n_cols:
            self.image = np.ascontiguousarray(columns_rgb[:, -self.n_cols:])
        else:
            self.image = np.concatenate([self.image[:, n:], columns_rgb], axis=1)
        self.new_columns += n

    def row_of(self, frequency_hz: float) -> float:
        """Image y coordinate (pixels from the top edge) of the centre of the row holding ``frequency_hz``."""
        return self.n_rows - 1 - frequency_hz / self.df + 0.5

    def feed(self, t0_ns: int, end_ns: int, samples: NDArray[np.float64]) -> None:
        if self.expected_ns is not None and abs(t0_ns - self.expected_ns) > NS_PER_S / (2 * self.rate_hz):
            self._jump(t0_ns)
        if not self.pending_n:
            self.pending_t0_ns = t0_ns
        self.pending.append(samples)
        self.pending_n += len(samples)
        self.expected_ns = end_ns
        if self.next_emit_ns is None:
            self.next_emit_ns = t0_ns + self.interval_ns

    def _jump(self, t_ns: int) -> None:
        """A gap (or overlap) in the input: drop the partial column, blank the missing time."""
        self.pending, self.pending_n = [], 0
        if self.last_col_end_ns is not None and t_ns > self.last_col_end_ns:
            blank = min(self.n_cols, round((t_ns - self.last_col_end_ns) / self.col_ns))
            if blank:
                self._scroll_in(np.broadcast_to(_viridis()[0], (self.n_rows, blank, 3)))
        self.last_col_end_ns = t_ns

    def due(self, now_ns: int) -> bool:
        return self.next_emit_ns is not None and now_ns >= self.next_emit_ns

    def compute(self, now_ns: int) -> bool:
        """Turn the pending samples into columns; True if the image changed."""
        while self.next_emit_ns is not None and self.next_emit_ns <= now_ns:
            self.next_emit_ns += self.interval_ns
        n_full = self.pending_n // self.col_len
        if n_full:
            x = self.pending[0] if len(self.pending) == 1 else np.concatenate(self.pending)
            used = n_full * self.col_len
            rest = x[used:]
            frames = x[:used].reshape(n_full * self.frames, self.n_fft)
            if not np.isfinite(frames).all():
                frames = np.nan_to_num(frames, nan=0.0, posinf=0.0, neginf=0.0)
            spectrum = np.fft.rfft(frames * self.window, axis=1)[:, : self.n_rows]
            power = (spectrum.real**2 + spectrum.imag**2).reshape(n_full, self.frames, self.n_rows).mean(axis=1)
            columns = (10.0 * np.log10(power * self.scale + 1e-30)).astype(np.float32)[:, ::-1].T
            self._scroll_in(self.rgb(columns[:, -self.n_cols:]))
            self.last_col_end_ns = self.pending_t0_ns + round(used * NS_PER_S / self.rate_hz)
            self.pending = [rest] if len(rest) else []
            self.pending_t0_ns = self.last_col_end_ns
            self.pending_n = len(rest)
        changed = self.new_columns > 0
        self.new_columns = 0
        return changed


@dataclass
class _Wheel:
    """State of one wheel's entity tree."""

    entities: WheelEntities
    squeal_number: dict[str, int] = field(default_factory=dict)
    track_last_ns: dict[str, int] = field(default_factory=dict)
    marked: set[tuple[str, str]] = field(default_factory=set)
    hub_times: set[int] = field(default_factory=set)
    last_zeta: float | None = None
    windows: dict[str, list[int]] = field(default_factory=dict)
    channels: list[_Channel] = field(default_factory=list)
    spectrogram: _Spectrogram | None = None
    spectrogram_role: str | None = None  # the best-ranked role of ``spectrogram_roles`` seen so far
    risk_logged: tuple[Any, ...] | None = None  # risk_key of the risk last logged on /<wheel>/risk
    table_rows: list[str] = field(default_factory=list)  # markdown lines of /<wheel>/event_table


# --------------------------------------------------------------------------------------------
# the sink


class RerunSink(Sink):
    """Logs the run to Rerun (see the module docstring for the entity tree).

    Parameters
    ----------
    target
        ``RerunTarget`` or ``("save", path)`` | ``("connect", url)`` | ``("spawn", None)``.
    wheels
        Only log these wheels (all wheels if None).
    config
        Tuning; defaults as documented in ``docs/rerun.md``.
    strict
        Rerun strict mode for everything this sink logs: True raises on any logging error
        (use it in tests), False/None only warns (the pipeline must not be stopped by a
        display problem); None also leaves Rerun's global default (``RERUN_STRICT``) in charge.
    spawn_timeout_s
        How long ``spawn`` waits for the viewer to listen.
    """

    name = "rerun"

    def __init__(self, target: RerunTarget | tuple[str, str | os.PathLike[str] | None], *,
                 wheels: Iterable[str] | None = None, config: RerunSinkConfig | None = None,
                 strict: bool | None = None, spawn_timeout_s: float = 15.0) -> None:
        self.target = RerunTarget.of(target)
        self.wheel_filter = None if wheels is None else frozenset(wheels)
        self.config = config or RerunSinkConfig()
        batch_s = self.config.batch_s
        if batch_s is None:
            batch_s = 10.0 if self.target.mode == "save" else 1.0
        self._batch_ns = batch_s * NS_PER_S
        self.strict = strict
        self.spawn_timeout_s = spawn_timeout_s
        self.stream: rr.RecordingStream | None = None
        self.run: RunInfo | None = None
        self.viewer_pid: int | None = None
        self._wheels: dict[str, _Wheel] = {}
        self._channels: dict[str, _Channel | None] = {}
        self._blueprint_wheels: list[str] = []
        self._styled: set[str] = set()
        self._pending_status: list[tuple[str, str]] = []
        self._latest_ns: int | None = None
        self._first_squeal_ns: int | None = None
        self._table_of: dict[str, _Wheel] = {}  # text-log path → the wheel whose event table lists its rows
        self._closed = False
        self._counts = {"blocks": 0, "gaps": 0, "events": 0, "text_rows": 0, "raw_samples": 0,
                        "envelope_rows": 0, "spectrogram_frames": 0, "status": 0, "errors": 0}
        self._last_error: str | None = None

    # ---- Sink interface -------------------------------------------------------------------

    def open(self, run: RunInfo) -> None:
        """Create the recording stream, attach the target, send the blueprint.

        Raises
        ------
        RerunSinkError
            If the .rrd file cannot be created or the viewer cannot be started.
        """
        os.environ["RERUN_TELEMETRY_ENABLED"] = "false"
        self.run = run
        with self._strict_scope() if self.strict else contextlib.nullcontext():
            stream, self.viewer_pid = open_stream(self.target, APPLICATION_ID, run.run_id,
                                                  spawn_timeout_s=self.spawn_timeout_s)
            self._blueprint_wheels = [w for w in run.wheels if self._accepts(w)]
            self.stream = stream
            self._send_blueprint()
            stream.send_recording_name(f"{run.vehicle} {run.run_id}".strip())
            stream.send_property("squealguard", rr.AnyValues(
                vehicle=run.vehicle, source=run.source, live=run.live,
                wheels=[f"{name}={ident}" for name, ident in run.wheels.items()] or [""]))
            for wheel in self._blueprint_wheels:
                self._wheel(wheel)

    def on_block(self, item: SampleBlock | Gap) -> None:
        """Decimate and batch a block (or mark a gap)."""
        if self.stream is None or self._closed:
            return
        self._guarded("on_block", self._on_gap if isinstance(item, Gap) else self._on_block, item)

    def on_event(self, event: Event) -> None:
        """Log an event: text line, frequency/twist/damage points, markers, raw band."""
        if self.stream is None or self._closed or not self._accepts(event.wheel):
            return
        self._guarded("on_event", self._on_event, event)

    def on_status(self, status: Mapping[str, Any]) -> None:
        """Log the status as one text line on ``/status``."""
        if self.stream is None or self._closed:
            return
        self._guarded("on_status", self._on_status, status)

    def health(self) -> dict[str, Any]:
        """Target, counters and the last logging error."""
        return {"target": self.target.describe(), "open": self.stream is not None and not self._closed,
                "viewer_pid": self.viewer_pid, **self._counts, "last_error": self._last_error}

    def close(self) -> None:
        """Flush everything and finalise the target (the .rrd footer for ``save``)."""
        if self.stream is None or self._closed:
            return
        self._guarded("close", self._flush_all)
        if self.target.mode == "save":
            self._guarded("close", lambda: self._send_blueprint(final=True))
        stream = self.stream
        self._closed = True
        try:
            stream.flush(timeout_sec=60.0 if self.target.mode == "save" else 5.0)
        except Exception as exc:  # the viewer went away: report, do not raise into the pipeline
            self._error("close", exc)
        stream.disconnect()
        if self.target.mode != "save" and self._first_squeal_ns is not None and not (self.run and self.run.live):
            self._cursor_to_first_squeal()

    def _cursor_to_first_squeal(self, timeout_s: float = 3.0) -> None:
        """After a replay into a viewer: its time cursor 1 s into the first squeal, paused (the viewer's gRPC
        control API, ``rerun.experimental.ViewerClient``: a blueprint cannot do it in Rerun 0.41). Best effort,
        in a daemon thread given ``timeout_s``: a plain gRPC server without a viewer, or an old viewer, may not
        answer, and that must not hold up the end of the replay."""
        url = self.target.arg if self.target.mode == "connect" else \
            f"rerun+http://127.0.0.1:{DEFAULT_SPAWN_PORT}/proxy"
        t_ns = int(self._first_squeal_ns or 0) + NS_PER_S
        recording = f"Recording:{APPLICATION_ID}:{self.run.run_id if self.run else ''}"

        def point() -> None:
            try:
                from rerun.experimental import ViewerClient

                ViewerClient.connect(str(url)).set_time(TIMELINE, timestamp=np.datetime64(t_ns, "ns"),
                                                        play_state="paused", recording=recording)
            except Exception as exc:  # not every server is a viewer
                log.info("rerun sink: could not put the viewer's time cursor on the first squeal: %r", exc)

        thread = threading.Thread(target=point, name="rerun-cursor", daemon=True)
        thread.start()
        thread.join(timeout_s)

    # ---- strictness and errors ------------------------------------------------------------

    def _strict_scope(self) -> catch_and_log_exceptions:
        return catch_and_log_exceptions(context="RerunSink", strict=self.strict)

    def _guarded(self, what: str, function: Callable[..., None], *args: Any) -> None:
        if self.strict:
            with self._strict_scope():
                function(*args)
            return
        try:
            function(*args)
        except Exception as exc:  # a display problem must not stop the pipeline
            self._error(what, exc)

    def _error(self, what: str, exc: BaseException) -> None:
        self._counts["errors"] += 1
        self._last_error = f"{what}: {exc!r}"
        if self._counts["errors"] <= 5:
            log.warning("rerun sink %s failed: %r", what, exc)

    def _accepts(self, wheel: str) -> bool:
        return self.wheel_filter is None or wheel in self.wheel_filter

    # ---- low-level logging ----------------------------------------------------------------

    def _send(self, path: str, times_ns: NDArray[np.int64], columns: Iterable[Any]) -> None:
        assert self.stream is not None
        self.stream.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, timestamp=_as_time(times_ns))],
                                 columns=columns, strict=self.strict)

    def _scalars(self, path: str, times_ns: NDArray[np.int64], values: NDArray[np.float64]) -> None:
        if len(times_ns):
            self._send(path, times_ns, rr.Scalars.columns(scalars=np.ascontiguousarray(values, dtype=np.float64)))

    def _point(self, path: str, t_ns: int, value: float) -> None:
        self._scalars(path, np.array([t_ns], dtype=np.int64), np.array([value]))

    def _text(self, path: str, t_ns: int, text: str, level: str) -> None:
        """One text row; the body starts with the row's full UTC time (the view's own time column is hidden:
        it is too narrow to show a timestamp)."""
        stamp = iso_time(t_ns)
        self._send(path, np.array([t_ns], dtype=np.int64), rr.TextLog.columns(text=[f"{stamp}  {text}"], level=[level]))
        w = self._table_of.get(path)
        if w is not None:  # the wheel's event table: every row so far, whatever the time cursor
            w.table_rows.append(f"- **{stamp.replace('T', ' ')[:-1]}** {level}: {text}")
            assert self.stream is not None
            self.stream.log(w.entities.event_table, rr.TextDocument(
                "\n".join([f"**{w.entities.wheel}**: {len(w.table_rows)} rows, times UTC; newest last", "",
                            *w.table_rows]), media_type="text/markdown"), static=True, strict=self.strict)
        self._counts["text_rows"] += 1

    def _clear(self, path: str, t_ns: int) -> None:
        """A hole in a line: scalar plots treat a Clear as a discontinuity."""
        self._send(path, np.array([t_ns], dtype=np.int64), rr.Clear.columns(is_recursive=[False]))

    def _style(self, path: str, *archetypes: Any) -> None:
        if path in self._styled:
            return
        assert self.stream is not None
        for archetype in archetypes:
            self.stream.log(path, archetype, static=True, strict=self.strict)
        self._styled.add(path)

    def _lines(self, path: str, names: str | list[str], color: Sequence[int] | list[Sequence[int]],
               width: float = 1.5, points: bool = False, step: bool = False, marker: str = "circle",
               marker_size: float = 3.0) -> None:
        if path in self._styled:
            return
        n = 1 if isinstance(names, str) else len(names)
        colors = [color] * n if not isinstance(color[0], (list, tuple)) else color
        archetypes: list[Any] = [rr.SeriesLines(names=names, colors=colors, widths=[width] * n,
                                                interpolation_mode="StepAfter" if step else None)]
        if points:
            archetypes.append(rr.SeriesPoints(names=names, colors=colors, markers=[marker] * n,
                                              marker_sizes=[marker_size] * n))
        self._style(path, *archetypes)

    def _dots(self, path: str, name: str, color: Sequence[int], marker: str = "circle", size: float = 4.0) -> None:
        self._style(path, rr.SeriesPoints(names=name, colors=[color], markers=[marker], marker_sizes=[size]))

    # ---- wheels and channels --------------------------------------------------------------

    def _wheel(self, wheel: str) -> _Wheel:
        state = self._wheels.get(wheel)
        if state is None:
            state = self._wheels[wheel] = _Wheel(WheelEntities(wheel))
            e = state.entities
            self._table_of.update(dict.fromkeys((e.events, e.risk, e.gaps), state))
            self._lines(e.hub_rim, "hub–rim mode [Hz]", _GREY, width=2.0, points=True, step=True,
                        marker="square", marker_size=3.0)
            self._lines(e.resonance_band, [f"resonance band low (f_H − {RESONANCE_MAX_BANDWIDTHS:g}B) [Hz]",
                                           f"resonance band high (f_H + {RESONANCE_MAX_BANDWIDTHS:g}B) [Hz]"],
                        _ORANGE, width=1.0, step=True)
            if wheel != UNMAPPED_WHEEL and wheel not in self._blueprint_wheels:
                self._blueprint_wheels.append(wheel)
                self._send_blueprint()
        return state

    def _send_blueprint(self, *, final: bool = False) -> None:
        """One blueprint store, made active and default (a viewer that has an older squealguard blueprint
        switches to this one; a default_blueprint alone would not). A saved file gets exactly one, at
        ``close``, when the first squeal is known (the time panel marks it)."""
        if self.target.mode == "save" and not final:
            return
        assert self.stream is not None
        shape = next(((w.spectrogram.n_rows, w.spectrogram.n_cols) for w in self._wheels.values()
                      if w.spectrogram is not None), None)
        self.stream.send_blueprint(build_blueprint(self._blueprint_wheels, live=bool(self.run and self.run.live),
                                                   first_squeal_ns=self._first_squeal_ns, spectrogram_shape=shape),
                                   make_active=True, make_default=True)

    def _channel(self, block: SampleBlock) -> _Channel | None:
        key = block.channel
        if key in self._channels:
            return self._channels[key]
        wheel, role = split_channel(block.channel)
        if not self._accepts(wheel):
            self._channels[key] = None
            return None
        w = self._wheel(wheel)
        e = w.entities
        fast = block.sample_rate_hz > self.config.fast_rate_hz
        unit = block.unit or "1"
        if role in OPERATING_POINT:
            path = e.operating_point(role)
            self._lines(path, f"{role} [{unit}]", _GREEN if role == "wheel_speed" else _YELLOW
                        if role == "brake_pressure" else _RED)
        else:
            path = e.signal(role)
            color = _ROLE_COLORS.get(role, _BLUE)
            if fast:
                self._lines(path, [f"{role} min [{unit}]", f"{role} max [{unit}]"], color, width=1.0)
                self._lines(e.raw(role), f"{role} raw [{unit}]", _RAW_COLORS.get(role, _ORANGE), width=1.0)
            else:
                self._lines(path, f"{role} [{unit}]", color)
        channel = _Channel(wheel, role, fast and role not in OPERATING_POINT, path,
                           period_ns=NS_PER_S / block.sample_rate_hz)
        if channel.fast:
            w.channels.append(channel)
            roles = self.config.spectrogram_roles
            if self.config.spectrogram and role in roles and (
                    w.spectrogram_role is None or roles.index(role) < roles.index(w.spectrogram_role)):
                w.spectrogram_role = role
        self._channels[key] = channel
        return channel

    # ---- blocks ---------------------------------------------------------------------------

    def _on_block(self, block: SampleBlock) -> None:
        """Keep the block; a batch's worth of data time is processed at once (``_flush_channel``)."""
        try:
            channel = self._channels[block.channel]
        except KeyError:
            channel = self._channel(block)
        if channel is None or not block.samples.shape[0]:
            return
        self._counts["blocks"] += 1
        end = block.end_ns
        if self._latest_ns is None:
            self._latest_ns = end
            self._flush_status()
        elif end > self._latest_ns:
            self._latest_ns = end
        pending = channel.pending
        if not pending:
            channel.pending_t0_ns = block.t0_ns
        pending.append(block)
        if end - channel.pending_t0_ns >= self._batch_ns:
            self._flush_channel(channel)

    def _flush_channel(self, channel: _Channel) -> None:
        """The channel's pending blocks: envelope or slow values in one ``send_columns``, then (fast channels)
        the raw bands and the spectrogram input, block by block in time order."""
        blocks, channel.pending = channel.pending, []
        if blocks:
            times, values = self._decimate(channel, blocks)
            self._scalars(channel.path, times, values)
            if channel.fast:
                w = self._wheels[channel.wheel]
                raw, spectrogram = self.config.raw, channel.role == w.spectrogram_role
                for block in blocks:
                    end = block.end_ns
                    if raw:
                        self._raw_ring(channel, block, end, w)
                    if spectrogram:
                        self._spectrogram_feed(w, block, end)
                channel.processed_ns = end
                if w.windows:  # forget the windows every channel of the wheel is past (each has its own pace)
                    cfg = self.config
                    stale = min(c.processed_ns for c in w.channels) - round(
                        (2 * cfg.raw_history_s + cfg.raw_max_s) * NS_PER_S)
                    for key in [k for k, (_, hi) in w.windows.items() if hi < stale]:
                        del w.windows[key]
        if channel.raw_batch is not None and channel.raw_batch.rows:
            times, values = channel.raw_batch.take()
            self._scalars(channel.raw_batch.path, times, values)

    def _decimate(self, channel: _Channel, blocks: list[SampleBlock]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Rows of the blocks (times, values) as one array each: ``[min, max]`` per ``envelope_bin_s`` of a fast
        channel, the average over at most ``1 / slow_max_rate_hz`` of a slow one; bins start at each block's first
        sample. Blocks of the same length and rate are done together as one 2-D array."""
        times: list[NDArray[np.int64]] = []
        values: list[NDArray[np.float64]] = []
        i = 0
        while i < len(blocks):
            n, rate = blocks[i].samples.shape[0], blocks[i].sample_rate_hz
            j = i + 1
            while j < len(blocks) and blocks[j].samples.shape[0] == n and blocks[j].sample_rate_hz == rate:
                j += 1
            run = blocks[i:j]
            x = np.stack([b.samples for b in run]).astype(np.float64, copy=False)  # (blocks, samples)
            t0 = np.fromiter((b.t0_ns for b in run), dtype=np.int64, count=len(run))
            if channel.fast:
                bin_n = max(1, round(rate * self.config.envelope_bin_s))
                starts = np.arange(0, n, bin_n)
                stops = np.minimum(starts + bin_n, n)
                if n % bin_n == 0:
                    bins = x.reshape(len(run), n // bin_n, bin_n)
                    low, high = np.fmin.reduce(bins, axis=2), np.fmax.reduce(bins, axis=2)
                else:
                    low, high = np.fmin.reduceat(x, starts, axis=1), np.fmax.reduceat(x, starts, axis=1)
                offsets = np.round((starts + stops - 1) * (0.5 * NS_PER_S / rate)).astype(np.int64)
                values.append(np.stack([low, high], axis=-1).reshape(-1, 2))
                self._counts["envelope_rows"] += low.size
            else:
                bin_n = max(1, math.ceil(rate / self.config.slow_max_rate_hz - 1e-9))
                if bin_n == 1:
                    offsets = np.round(np.arange(n) * (NS_PER_S / rate)).astype(np.int64)
                    values.append(x.reshape(-1))
                else:
                    starts = np.arange(0, n, bin_n)
                    counts = np.minimum(starts + bin_n, n) - starts
                    offsets = np.round((starts + (counts - 1) / 2) * (NS_PER_S / rate)).astype(np.int64)
                    values.append((np.add.reduceat(x, starts, axis=1) / counts).reshape(-1))
            times.append((t0[:, None] + offsets[None, :]).reshape(-1))
            i = j
        if len(times) == 1:
            return times[0], values[0]
        return np.concatenate(times), np.concatenate(values)

    def _on_gap(self, gap: Gap) -> None:
        wheel, role = split_channel(gap.channel)
        if not self._accepts(wheel):
            return
        self._counts["gaps"] += 1
        w = self._wheel(wheel)
        channel = self._channels.get(gap.channel)
        path = channel.path if channel is not None else (
            w.entities.operating_point(role) if role in OPERATING_POINT else w.entities.signal(role))
        if channel is not None:
            self._flush_channel(channel)
        self._clear(path, gap.start_ns)
        self._text(w.entities.gaps, gap.start_ns,
                   f"gap in {gap.channel}: {gap.duration_s:.3f} s" + (f" ({gap.reason})" if gap.reason else ""),
                   "WARN")

    # ---- raw band -------------------------------------------------------------------------

    def _raw_ring(self, channel: _Channel, block: SampleBlock, end_ns: int, w: _Wheel) -> None:
        ring = channel.ring
        ring.append((block, end_ns))
        horizon = end_ns - round(self.config.raw_history_s * NS_PER_S)
        while len(ring) > 1 and ring[0][1] <= horizon:
            ring.popleft()
        if w.windows:
            self._log_raw(channel, block, end_ns, w)

    def _log_raw(self, channel: _Channel, block: SampleBlock, end: int, w: _Wheel) -> None:
        t0, n, rate = block.t0_ns, block.samples.shape[0], block.sample_rate_hz
        for lo, hi in sorted(w.windows.values()):
            lo = max(lo, channel.raw_until_ns, t0)
            hi = min(hi, end)
            if hi <= lo:
                continue
            i0 = max(0, math.ceil((lo - t0) * rate / NS_PER_S - 1e-6))
            i1 = min(n, math.ceil((hi - t0) * rate / NS_PER_S - 1e-6))
            if i1 <= i0:
                continue
            times = t0 + np.round(np.arange(i0, i1) * (NS_PER_S / rate)).astype(np.int64)
            if channel.raw_last_ns is not None and times[0] - channel.raw_last_ns > 1.5 * channel.period_ns:
                self._clear(self._wheels[channel.wheel].entities.raw(channel.role),
                            channel.raw_last_ns + round(channel.period_ns))
            if channel.raw_batch is None:
                channel.raw_batch = _Batch(w.entities.raw(channel.role))
            channel.raw_batch.add(times, np.asarray(block.samples[i0:i1], dtype=np.float64))
            channel.raw_last_ns = int(times[-1])
            channel.raw_until_ns = int(times[-1]) + 1
            self._counts["raw_samples"] += i1 - i0

    def _raw_window(self, w: _Wheel, event: Event) -> None:
        """The raw band of a squeal event: what the ring buffer (blocks already processed) holds of it now; the
        channels' pending blocks follow when they are processed."""
        cfg = self.config
        if not cfg.raw:
            return
        lo = event.start_ns - round(cfg.raw_pre_s * NS_PER_S)
        cap = lo + round(cfg.raw_max_s * NS_PER_S)
        hi = cap if event.end_ns is None else min(cap, event.end_ns + round(cfg.raw_post_s * NS_PER_S))
        w.windows[event.event_id] = [lo, hi]
        for channel in w.channels:
            for block, end_ns in channel.ring:
                self._log_raw(channel, block, end_ns, w)

    # ---- spectrogram ----------------------------------------------------------------------

    def _spectrogram_feed(self, w: _Wheel, block: SampleBlock, end: int) -> None:
        spec = w.spectrogram
        if spec is None or spec.role != w.spectrogram_role:
            # a better-ranked channel appeared later: its spectrogram from here on (what the other one computed
            # is sent; its blank first frame alone is dropped, the new one has its own)
            if spec is not None and spec.last_col_end_ns is not None:
                self._flush_spectrogram(w)
            spec = w.spectrogram = self._new_spectrogram(w, block)
        elif spec.rate_hz != block.sample_rate_hz:
            self._emit_spectrogram(w)
            self._flush_spectrogram(w)
            spec = w.spectrogram = self._new_spectrogram(w, block)
        spec.feed(block.t0_ns, end, np.asarray(block.samples, dtype=np.float64))
        if spec.due(end):
            self._emit_spectrogram(w, end)

    def _new_spectrogram(self, w: _Wheel, block: SampleBlock) -> _Spectrogram:
        """A spectrogram of the block's channel, its blank first frame at the first sample (the view is never
        empty) and its static styling: colour map and range, frequency labels and grid lines, time labels."""
        role = split_channel(block.channel)[1]
        spec = _Spectrogram(role, block.sample_rate_hz, self.config)
        spec.outbox.append((block.t0_ns, spec.image))
        e = w.entities
        step_hz = 1000.0 if spec.top_hz > 3000 else 500.0 if spec.top_hz > 1000 else 100.0
        freqs = np.arange(0.0, spec.top_hz + 1e-9, step_hz)
        y = np.array([spec.row_of(f) for f in freqs])
        assert self.stream is not None
        log = self.stream.log
        # wider than tall, like the view it is in (the view's origin is the wheel, so this transform applies)
        log(e.spectrogram, rr.Transform3D(scale=[SPECTROGRAM_X_STRETCH, 1.0, 1.0]), static=True, strict=self.strict)
        bar_x = spec.n_cols + 0.04 * spec.n_cols
        bar_w = max(2, round(0.03 * spec.n_cols))
        ramp = np.linspace(spec.top_db, spec.floor_db, spec.n_rows, dtype=np.float32)[:, None]
        log(e.spectrogram_colour_bar, rr.Image(np.repeat(spec.rgb(ramp), bar_w, axis=1)), static=True,
            strict=self.strict)
        log(e.spectrogram_colour_bar, rr.Transform3D(translation=[bar_x, 0.0, 0.0]), static=True, strict=self.strict)
        log(e.spectrogram_colour_bar_labels, rr.Points2D(
            [[bar_w + 1.0, 0.5], [bar_w + 1.0, spec.n_rows / 2], [bar_w + 1.0, spec.n_rows - 0.5]], radii=[-2.0],
            colors=[(230, 230, 230)], labels=[f"{spec.top_db:+g} dB", f"{(spec.top_db + spec.floor_db) / 2:+g} dB",
                                              f"{spec.floor_db:+g} dB"], show_labels=True),
            static=True, strict=self.strict)
        log(e.spectrogram_frequency_axis, rr.Points2D(
            np.column_stack([np.full(len(y), -0.5), y]), radii=[-2.0], colors=[(230, 230, 230)],
            labels=[f"{f / 1000:g} kHz" if f else "0 Hz" for f in freqs], show_labels=True),
            static=True, strict=self.strict)
        log(e.spectrogram_grid, rr.LineStrips2D([[[0.0, v], [float(spec.n_cols), v]] for v in y], radii=[-0.5],
                                                colors=[(255, 255, 255, 70)]), static=True, strict=self.strict)
        log(e.spectrogram_time_axis, rr.Points2D(
            [[0.0, spec.n_rows + 9.0], [float(spec.n_cols), spec.n_rows + 9.0]], radii=[-2.0],
            colors=[(230, 230, 230)], labels=[f"−{spec.window_s:g} s", "time cursor"], show_labels=True),
            static=True, strict=self.strict)
        return spec

    def _emit_spectrogram(self, w: _Wheel, now_ns: int | None = None) -> None:
        spec = w.spectrogram
        if spec is None:
            return
        changed = spec.compute(now_ns if now_ns is not None else (spec.expected_ns or 0))
        if changed and spec.last_col_end_ns is not None:
            spec.outbox.append((spec.last_col_end_ns, spec.image))
        if len(spec.outbox) >= self.config.spectrogram_frames_per_call:
            self._flush_spectrogram(w)

    def _flush_spectrogram(self, w: _Wheel) -> None:
        """The frames collected so far as one ``send_columns`` of RGB images."""
        spec = w.spectrogram
        if spec is None or not spec.outbox:
            return
        times = np.array([t for t, _ in spec.outbox], dtype=np.int64)
        buffers = [image.reshape(-1).view(np.uint8) for _, image in spec.outbox]
        spec.outbox = []
        self._send(w.entities.spectrogram, times,
                   rr.Image.columns(buffer=buffers, format=[spec.format] * len(buffers)))
        self._counts["spectrogram_frames"] += len(buffers)

    # ---- events ---------------------------------------------------------------------------

    def _on_event(self, event: Event) -> None:
        self._counts["events"] += 1
        w = self._wheel(event.wheel)
        number = None
        if event.kind == "squeal":
            number = self._on_squeal(w, event)
        elif event.kind == "hub_mode":
            f, zeta = finite_number(event.data, FREQUENCY_HZ), finite_number(event.data, DAMPING_RATIO)
            if f is not None:
                self._hub_point(w, event.end_ns if event.end_ns is not None else event.start_ns, f, zeta)
        elif event.kind == "hub_mode_drift":
            f = finite_number(event.data, FREQUENCY_HZ)
            if f is not None:
                self._hub_point(w, event.start_ns, f, None)
                self._marker(w, event, "hub_mode_drift", f)
        t_ns = event.start_ns if event.end_ns is None else event.end_ns
        risk = None
        closed_squeal = event.kind == "squeal" and event.end_ns is not None
        if closed_squeal:  # the pipeline refreshes the wheel's risk from the store at each closed squeal
            wheels = self._state_wheels()
            if wheels is not None and isinstance(wheels.get(event.wheel), Mapping):
                risk = wheels[event.wheel].get("risk")
        text, level = format_event(event, number, self.config.high_risk_levels, risk)
        self._text(w.entities.events, t_ns, text, level)
        if risk is not None:
            self._log_risk(event.wheel, risk, t_ns)

    def _on_squeal(self, w: _Wheel, event: Event) -> int:
        e, d, key = w.entities, event.data, event.event_id
        number = w.squeal_number.setdefault(key, len(w.squeal_number))
        if self._first_squeal_ns is None or event.start_ns < self._first_squeal_ns:
            self._first_squeal_ns = event.start_ns
        path = e.squeal(number)
        self._lines(path, f"squeal {number} [Hz]", _RED, width=2.0, points=True, marker_size=2.5)
        track = time_value_pairs(d.get("frequency_track"))
        f = finite_number(d, FREQUENCY_HZ)
        if not len(track) and f is not None:
            times = [event.start_ns] if event.end_ns is None else [event.start_ns, event.end_ns]
            track_ns = np.array(times, dtype=np.int64)
            track_f = np.full(len(times), f)
        else:
            track_ns, track_f = _seconds_to_ns(track[:, 0]), track[:, 1]
        if len(track_ns):
            new = track_ns > w.track_last_ns.get(key, -(2**62))
            if new.any():
                self._scalars(path, track_ns[new], track_f[new])
                w.track_last_ns[key] = int(track_ns[new].max())
        if f is None and len(track_f):
            f = float(track_f[0])
        if f is not None:
            self._marker(w, event, "squeal", f)
            if d.get(RESONANT) is True:
                self._marker(w, event, "resonance", f)
        f_h = finite_number(d, HUB_FREQUENCY_HZ)
        if f_h is not None:
            zeta = finite_number(d, HUB_DAMPING_RATIO)
            self._hub_point(w, event.start_ns, f_h, zeta)
            if event.end_ns is not None:
                self._hub_point(w, event.end_ns, f_h, zeta)
        self._raw_window(w, event)
        if event.end_ns is not None:
            self._closed_squeal(w, event)
        return number

    def _closed_squeal(self, w: _Wheel, event: Event) -> None:
        e, d, key, end = w.entities, event.data, event.event_id, int(event.end_ns or event.start_ns)
        if (key, "closed") in w.marked:
            return
        w.marked.add((key, "closed"))
        twist = time_value_pairs(d.get("twist_track"))
        if len(twist):
            self._dots(e.twist_track, "twist amplitude track [mrad]", _BLUE, size=2.0)
            self._scalars(e.twist_track, _seconds_to_ns(twist[:, 0]), twist[:, 1] * 1e3)
        for path, name, value_key, color, marker in (
                (e.twist_measured, "measured twist [mrad]", TWIST_MEASURED_RAD, _RED, "diamond"),
                (e.twist_predicted, "predicted twist (twin) [mrad]", TWIST_PREDICTED_RAD, _GREEN, "cross")):
            value = finite_number(d, value_key)
            if value is not None:
                self._dots(path, name, color, marker=marker, size=5.0)
                self._point(path, end, value * 1e3)
        total = finite_number(d, WHEEL_DAMAGE_TOTAL)
        if total is not None:
            self._lines(e.damage_cumulative, "cumulative damage (Miner sum)", _RED, width=2.0, points=True,
                        step=True)
            self._point(e.damage_cumulative, end, total)
        elif WHEEL_DAMAGE_TOTAL in d:  # unknown from here on: the line must not go on at its last known value
            self._clear(e.damage_cumulative, end)
        damage = finite_number(d, DAMAGE)
        if damage is not None:
            self._dots(e.damage_event, "damage of the event", _ORANGE, marker="diamond", size=4.0)
            self._point(e.damage_event, end, damage)

    def _marker(self, w: _Wheel, event: Event, kind: str, value: float) -> None:
        if (event.event_id, kind) in w.marked:
            return
        w.marked.add((event.event_id, kind))
        path = w.entities.marker(kind)
        style = {"squeal": ("squeal start [Hz]", _RED, "circle", 5.0),
                 "resonance": ("RESONANCE with hub–rim mode [Hz]", _MAGENTA, "diamond", 9.0),
                 "hub_mode_drift": ("hub–rim frequency drift [Hz]", _YELLOW, "down", 9.0)}[kind]
        self._dots(path, style[0], style[1], marker=style[2], size=style[3])
        self._point(path, event.start_ns, value)

    def _hub_point(self, w: _Wheel, t_ns: int, f_h: float, zeta: float | None) -> None:
        if t_ns in w.hub_times:
            return
        w.hub_times.add(t_ns)
        self._point(w.entities.hub_rim, t_ns, f_h)
        if zeta is not None and zeta > 0:
            w.last_zeta = zeta
        zeta = zeta if zeta is not None and zeta > 0 else w.last_zeta
        if zeta is not None:
            half = RESONANCE_MAX_BANDWIDTHS * 2.0 * zeta * f_h
            self._scalars(w.entities.resonance_band, np.array([t_ns], dtype=np.int64),
                          np.array([[f_h - half, f_h + half]]))

    # ---- status and flushing --------------------------------------------------------------

    def _on_status(self, status: Mapping[str, Any]) -> None:
        self._counts["status"] += 1
        self._pending_status.append(format_status({k: v for k, v in status.items() if k != "wheels"}))
        if self._latest_ns is not None:
            self._flush_status()
        wheels = status.get("wheels") if isinstance(status.get("wheels"), Mapping) else self._state_wheels()
        if wheels is None:
            return
        finished = status.get("status") == "finished"
        t_ns = self._latest_ns if self._latest_ns is not None else time.time_ns()
        for wheel, state in wheels.items():
            if not isinstance(state, Mapping) or not self._accepts(wheel):
                continue
            risk = state.get("risk")
            if risk is not None or finished:  # None while running: not computed yet; at the end: never
                self._log_risk(wheel, risk, t_ns)

    def _state_wheels(self) -> Mapping[str, Any] | None:
        """The wheels of the run's state (``RunInfo.state``: each has the wheel's ``risk``), None without one."""
        state_of = self.run.state if self.run is not None else None
        if state_of is None:
            return None
        wheels = state_of().get("wheels")
        return wheels if isinstance(wheels, Mapping) else None

    def _log_risk(self, wheel: str, risk: Mapping[str, Any] | None, t_ns: int) -> None:
        """One line on ``/<wheel>/risk`` when the wheel's risk changed (ERROR high and above, WARN elevated and
        unknown, INFO low)."""
        w = self._wheel(wheel)
        key = risk_key(risk)
        if key == w.risk_logged:
            return
        w.risk_logged = key
        text, level = format_risk(risk, self.config.high_risk_levels)
        self._text(w.entities.risk, t_ns, text, level)

    def _flush_status(self, t_ns: int | None = None) -> None:
        t = t_ns if t_ns is not None else self._latest_ns
        if t is None:
            return
        for text, level in self._pending_status:
            self._text(STATUS_ENTITY, t, text, level)
        self._pending_status.clear()

    def _flush_all(self) -> None:
        for channel in self._channels.values():
            if channel is not None:
                self._flush_channel(channel)
        for w in self._wheels.values():
            self._emit_spectrogram(w)
            self._flush_spectrogram(w)
        if self._pending_status:
            self._flush_status(self._latest_ns if self._latest_ns is not None else time.time_ns())

