"""Run log: every message type written and read back, metadata, crashes, CLI glue."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest

from topo_nav.core.rotations import yaw_from_quaternion_xyzw
from topo_nav.errors import InputError, Terminated
from topo_nav.records import CycleRecord, EventRecord, ignore
from topo_nav.runlog import (
    RunLog,
    add_log_arguments,
    open_run_log,
    partial_path,
    read_run_log,
)
from topo_nav.runlog._synthetic import synthetic_records

CONFIG = {"world": "room", "scale": np.float64(2.5), "path": Path("maps/x"), "ids": (1, 2)}


def write_run(path: Path, cycles: int = 5, **kw: object) -> list:
    records = list(synthetic_records(cycles, np.random.default_rng(0), **kw))
    argv = ["topo-nav", "sim", "homing"]
    with RunLog(path, command="sim homing", argv=argv, config=CONFIG, seed=7) as log:
        for r in records:
            log(r)
    return records


def by_topic(path: Path) -> tuple[dict[str, list], object]:
    reader = read_run_log(path)
    out: dict[str, list] = defaultdict(list)
    for topic, log_time, msg in reader:
        out[topic].append((log_time, msg))
    return out, reader


def test_every_message_type_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    records = write_run(path, cycles=5)
    topics, reader = by_topic(path)
    assert not reader.truncated and reader.warning is None
    assert reader.profile == "ros2"
    cycles = [r for r in records if isinstance(r, CycleRecord)]
    events = [r for r in records if isinstance(r, EventRecord)]

    states = [m for _, m in topics["/homing/state"]]
    assert [s.sequence for s in states] == list(range(5))
    for rec, s in zip(cycles, states, strict=True):
        assert s.cycle == rec.cycle and s.target_node == "2" and s.dim == 2
        assert (s.matches, s.inliers) == (rec.matches, rec.inliers)
        np.testing.assert_allclose(s.errors_rad, rec.errors_rad)
        np.testing.assert_allclose(s.homing_vector, rec.homing_vector)
        np.testing.assert_allclose(s.step, rec.step)
        np.testing.assert_allclose(np.reshape(s.bearings, (-1, 2)), rec.bearings)
        assert list(s.landmark_ids) == [1, 5, 9]
        assert s.rms_error_rad == pytest.approx(rec.rms_error_rad)
        assert s.distance_to_goal == pytest.approx(rec.distance_to_goal)

    poses = [m for _, m in topics["/ground_truth/pose"]]
    assert len(poses) == 6  # 5 cycles + the keyframe
    p = poses[4].pose
    assert [p.position.x, p.position.y] == pytest.approx(cycles[4].pose[:2])
    q = p.orientation
    assert yaw_from_quaternion_xyzw((q.x, q.y, q.z, q.w)) == pytest.approx(cycles[4].pose[3])
    tf = topics["/tf"][4][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", "base_link")
    assert tf.transform.translation.x == pytest.approx(cycles[4].pose[0])
    target = topics["/target/pose"]
    assert len(target) == 1 and target[0][1].pose.position.x == pytest.approx(3.0)

    twists = [m for _, m in topics["/cmd_vel"]]
    assert twists[1].linear.x == pytest.approx(cycles[1].step[0] / 0.1)

    images = [m for _, m in topics["/camera/image/compressed"]]
    assert len(images) == 6 and images[0].format == "jpeg"
    decoded = cv2.imdecode(np.frombuffer(bytes(images[0].data), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == cycles[0].image_bgr.shape
    assert np.abs(decoded.astype(int) - cycles[0].image_bgr).mean() < 12  # JPEG, quality 80
    feats = topics["/camera/features"][0][1]
    kps, matched = (np.reshape(a, (-1, 2)) for a in (feats.keypoints_px, feats.matched_px))
    np.testing.assert_allclose(kps, cycles[0].keypoints_px, rtol=1e-6)
    np.testing.assert_allclose(matched, cycles[0].matched_px, rtol=1e-6)

    logs = [m for _, m in topics["/rosout"]]
    nav = [m for _, m in topics["/nav/events"]]
    assert [n.kind for n in nav] == [e.kind for e in events]
    assert json.loads(nav[0].data_json) == {"trial": 0}
    assert logs[-1].level == 30 and logs[-1].msg == "[lost] too few matches"

    kf = topics["/map/keyframes"][0][1]
    assert (kf.frame, kf.is_keyframe, kf.node, kf.reason) == (7, True, "3", "few matches")
    assert list(kf.pose) == pytest.approx([2.0, 1.5, 0.0, 0.5])

    graph = topics["/map/graph"][0][1]
    assert list(graph.node_ids) == ["0", "1", "2"] and list(graph.posed_nodes) == ["0", "2"]
    assert list(zip(graph.edge_from, graph.edge_to, strict=True)) == [("0", "1"), ("1", "2")]
    assert list(zip(graph.loop_closure_from, graph.loop_closure_to, strict=True)) == [("2", "0")]
    np.testing.assert_allclose(graph.node_poses, [1, 1, 0, 0, 3, 2, 0, 1])

    walls = topics["/world/walls"][0][1]
    assert walls.world == "room" and walls.height == 2.5 and len(walls.starts) == 4
    assert (walls.ends[1].x, walls.ends[1].y) == (4.0, 3.0)
    assert len(topics["/world/landmarks"][0][1].points) == 40

    times = [t for msgs in topics.values() for t, _ in msgs]
    info = reader.run_info
    assert min(times) >= int(info["start_time_ns"])
    assert info["command"] == "sim homing" and info["argv"] == ["topo-nav", "sim", "homing"]
    assert info["config"] == {"world": "room", "scale": 2.5, "path": "maps/x", "ids": [1, 2]}
    assert info["seed"] == 7 and info["version"] and info["complete"] is True


def test_log_is_renamed_into_place_only_when_complete(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "dir" / "run.mcap"
    log = RunLog(path, command="x", argv=[], config={}, seed=None)
    log(EventRecord(0.0, "run_start", "go"))
    assert partial_path(path).exists() and not path.exists()
    assert log.close() == path
    assert path.exists() and not partial_path(path).exists()
    assert read_run_log(path).run_info["seed"] is None


def test_a_failed_run_ends_with_an_error_event_and_a_complete_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="boom"):
        with RunLog(path, command="x", argv=[], config={}, seed=1) as log:
            log(EventRecord(3.0, "run_start", "go"))
            raise RuntimeError("boom")
    topics, reader = by_topic(path)
    last = topics["/nav/events"][-1][1]
    assert (last.kind, last.level, last.text) == ("run_end", "error", "RuntimeError: boom")
    assert reader.metadata["topo_nav.end"]["status"] == "error" and not reader.truncated


@pytest.mark.parametrize(
    ("stop", "text"),
    [
        (KeyboardInterrupt(), "interrupted (SIGINT, Ctrl-C)"),
        (Terminated(), "terminated by signal 15"),
    ],
)
def test_a_run_its_user_stops_ends_interrupted_not_failed(tmp_path: Path, stop, text) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RunLog(path, command="x", argv=[], config={}, seed=1) as log:
            log(EventRecord(3.0, "run_start", "go"))
            raise stop
    topics, reader = by_topic(path)
    last = topics["/nav/events"][-1][1]
    assert (last.kind, last.level, last.text) == ("run_end", "warn", text)
    assert reader.metadata["topo_nav.end"]["status"] == "interrupted" and not reader.truncated


def test_run_time_never_goes_back_when_a_loop_restarts_its_clock(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLog(path, command="x", argv=[], config={}, seed=1) as log:
        for stamp in (0.0, 1.0, 2.0, 0.0, 0.5):
            log(EventRecord(stamp, "info", str(stamp)))
    times = [t for topic, t, _ in read_run_log(path) if topic == "/rosout"]
    assert times == sorted(times) and times[3] == times[2]


def test_a_simulator_already_running_starts_the_log_at_its_first_frame(tmp_path: Path) -> None:
    """Simulated stamps from 20 s on (``sim serve`` running before the follower joined)
    are logged from the log's opening, 2 s apart as they were, not 20 s ahead of it."""
    path = tmp_path / "run.mcap"
    opened = time.time_ns()
    with RunLog(path, command="x", argv=[], config={}, seed=1) as log:
        for stamp in (20.0, 21.0, 22.0):
            log(EventRecord(stamp, "info", str(stamp)))
    times = [t for topic, t, _ in read_run_log(path) if topic == "/rosout"]
    assert [t - times[0] for t in times] == [0, 1_000_000_000, 2_000_000_000]
    assert 0 <= times[0] - opened < 5e9


