"""The crash-safe trial writer: :class:`TrialRecorder` (a runtime ``TickSink``).

Cost model: ``tick()`` only copies the observation and command into a preallocated float64 row
(a few microseconds). Every ``flush_interval_s`` of trial time (or of wall time, whichever
comes first) the buffered rows become one columnar ``/samples`` message, the decimated
Foxglove view messages are built from the same rows, and the MCAP chunk is closed, zstd
compressed and handed to the operating system. A crash (even SIGKILL) therefore loses at most
the last interval of samples. ``close()`` writes the summary, fsyncs and atomically renames
``t<j>.mcap.part`` to ``t<j>.mcap``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.writer import CompressionType, Writer

from studytool.backends.base import TrialSpec
from studytool.core.trial import TickBatch
from studytool.errors import RecordingError
from studytool.record import schema as S
from studytool.record.metadata import TrialMetadata
from studytool.record.viewenc import (
    CONTROL_DTYPE,
    POSE_SIZE,
    add_messages,
    encode_control_samples,
    encode_pose_blocks,
    string_field,
    timestamp_field,
    varint,
)
from studytool.types import FACTOR_NAMES, Command, FloatArray, Observation, TrialSummary

DEFAULT_VIEW_RATE_HZ = 25.0
"""Rate (Hz) of the Foxglove view channels (``/tf``, ``/x_h``, ``/x_r``, ``/control``). The
analysis channels on ``/samples`` are always at the full control rate."""

DEFAULT_LOOP_RADIUS_M = 0.03
DEFAULT_WIRE_THICKNESS_M = 0.004

_LOG_LEVEL = {  # foxglove.Log.Level: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL
    "trial_start": 2,
    "trial_end": 2,
    "collision_onset": 3,
    "collision_end": 2,
    "fatal_failure": 4,
    "deadline_miss": 3,
    "interrupted": 4,
    "paused": 2,
    "resumed": 2,
}

_NF = len(S.FLOAT_COLUMNS)
_NI = len(S.INT_COLUMNS)


def part_path(path: Path) -> Path:
    """``t3.mcap`` -> ``t3.mcap.part`` (where a trial is written until it is complete)."""
    return path.with_name(path.name + ".part")


class TrialRecorder:
    """Records one trial into ``path`` (written as ``<path>.part``, renamed when complete).

    Implements the runtime's ``TickSink`` protocol (``open``/``tick``/``event``/``close``)
    without importing the runtime (layering). ``flush_interval_s``: the longest trial time
    (s) and wall time (s) between two flushes, i.e. the most a crash can lose.
    ``view_rate_hz``: rate of the Foxglove view channels (None = every tick).
    ``start_time_ns``: Unix time (ns) of trial time 0 used for MCAP log times (default: the
    wall clock at ``open``). ``fsync_each_flush``: also fsync at every flush (survives power
    loss, costs a disk sync per flush; the final fsync before the rename always happens).
    """

    def __init__(
        self,
        path: Path,
        metadata: TrialMetadata,
        *,
        flush_interval_s: float = 1.0,
        view_rate_hz: float | None = DEFAULT_VIEW_RATE_HZ,
        start_time_ns: int | None = None,
        fsync_each_flush: bool = False,
    ) -> None:
        if not (flush_interval_s > 0 and math.isfinite(flush_interval_s)):
            raise RecordingError(f"{path}: flush_interval_s must be > 0, got {flush_interval_s}")
        if view_rate_hz is not None and not view_rate_hz > 0:
            raise RecordingError(f"{path}: view_rate_hz must be > 0, got {view_rate_hz}")
        self.path = Path(path)
        self.part = part_path(self.path)
        self.metadata = metadata
        self.flush_interval_s = float(flush_interval_s)
        self._view_rate_hz = view_rate_hz
        self._start_ns_opt = start_time_ns
        self._fsync_each_flush = fsync_each_flush
        self._file: io.BufferedWriter | None = None
        self._writer: Writer | None = None
        self._closed = False
        self._cap = 0
        self._fbuf = np.zeros((0, _NF))
        self._ibuf = np.zeros((0, _NI), dtype=np.int64)
        self._n = 0
        self._tick = 0
        self._view_every = 1
        self._last_flush_t = 0.0
        self._last_flush_wall = 0.0
        self._last_t = 0.0
        self._t0_ns = 0
        self._ch: dict[str, int] = {}
        self.flush_count = 0

    # -- TickSink --------------------------------------------------------------------------
    def open(self, spec: TrialSpec, scene_points: FloatArray) -> None:
        """Create ``<path>.part``, write metadata, schemas and the scene (wire and loop)."""
        if self._writer is not None or self._closed:
            raise RecordingError(f"{self.part}: recorder was already opened")
        if self.path.exists():
            raise RecordingError(
                f"{self.path} already exists; a finished trial is never overwritten"
                " (use another attempt number or path)"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.part.exists():
            _set_aside_stale_part(self.part)
        rate = float(spec.rate_hz)
        self._cap = max(16, math.ceil(self.flush_interval_s * rate * 1.25) + 4)
        self._fbuf = np.full((self._cap, _NF), np.nan)
        self._ibuf = np.zeros((self._cap, _NI), dtype=np.int64)
        view = rate if self._view_rate_hz is None else min(self._view_rate_hz, rate)
        self._view_every = max(1, round(rate / view))
        self._t0_ns = time.time_ns() if self._start_ns_opt is None else int(self._start_ns_opt)
        try:
            self._file = open(self.part, "xb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"{self.part}: cannot create the recording: {exc}") from exc
        w = Writer(
            self._file,
            chunk_size=1 << 30,  # chunks end at flushes only
            compression=CompressionType.ZSTD,
        )
        self._writer = w
        w.start(profile=S.PROFILE, library="studytool")
        w.add_metadata(
            S.METADATA_TRIAL,
            self.metadata.visible_record(
                start_time_ns=self._t0_ns, view_rate_hz=rate / self._view_every
            ),
        )
        w.add_attachment(
            self._t0_ns,
            self._t0_ns,
            S.BLINDED_ATTACHMENT,
            "application/json",
            self.metadata.blinded_payload(),
        )
        controller = self.metadata.controller_payload()
        if controller is not None:
            w.add_attachment(
                self._t0_ns, self._t0_ns, S.CONTROLLER_ATTACHMENT, "application/json", controller
            )
        for topic, cls in (
            (S.TOPIC_SAMPLES, S.SampleBatch),
            (S.TOPIC_EVENTS, Log),
            (S.TOPIC_SUMMARY, S.SummaryMessage),
            (S.TOPIC_SCENE, SceneUpdate),
            (S.TOPIC_TF, FrameTransforms),
            (S.TOPIC_X_H, PoseInFrame),
            (S.TOPIC_X_R, PoseInFrame),
            (S.TOPIC_CONTROL, S.ControlSample),
        ):
            self._ch[topic] = self._channel(topic, cls)
        self._write(
            S.TOPIC_SCENE,
            0.0,
            _scene(spec, self.metadata, np.asarray(scene_points, dtype=float)),
        )
        self._last_flush_wall = time.monotonic()
        self._flush_to_disk()

    def tick(self, obs: Observation, cmd: Command) -> None:
        """Buffer one control tick (a row copy; the expensive work happens at flush)."""
        n = self._n
        if n >= self._cap:
            if self._writer is None:
                raise RecordingError(f"{self.part}: tick() before open() or after close()")
            self.flush()
            n = 0
        f = self._fbuf[n]
        t = obs.t_s
        f[0] = t
        f[1:4] = obs.x_h.position
        f[4:8] = obs.x_h.quaternion_xyzw
        f[8:11] = obs.x_r.position
        f[11:15] = obs.x_r.quaternion_xyzw
        f[15:21] = cmd.u_h
        f[21:27] = cmd.u_r
        f[27:33] = cmd.u_sc
        f[33:39] = cmd.w_a
        f[39:45] = cmd.alpha
        c = obs.contact
        f[45] = c.distance_m
        f[46] = c.force_n
        f[47] = obs.progress
        i = self._ibuf[n]
        i[0] = self._tick
        i[1] = c.in_contact
        i[2] = obs.cloud_seq
        i[3] = obs.stamp_ns
        self._tick += 1
        self._n = n + 1
        self._last_t = t
        if t - self._last_flush_t >= self.flush_interval_s or (
            self._tick % 16 == 0
            and time.monotonic() - self._last_flush_wall >= self.flush_interval_s
        ):
            self.flush()

    def tick_batch(self, batch: TickBatch) -> None:
        """Buffer a batch of ticks: the same rows, flushes and file as :meth:`tick` per row."""
        n_rows = len(batch)
        done = 0
        while done < n_rows:
            if self._n >= self._cap:
                self.flush()
            if self._writer is None:
                raise RecordingError(f"{self.part}: tick_batch() before open() or after close()")
            # rows up to the next flush by trial time (tick() flushes after the row whose t
            # is flush_interval_s past the last flush), within the buffer's room
            room = min(self._cap - self._n, n_rows - done)
            t = batch.t_s[done : done + room]
            due = np.flatnonzero(t - self._last_flush_t >= self.flush_interval_s)
            take = int(due[0]) + 1 if due.size else room
            a, b, n = done, done + take, self._n
            f = self._fbuf[n : n + take]
            f[:, 0] = batch.t_s[a:b]
            f[:, 1:8] = batch.x_h[a:b]
            f[:, 8:15] = batch.x_r[a:b]
            f[:, 15:21] = batch.u_h[a:b]
            f[:, 21:27] = batch.u_r[a:b]
            f[:, 27:33] = batch.u_sc[a:b]
            f[:, 33:39] = batch.w_a[a:b]
            f[:, 39:45] = batch.alpha[a:b]
            f[:, 45] = batch.distance_m[a:b]
            f[:, 46] = batch.force_n[a:b]
            f[:, 47] = batch.progress[a:b]
            i = self._ibuf[n : n + take]
            i[:, 0] = np.arange(self._tick, self._tick + take)
            i[:, 1] = batch.in_contact[a:b]
            i[:, 2] = batch.cloud_seq[a:b]
            i[:, 3] = batch.stamp_ns[a:b]
            self._tick += take
            self._n = n + take
            self._last_t = float(batch.t_s[b - 1])
            done = b
            if due.size or time.monotonic() - self._last_flush_wall >= self.flush_interval_s:
                self.flush()

    def event(self, t_s: float, kind: str, message: str) -> None:
        """Record an event as a ``foxglove.Log`` on ``/events`` (``name`` = the event kind)."""
        if self._writer is None:
            raise RecordingError(f"{self.part}: event() before open() or after close()")
        log = Log(level=_LOG_LEVEL.get(kind, 2), message=message, name=kind)  # type: ignore[arg-type]
        log.timestamp.FromNanoseconds(self._ns(t_s))
        self._write(S.TOPIC_EVENTS, t_s, log)

    def close(self, summary: TrialSummary) -> None:
        """Write the rest, the summary, fsync and rename ``.part`` -> final path.

        An ``interrupted`` summary finalises the file the same way, marked interrupted.
        Calling ``close`` again is a no-op.
        """
        if self._closed:
            return
        if self._writer is None or self._file is None:
            raise RecordingError(f"{self.part}: close() before open()")
        self._flush_rows()
        interrupted = summary.outcome == "interrupted"
        seconds = self._last_t if self._tick else 0.0
        self._write(
            S.TOPIC_SUMMARY,
            max(self._last_t, 0.0),
            summary_to_message(summary, interrupted=interrupted, seconds_recorded=seconds),
        )
        w = self._writer
        blinded = json.loads(self.metadata.blinded_payload())
        blinded["summary_mode"] = summary.mode
        end_ns = self._ns(max(self._last_t, 0.0))
        w.add_attachment(
            end_ns,
            end_ns,
            S.BLINDED_ATTACHMENT,
            "application/json",
            json.dumps(blinded, sort_keys=True).encode(),
        )
        w.add_metadata(
            S.METADATA_RESULT,
            {
                "outcome": summary.outcome,
                "interrupted": "true" if interrupted else "false",
                "seconds_recorded": repr(float(seconds)),
                "n_ticks": str(self._tick),
            },
        )
        try:
            w.finish()  # type: ignore[no-untyped-call]
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            os.replace(self.part, self.path)
            _fsync_dir(self.path.parent)
        except OSError as exc:
            raise RecordingError(f"{self.part}: cannot finalise the recording: {exc}") from exc
        finally:
            self._closed = True
            self._writer = None
            if not self._file.closed:  # a failed finalise: release the handle, keep the .part
                with contextlib.suppress(OSError):
                    self._file.close()

    # -- flushing --------------------------------------------------------------------------
    def flush(self) -> None:
        """Write buffered rows and close the current chunk (bytes reach the OS)."""
        if self._writer is None:
            raise RecordingError(f"{self.part}: flush() before open() or after close()")
        self._flush_rows()
        self._flush_to_disk()

    def _flush_rows(self) -> None:
        n = self._n
        if n == 0:
            return
        fb = self._fbuf[:n]
        ib = self._ibuf[:n]
        batch = S.SampleBatch(
            schema_version=S.SCHEMA_VERSION,
            n_rows=n,
            float_columns=S.FLOAT_COLUMNS,
            float_data=fb.astype("<f8", copy=False).tobytes(),
            int_columns=S.INT_COLUMNS,
            int_data=ib.astype("<i8", copy=False).tobytes(),
        )
        self._write(S.TOPIC_SAMPLES, float(fb[0, 0]), batch)
        self._write_view(fb, ib)
        self._n = 0
        self._fbuf[:n] = np.nan

    def _flush_to_disk(self) -> None:
        assert self._writer is not None and self._file is not None  # internal invariant
        try:
            self._writer.flush()  # type: ignore[no-untyped-call]
            if self._fsync_each_flush:
                os.fsync(self._file.fileno())
        except OSError as exc:
            raise RecordingError(f"{self.part}: cannot write the recording: {exc}") from exc
        self._last_flush_t = self._last_t
        self._last_flush_wall = time.monotonic()
        self.flush_count += 1

    def _write_view(self, fb: np.ndarray, ib: np.ndarray) -> None:
        """Foxglove view messages for every ``view_every``-th tick of the batch."""
        sel = np.flatnonzero(ib[:, 0] % self._view_every == 0)
        if sel.size == 0:
            return
        w = self._writer
        if w is None:
            raise RecordingError(f"{self.part}: recorder is closed")
        rows = fb[sel]
        ctl = encode_control_samples(rows, ib[sel, 1])
        x_h = encode_pose_blocks(rows[:, 1:8], outer=(0x0A, 0x12)).tobytes()
        x_r = encode_pose_blocks(rows[:, 8:15], outer=(0x0A, 0x12)).tobytes()
        tf_h = encode_pose_blocks(rows[:, 1:8], outer=(0x22, 0x2A)).tobytes()
        tf_r = encode_pose_blocks(rows[:, 8:15], outer=(0x22, 0x2A)).tobytes()
        csize = CONTROL_DTYPE.itemsize
        ch_tf, ch_xh, ch_xr = self._ch[S.TOPIC_TF], self._ch[S.TOPIC_X_H], self._ch[S.TOPIC_X_R]
        ch_ctl = self._ch[S.TOPIC_CONTROL]
        pose_prefix = b"\x12\x04" + S.FRAME_BASE.encode() + b"\x1a" + bytes([POSE_SIZE])
        ee = b"\x12\x04" + S.FRAME_BASE.encode() + string_field(3, S.FRAME_EE)
        vr = b"\x12\x04" + S.FRAME_BASE.encode() + string_field(3, S.FRAME_VR)
        p = POSE_SIZE
        messages: list[tuple[int, int, bytes]] = []
        add = messages.append
        for k, t in enumerate(rows[:, 0].tolist()):
            ns = self._ns(t)
            ts = timestamp_field(1, ns)
            a, b = k * p, (k + 1) * p
            ft_ee = ts + ee + tf_r[a:b]
            ft_vr = ts + vr + tf_h[a:b]
            tf = b"\x0a" + varint(len(ft_ee)) + ft_ee + b"\x0a" + varint(len(ft_vr)) + ft_vr
            add((ch_tf, ns, tf))
            add((ch_xh, ns, ts + pose_prefix + x_h[a:b]))
            add((ch_xr, ns, ts + pose_prefix + x_r[a:b]))
            add((ch_ctl, ns, ctl[k * csize : (k + 1) * csize]))
        add_messages(w, messages)

    # -- helpers ---------------------------------------------------------------------------
    def _ns(self, t_s: float) -> int:
        return self._t0_ns + round(t_s * 1e9)

    def _channel(self, topic: str, cls: Any) -> int:
        assert self._writer is not None
        sid = self._writer.register_schema(
            name=cls.DESCRIPTOR.full_name, encoding="protobuf", data=S.file_descriptor_set(cls)
        )
        return int(self._writer.register_channel(topic, "protobuf", sid))

    def _write(self, topic: str, t_s: float, msg: Any) -> None:
        self._write_ns(topic, self._ns(t_s), msg)

    def _write_ns(self, topic: str, ns: int, msg: Any) -> None:
        assert self._writer is not None
        self._writer.add_message(self._ch[topic], ns, msg.SerializeToString(), ns)


def summary_to_message(summary: TrialSummary, *, interrupted: bool, seconds_recorded: float) -> Any:
    """The ``studytool.TrialSummary`` protobuf of ``summary`` (mode left out: blinded)."""
    return S.SummaryMessage(
        outcome=summary.outcome,
        time_s=summary.time_s,
        collisions=summary.collisions,
        fatal=summary.fatal,
        jerk=summary.jerk,
        mean_abs_wrench=list(summary.mean_abs_wrench),
        factor_names=list(FACTOR_NAMES),
        factor_values=[summary.factors.get(n) for n in FACTOR_NAMES],
        alpha=list(summary.alpha),
        n_ticks=summary.n_ticks,
        rate_hz=summary.rate_hz,
        deadline_misses=summary.deadline_misses,
        jitter_p99_s=summary.jitter_p99_s,
        extra_keys=list(summary.extra),
        extra_values=[float(v) for v in summary.extra.values()],
        interrupted=interrupted,
        seconds_recorded=seconds_recorded,
    )


def _scene(spec: TrialSpec, metadata: TrialMetadata, points: np.ndarray) -> SceneUpdate:
    """The wire (line strip along the centre line, base frame) and the loop (a circle in the
    x-y plane of the ``ee`` frame, which moves with ``/tf``: the loop's normal is the tool z
    axis, as in the controller and the simulator), plus a ghost loop on the VR controller
    frame. The loop radius is the controller configuration's (the testbed's ring) and the
    wire radius the testbed's; without them, ``spec.extra`` or the defaults."""
    if metadata.controller is not None:
        loop_r = metadata.controller.assist.loop_radius_m
    else:
        loop_r = _extra_float(spec, "loop_radius_m", DEFAULT_LOOP_RADIUS_M)
    if metadata.wire_radius_m is not None:
        wire_t = 2.0 * metadata.wire_radius_m
    else:
        wire_t = 2.0 * _extra_float(spec, "wire_radius_m", DEFAULT_WIRE_THICKNESS_M / 2.0)
    upd = SceneUpdate()
    wire = upd.entities.add(frame_id=S.FRAME_BASE, id="wire", frame_locked=True)
    line = wire.lines.add(type=LinePrimitive.LINE_STRIP, thickness=wire_t)
    line.color.CopyFrom(Color(r=0.85, g=0.65, b=0.13, a=1.0))
    if points.ndim == 2 and points.shape[1] == 3:
        line.points.extend(Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points)
    angles = np.linspace(0.0, 2.0 * np.pi, 33)
    circle = [Point3(x=loop_r * math.cos(a), y=loop_r * math.sin(a), z=0.0) for a in angles]
    for frame, eid, color in (
        (S.FRAME_EE, "loop", Color(r=0.2, g=0.6, b=1.0, a=1.0)),
        (S.FRAME_VR, "vr_loop", Color(r=0.6, g=0.6, b=0.6, a=0.5)),
    ):
        ent = upd.entities.add(frame_id=frame, id=eid, frame_locked=True)
        ln = ent.lines.add(type=LinePrimitive.LINE_STRIP, thickness=0.004)
        ln.color.CopyFrom(color)
        ln.points.extend(circle)
    return upd


def _extra_float(spec: TrialSpec, key: str, default: float) -> float:
    raw = spec.extra.get(key)
    if raw is None:
        return default
    try:
        return float(raw)
    except ValueError:
        raise RecordingError(f"trial spec extra {key!r} must be a number, got {raw!r}") from None


def _set_aside_stale_part(part: Path) -> None:
    """Keep a leftover ``t3.mcap.part`` (an earlier crash) as ``t3.stale1.mcap.part`` so it
    is never truncated and ``studytool recover`` still finds it."""
    stem = part.name[: -len(".mcap.part")] if part.name.endswith(".mcap.part") else part.stem
    k = 1
    while True:
        target = part.with_name(f"{stem}.stale{k}.mcap.part")
        if not target.exists():
            os.replace(part, target)
            return
        k += 1


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
