"""Write a trial, read it back: every sample, event, the summary and metadata exactly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from record_trialdata import flatten, metadata, spec, summary, ticks, wire_points, write_trial

from studytool.core.trial import TickSink
from studytool.errors import RecordingError
from studytool.record import TrialRecorder, read_trial
from studytool.record import schema as S

N = 350  # 3.5 s at 100 Hz -> 4 flushes


def test_every_sample_event_and_the_summary_survive_a_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "t1.mcap"
    data = write_trial(path, N)
    assert path.exists() and not (tmp_path / "t1.mcap.part").exists()
    trial = read_trial(path)
    exp = flatten(data)
    assert len(trial.samples) == N
    np.testing.assert_array_equal(trial.samples.index.to_numpy(), exp["t_s"])
    for col, values in exp.items():
        if col == "t_s":
            continue
        np.testing.assert_array_equal(trial.samples[col].to_numpy(), values, err_msg=col)
    assert list(trial.samples["tick"]) == list(range(N))
    assert trial.summary == summary(N)
    assert trial.metadata == metadata()
    assert not trial.interrupted
    assert trial.seconds_recorded == pytest.approx((N - 1) / 100.0)
    assert list(trial.events["kind"]) == ["trial_start", "trial_end"]
    assert trial.events.index[-1] == pytest.approx((N - 1) / 100.0)


def test_channel_frames_drop_the_prefix_and_keep_the_time_index(tmp_path: Path) -> None:
    path = tmp_path / "t1.mcap"
    data = write_trial(path, 50)
    u_sc = read_trial(path).channel("u_sc")
    assert list(u_sc.columns) == list(S.VEC6_FIELDS)
    np.testing.assert_array_equal(u_sc.to_numpy(), np.array([c.u_sc for _, c in data]))
    with pytest.raises(RecordingError, match="unknown channel 'u_x'"):
        read_trial(path).channel("u_x")


def test_time_range_read_returns_exactly_the_samples_in_the_range(tmp_path: Path) -> None:
    path = tmp_path / "t1.mcap"
    write_trial(path, N)
    part = read_trial(path, start_s=1.2, end_s=2.5)
    # ticks are k/100 s: 1.2 <= k/100 < 2.5  ->  k = 120 ... 249
    assert list(part.samples["tick"]) == list(range(120, 250))
    full = read_trial(path)
    assert part.samples.equals(full.between(1.2, 2.5))


def test_the_recorder_is_a_runtime_tick_sink(tmp_path: Path) -> None:
    assert isinstance(TrialRecorder(tmp_path / "t.mcap", metadata()), TickSink)


def test_foxglove_view_channels_decode_with_the_stock_mcap_reader(tmp_path: Path) -> None:
    path = tmp_path / "t1.mcap"
    data = write_trial(path, 100, view_rate_hz=25.0)
    schemas: dict[str, str] = {}
    x_r: list[tuple[float, float, float]] = []
    u_sc_x: list[float] = []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _msg, decoded in reader.iter_decoded_messages():
            schemas[channel.topic] = schema.name
            if channel.topic == S.TOPIC_X_R:
                p = decoded.pose.position
                x_r.append((p.x, p.y, p.z))
                assert decoded.frame_id == "base"
            elif channel.topic == S.TOPIC_CONTROL:
                u_sc_x.append(decoded.u_sc.lin_x)
            elif channel.topic == S.TOPIC_SCENE:
                ids = [e.id for e in decoded.entities]
                assert ids == ["wire", "loop", "vr_loop"]
                assert len(decoded.entities[0].lines[0].points) == len(wire_points())
                # The loop's normal is the tool z axis (the controller's control points lie
                # in the tool x-y plane, studytool.control.assist), so the drawn circle does.
                loop = decoded.entities[1].lines[0].points
                assert all(pt.z == 0.0 for pt in loop)
                assert max(abs(pt.x) for pt in loop) > 0.0
    assert schemas[S.TOPIC_X_H] == "foxglove.PoseInFrame"
    assert schemas[S.TOPIC_TF] == "foxglove.FrameTransforms"
    assert schemas[S.TOPIC_SCENE] == "foxglove.SceneUpdate"
    assert schemas[S.TOPIC_EVENTS] == "foxglove.Log"
    # 100 Hz control, 25 Hz view: ticks 0, 4, 8, ... (25 of 100)
    view = data[::4]
    np.testing.assert_array_equal(np.array(x_r), np.array([o.x_r.position for o, _ in view]))
    np.testing.assert_array_equal(np.array(u_sc_x), np.array([c.u_sc[0] for _, c in view]))


def test_the_group_label_and_mode_stay_out_of_what_foxglove_lists(tmp_path: Path) -> None:
    path = tmp_path / "t1.mcap"
    rec = TrialRecorder(path, metadata(group="GROUP-SECRET", mode="sc"))
    rec.open(spec(), wire_points())
    for obs, cmd in ticks(20):
        rec.tick(obs, cmd)
    rec.close(summary(20))
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for md in reader.iter_metadata():
            assert "GROUP-SECRET" not in json.dumps(md.metadata)
            assert "mode" not in md.metadata
        for _schema, channel, message in reader.iter_messages():
            assert b"GROUP-SECRET" not in message.data
            assert "GROUP" not in channel.topic
    meta = read_trial(path).metadata
    assert meta.group == "GROUP-SECRET" and meta.mode == "sc"  # type: ignore[union-attr]


def test_an_interrupted_summary_still_finalises_the_file_marked_interrupted(
    tmp_path: Path,
) -> None:
    path = tmp_path / "t1.mcap"
    rec = TrialRecorder(path, metadata())
    rec.open(spec(), wire_points())
    for obs, cmd in ticks(130):
        rec.tick(obs, cmd)
    rec.event(1.29, "interrupted", "trial interrupted")
    rec.close(summary(130, outcome="interrupted"))
    trial = read_trial(path)
    assert trial.interrupted
    assert trial.summary is not None and trial.summary.outcome == "interrupted"
    assert trial.seconds_recorded == pytest.approx(1.29)
    assert len(trial.samples) == 130


def test_a_finished_trial_is_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "t1.mcap"
    write_trial(path, 10)
    with pytest.raises(RecordingError, match="already exists"):
        TrialRecorder(path, metadata()).open(spec(), wire_points())


def test_a_stale_part_from_an_earlier_crash_is_set_aside_not_truncated(tmp_path: Path) -> None:
    stale = tmp_path / "t1.mcap.part"
    stale.write_bytes(b"earlier crash")
    write_trial(tmp_path / "t1.mcap", 10)
    assert (tmp_path / "t1.stale1.mcap.part").read_bytes() == b"earlier crash"


def test_flushes_happen_at_least_once_per_second_of_trial_time(tmp_path: Path) -> None:
    rec = TrialRecorder(tmp_path / "t1.mcap", metadata(), flush_interval_s=1.0)
    rec.open(spec(), wire_points())
    opened = rec.flush_count
    for obs, cmd in ticks(501):  # 0 ... 5.00 s
        rec.tick(obs, cmd)
    # flushes at t = 1.00, 2.00, 3.00, 4.00, 5.00 s (trial time)
    assert rec.flush_count - opened == 5
    rec.close(summary(501))


def test_bad_recorder_options_are_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="flush_interval_s"):
        TrialRecorder(tmp_path / "t.mcap", metadata(), flush_interval_s=0.0)
    with pytest.raises(RecordingError, match="tick\\(\\) before open"):
        TrialRecorder(tmp_path / "t.mcap", metadata()).tick(*ticks(1)[0])


def test_the_shipped_foxglove_layout_plots_fields_that_the_file_has(tmp_path: Path) -> None:
    layout = json.loads(
        (Path(__file__).resolve().parents[2] / "protocols/foxglove/trial-layout.json").read_text()
    )
    panels = layout["configById"]
    assert any(k.startswith("3D!") for k in panels)
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    plotted = {p.split(".")[1] for p in paths}
    assert {"u_h", "u_sc", "w_a"} <= plotted
    path = tmp_path / "t1.mcap"
    write_trial(path, 10)
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        decoded = next(
            d for _s, ch, _m, d in reader.iter_decoded_messages() if ch.topic == S.TOPIC_CONTROL
        )
    for p in paths:  # e.g. "/control.u_sc.lin_x": the topic and the field path must exist
        topic, *fields = p.split(".")
        assert topic == S.TOPIC_CONTROL
        value = decoded
        for f in fields:
            value = getattr(value, f)
        assert isinstance(value, float)


def test_vectorised_control_samples_match_the_protobuf_library_encoding() -> None:
    from studytool.record.viewenc import encode_control_samples

    rng = np.random.default_rng(3)
    rows = rng.normal(size=(5, len(S.FLOAT_COLUMNS)))
    rows[2, 46] = np.nan
    contact = np.array([0, 1, 0, 1, 1])
    blob = encode_control_samples(rows, contact)
    size = len(blob) // 5
    for k in range(5):
        got = S.ControlSample.FromString(blob[k * size : (k + 1) * size])
        # the reference: the same message built field by field with the protobuf library
        ref = S.ControlSample(
            t_s=rows[k, 0],
            in_contact=bool(contact[k]),
            contact_distance_m=rows[k, 45],
            contact_force_n=rows[k, 46],
            progress=rows[k, 47],
        )
        for i, name in enumerate(S.VEC6_CHANNELS):
            for j, f in enumerate(S.VEC6_FIELDS):
                setattr(getattr(ref, name), f, rows[k, 15 + 6 * i + j])
        assert str(got) == str(ref)
        assert got.u_sc.ang_z == rows[k, 32]


def test_hand_encoded_poses_and_transforms_equal_the_protobuf_library_messages(
    tmp_path: Path,
) -> None:
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    path = tmp_path / "t1.mcap"
    data = write_trial(path, 40, view_rate_hz=100.0)
    t0_ns = 1_760_000_000_000_000_000  # the start_time_ns write_trial uses
    got: dict[str, list[object]] = {S.TOPIC_TF: [], S.TOPIC_X_H: [], S.TOPIC_X_R: []}
    with open(path, "rb") as fh:
        for _s, ch, _m, dec in make_reader(
            fh, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(topics=list(got)):
            got[ch.topic].append(dec)
    assert [len(v) for v in got.values()] == [40, 40, 40]
    for k, (obs, _cmd) in enumerate(data):
        ns = t0_ns + round(obs.t_s * 1e9)
        ref_tf = FrameTransforms()
        for child, pose in (("ee", obs.x_r), ("vr_controller", obs.x_h)):
            tr = ref_tf.transforms.add(parent_frame_id="base", child_frame_id=child)
            tr.timestamp.FromNanoseconds(ns)
            tr.translation.x, tr.translation.y, tr.translation.z = pose.position
            q = pose.quaternion_xyzw
            tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = q
        assert str(got[S.TOPIC_TF][k]) == str(ref_tf)
        for topic, pose in ((S.TOPIC_X_H, obs.x_h), (S.TOPIC_X_R, obs.x_r)):
            ref = PoseInFrame(frame_id="base")
            ref.timestamp.FromNanoseconds(ns)
            p, q = ref.pose.position, ref.pose.orientation
            p.x, p.y, p.z = pose.position
            q.x, q.y, q.z, q.w = pose.quaternion_xyzw
            assert str(got[topic][k]) == str(ref)


def test_flushes_also_happen_by_wall_time_when_trial_time_stalls(tmp_path: Path) -> None:
    import dataclasses
    import time

    rec = TrialRecorder(tmp_path / "t1.mcap", metadata(), flush_interval_s=0.05)
    rec.open(spec(), wire_points())
    opened = rec.flush_count
    for k, (obs, cmd) in enumerate(ticks(64)):
        # trial time crawls (0.1 ms per tick, 6.4 ms in total: never a trial-time flush)
        rec.tick(dataclasses.replace(obs, t_s=k * 1e-4), cmd)
        time.sleep(0.005)
    # the wall clock is checked every 16th tick; by then >= 16 x 5 ms = 80 ms > 50 ms have
    # passed since the previous flush, so ticks 16, 32, 48 and 64 each flush
    assert rec.flush_count - opened == 4
    rec.close(summary(64))