def test_bad_files_get_one_line_errors(tmp_path: Path) -> None:
    not_mcap = tmp_path / "a.mcap"
    not_mcap.write_text("hello, world\n")
    with pytest.raises(InputError, match="not an MCAP file"):
        read_run_log(not_mcap)
    empty = tmp_path / "b.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty file"):
        read_run_log(empty)
    with pytest.raises(InputError, match="no such file"):
        read_run_log(tmp_path / "missing.mcap")
    crashed = tmp_path / "c.mcap"
    partial_path(crashed).write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(InputError, match=r"crashed run left .*c\.partial\.mcap"):
        read_run_log(crashed)


def test_a_cut_file_reads_back_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLog(path, command="x", argv=[], config={}, seed=1, chunk_size=2048) as log:
        for r in synthetic_records(40, np.random.default_rng(1), image=False):
            log(r)
            log.flush()  # one chunk per record
    whole = sum(1 for topic, _, _ in read_run_log(path) if topic == "/homing/state")
    data = path.read_bytes()
    counts = []
    for keep in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut{keep}.mcap"
        cut.write_bytes(data[: int(len(data) * keep)])
        reader = read_run_log(cut)
        counts.append(sum(1 for topic, _, _ in reader if topic == "/homing/state"))
        assert reader.truncated and "truncated" in reader.warning
    assert whole == 40 and counts == sorted(counts) and 0 < counts[0] < whole


def test_a_damaged_chunk_is_skipped_and_said_and_the_others_read(tmp_path: Path) -> None:
    """Bytes flipped inside one chunk (its CRC fails) lose that chunk alone: the chunks
    after it are read, and the reader says the log is damaged, where it read the
    garbage as records of no channel and called the log complete."""
    path = tmp_path / "run.mcap"
    with RunLog(path, command="x", argv=[], config={}, seed=1, chunk_size=2048) as log:
        for r in synthetic_records(40, np.random.default_rng(1), image=False):
            log(r)
            log.flush()  # one chunk per record
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 16] = bytes(b ^ 0xFF for b in data[middle : middle + 16])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    reader = read_run_log(damaged)
    cycles = [msg.sequence for topic, _, msg in reader if topic == "/homing/state"]
    assert 30 <= len(cycles) < 40 and cycles[-1] == 39  # read on past the damage
    assert reader.truncated and reader.damaged >= 1
    assert "log is damaged: skipped" in reader.warning
    assert read_run_log(path).damaged == 0


def test_a_damaged_chunk_that_defined_a_channel_loses_only_its_own_messages(
    tmp_path: Path,
) -> None:
    """The chunk where ``/homing/state`` first appears holds its channel's definition:
    damaged, it costs that chunk's messages alone, the channel read from the summary
    for the chunks after it."""
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    with RunLog(path, command="x", argv=[], config={}, seed=1, chunk_size=2048) as log:
        for r in synthetic_records(40, np.random.default_rng(1), image=False):
            log(r)
            log.flush()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    homing = next(i for i, c in summary.channels.items() if c.topic == "/homing/state")
    first = min(
        (ci for ci in summary.chunk_indexes if homing in ci.message_index_offsets),
        key=lambda ci: ci.chunk_start_offset,
    )
    data = bytearray(path.read_bytes())
    middle = first.chunk_start_offset + first.chunk_length // 2
    data[middle : middle + 8] = bytes(b ^ 0xFF for b in data[middle : middle + 8])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    reader = read_run_log(damaged)
    cycles = [msg.sequence for topic, _, msg in reader if topic == "/homing/state"]
    assert reader.damaged == 1 and 38 <= len(cycles) <= 39 and cycles[-1] == 39
    assert f"Read the {reader.read} messages" in reader.warning
    assert reader.read >= reader.messages > 0


def test_a_log_of_its_magic_bytes_alone_has_nothing_to_replay(tmp_path: Path) -> None:
    from topo_nav.runlog.rundata import check_has_run, load_run

    path = tmp_path / "magic.mcap"
    write_run(tmp_path / "whole.mcap", cycles=2)
    path.write_bytes((tmp_path / "whole.mcap").read_bytes()[:8])
    with pytest.raises(InputError, match="holds no message before its cut"):
        check_has_run(load_run(path))


def test_the_flush_thread_writes_out_a_quiet_run(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    log = RunLog(path, command="x", argv=[], config={}, seed=1, flush_interval=0.2)
    try:
        log(EventRecord(0.0, "run_start", "go"))
        time.sleep(0.8)
        snapshot = tmp_path / "snap.mcap"
        snapshot.write_bytes(partial_path(path).read_bytes())
        reader = read_run_log(snapshot)
        assert [t for t, _, _ in reader] == ["/rosout", "/nav/events"] and reader.truncated
    finally:
        log.close()


CHILD = """
import sys, time
import numpy as np
from topo_nav.runlog import RunLog
from topo_nav.runlog._synthetic import synthetic_records
log = RunLog(sys.argv[1], command="sim homing", argv=sys.argv, config={}, seed=0)
for i, r in enumerate(synthetic_records(100000, np.random.default_rng(0))):
    log(r)
    print(i, time.time(), flush=True)
    time.sleep(0.002)
"""


def test_a_writer_killed_mid_run_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True
    )
    written: list[tuple[int, float]] = []
    try:
        assert child.stdout is not None
        while not written or written[-1][1] - written[0][1] < 2.0:
            i, t = child.stdout.readline().split()
            written.append((int(i), float(t)))
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    killed_at = time.time()
    assert not path.exists() and partial_path(path).exists()
    reader = read_run_log(partial_path(path))
    cycles = sum(1 for topic, _, _ in reader if topic == "/homing/state")
    assert reader.truncated
    # Records 0 and 1 are the world and the map, then 2 events: cycle k is record k + 4.
    must_have = max(i for i, t in written if t < killed_at - 1.0) - 4
    assert cycles >= must_have > 50


def test_log_arguments_and_the_observer_they_open(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    parser = argparse.ArgumentParser()
    add_log_arguments(parser)
    args = parser.parse_args(["--no-log"])
    with open_run_log(args, "sim homing", {}, 1) as observer:
        assert observer is ignore
    assert not (tmp_path / "runs").exists()
    args = parser.parse_args([])
    with open_run_log(args, "sim homing", {"a": 1}, 1) as observer:
        observer(EventRecord(0.0, "run_start", "go"))
    (made,) = (tmp_path / "runs").iterdir()
    assert made.name.endswith("-sim-homing.mcap") and made == tmp_path / observer.path
    with open_run_log(args, "sim homing", {"a": 1}, 1) as again:
        pass
    assert again.path != observer.path and again.path.exists()  # same second, new name
    args = parser.parse_args(["--log", "out/x.mcap"])
    with open_run_log(args, "follow", {}, None) as observer:
        pass
    assert (tmp_path / "out" / "x.mcap").exists()
    with pytest.raises(SystemExit):
        parser.parse_args(["--log", "a.mcap", "--no-log"])


def test_nan_and_missing_fields_are_written(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with RunLog(path, command="x", argv=[], config={}, seed=1) as log:
        log(
            CycleRecord(
                cycle=0, stamp=0.0, pose=None, home_pose=None, target_node=None, matches=0,
                inliers=0, errors_rad=np.zeros(0), rms_error_rad=float("nan"),
                homing_vector=np.zeros(3), step=np.zeros(3),
            )
        )  # fmt: skip
    (state,) = [m for t, _, m in read_run_log(path) if t == "/homing/state"]
    assert math.isnan(state.rms_error_rad) and math.isnan(state.distance_to_goal)
    assert state.dim == 3 and list(state.errors_rad) == [] and state.target_node == ""
    assert os.path.getsize(path) > 0


def _plain(value: object, name: str | None = None) -> object:
    """numpy arrays to lists, recursively (what mcap_ros2's encoder takes); an array
    of rows for a message array (``Point[]`` as ``(n, 3)``) to one dict per row."""
    from topo_nav.ros2.cdr import Packed, fields

    if isinstance(value, Packed):
        return [_plain(x, name) for x in value.items]
    if isinstance(value, dict) and name is not None:
        types = {f.name: f for f in fields(name)}
        out = {}
        for k, v in value.items():
            f = types[k]
            nested = None if f.base in ("string",) or "/" not in f.base else f.base
            if nested and isinstance(v, np.ndarray) and f.array is not None:
                names = [g.name for g in fields(nested)]
                v = [dict(zip(names, map(float, row), strict=True)) for row in v]
            if nested and isinstance(v, Packed):
                out[k] = _plain(v, nested)
            elif nested and f.array is not None:
                out[k] = [_plain(x, nested) for x in v]
            else:
                out[k] = _plain(v, nested)
        return out
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def test_the_fast_encoder_gives_mcap_ros2s_bytes_for_every_message() -> None:
    from mcap_ros2._dynamic import serialize_dynamic

    from topo_nav.ros2.cdr import encode
    from topo_nav.ros2.messages import schema_text
    from topo_nav.runlog._messages import RunClock, messages_from_record

    clock = RunClock()
    seen = set()
    for record in synthetic_records(3, np.random.default_rng(2)):
        for _topic, datatype, msg in messages_from_record(record, clock)[1]:
            reference = serialize_dynamic(datatype, schema_text(datatype))[datatype]
            assert encode(datatype, msg) == reference(_plain(msg, datatype)), datatype
            seen.add(datatype)
    assert len(seen) == 19  # standard and own types; some serve several topics


RACER = """
import argparse, os, sys, time
import numpy as np
from topo_nav.records import EventRecord
from topo_nav.runlog import add_log_arguments, open_run_log
from topo_nav.runlog._synthetic import synthetic_records
i, start = int(sys.argv[1]), float(sys.argv[2])
parser = argparse.ArgumentParser()
add_log_arguments(parser)
args = parser.parse_args([])
records = list(synthetic_records(20, np.random.default_rng(i), image=False))
while time.time() < start:
    time.sleep(0.001)
with open_run_log(args, "sim homing", {"child": i}, i) as observer:
    for r in records:
        observer(r)
    observer(EventRecord(99.0, "info", f"child {i}"))
print(observer.path)
"""


def test_runs_started_together_get_distinct_complete_logs(tmp_path: Path) -> None:
    """8 processes open the default log in the same instant (same second, same name)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    start = time.time() + 3.0
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(i), str(start)],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)},
        )
        for i in range(8)
    ]
    paths = {}
    try:
        for i, proc in enumerate(procs):
            out, err = proc.communicate(timeout=120)
            assert proc.returncode == 0, err
            paths[i] = tmp_path / out.strip()
    finally:  # a failure leaves none of them running
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert len(set(paths.values())) == 8
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == sorted(
        p.name for p in paths.values()
    )  # no partial file left, nothing else
    for i, path in paths.items():
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            texts = [m.msg for *_, m in reader.iter_decoded_messages(topics=["/rosout"])]
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert texts[-1].endswith(f"child {i}") and not any("child" in t for t in texts[:-1])
        assert json.loads(meta["topo_nav.run"]["config"]) == {"child": i}
        assert meta["topo_nav.end"]["status"] == "ok"


def test_a_unique_log_never_replaces_another_runs_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    first = RunLog(path, command="x", argv=[], config={}, seed=1, unique=True)
    second = RunLog(path, command="x", argv=[], config={}, seed=2, unique=True)
    assert first.partial_path != second.partial_path  # exclusive partial files
    path.write_bytes(b"another run's --log")  # the name is taken while they run
    assert first.close() == tmp_path / "run-2.mcap"
    assert second.close() == tmp_path / "run-3.mcap"
    assert path.read_bytes() == b"another run's --log"
    assert _seed(tmp_path / "run-3.mcap") == 2 and _seed(tmp_path / "run-2.mcap") == 1
    third = RunLog(path, command="x", argv=[], config={}, seed=3)  # explicit --log
    assert third.close() == path and _seed(path) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run-2.mcap", "run-3.mcap", "run.mcap"]


def _seed(path: Path) -> int | None:
    reader = read_run_log(path)
    list(reader)
    return reader.run_info["seed"]


def test_a_run_that_fails_before_its_first_record_leaves_no_log(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    parser = argparse.ArgumentParser()
    add_log_arguments(parser)
    with pytest.raises(ValueError, match="bad flag"):
        with open_run_log(parser.parse_args([]), "sim homing", {}, 1) as observer:
            assert observer.path is None
            raise ValueError("bad flag")
    assert not (tmp_path / "runs").exists()
    with pytest.raises(InputError, match="is a directory"):
        with open_run_log(parser.parse_args(["--log", str(tmp_path)]), "x", {}, 1):
            pass
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="is not a directory"):
        with open_run_log(parser.parse_args(["--log", "afile/sub/x.mcap"]), "x", {}, 1):
            pass


def test_the_chunk_appender_writes_add_messages_bytes() -> None:
    """``_append.ChunkAppender`` against ``mcap``'s own ``add_message``: the same file,
    chunks split at the same sizes, times out of order included."""
    import io

    from mcap.writer import CompressionType, Writer

    from topo_nav.runlog._append import appender

    rng = np.random.default_rng(5)
    messages = [
        (int(rng.integers(1, 4)), int(t), rng.bytes(int(rng.integers(0, 900))))
        for t in rng.integers(10**9, 2 * 10**9, 300)
    ]
    files = []
    for fast in (False, True):
        out = io.BytesIO()
        w = Writer(out, chunk_size=20_000, compression=CompressionType.ZSTD)
        w.start("ros2", "test")
        schema = w.register_schema("s", "ros2msg", b"int32 a")
        channels = [w.register_channel(f"/t{i}", "cdr", schema) for i in range(4)]
        add = appender(w, getattr(w, "_Writer__finalize_chunk", None)) if fast else None
        assert (add is not None) == fast
        for ch, t, data in messages:
            if add is not None:
                add(channels[ch], t, data)
            else:
                w.add_message(channel_id=channels[ch], log_time=t, data=data, publish_time=t)
        w.finish()
        files.append(out.getvalue())
    assert len(files[0]) > 100_000 and files[0] == files[1]
