"""Nothing lost: a map survives a save killed at any step, and nothing is clobbered.

The kills are real: the save runs in a forked child that SIGKILLs itself at one step of
:data:`topo_nav.mapping._mapdir.SAVE_STEPS`; the parent then loads what is left.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from topo_nav.cli import main
from topo_nav.core.snapshot import Snapshot
from topo_nav.errors import InputError
from topo_nav.mapping import _mapdir
from topo_nav.mapping.localise import LocaliserConfig, PlaceIndex
from topo_nav.mapping.store import data_dir, load_map, save_map
from topo_nav.mapping.topomap import TopoMap
from topo_nav.vision.camera import Equirectangular

LOCALISER = LocaliserConfig(branching=4, depth=2, train_descriptors=50, candidates=3)


def small_map(seed: int, nodes: int) -> TopoMap:
    """A map of ``nodes`` random snapshots (poses in the apartment), with a place index."""
    rng = np.random.default_rng(seed)
    m = TopoMap(camera=Equirectangular(512, 256), localiser=LOCALISER)
    for i in range(nodes):
        b = rng.normal(size=(30, 3))
        snap = Snapshot(
            keypoints_px=rng.uniform(0, 256, (30, 2)),
            bearings=b / np.linalg.norm(b, axis=1, keepdims=True),
            descriptors=rng.integers(0, 256, (30, 32), dtype=np.uint8),
            thumbnail=rng.integers(0, 256, (4, 8, 3), dtype=np.uint8),
            pose=(2.5 + 0.5 * i, 6.25, 1.0, 0.0),
        )
        m.add_node(str(i), snap, f"{i}.png", float(i))
    for i in range(nodes - 1):
        m.add_edge(str(i), str(i + 1), length=0.5, matches=30, inliers=20)
    m.index = PlaceIndex.build({n: m.snapshot(n).descriptors for n in m.nodes}, LOCALISER)
    return m


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def flat_layout(root: Path) -> None:
    """Rewrite a saved map in the format 2 layout (the files directly in the directory)."""
    gen = data_dir(root)
    (gen / _mapdir.MARKER).unlink()  # format 2 had no generations, so no marker
    for f in gen.iterdir():
        f.rename(root / f.name)
    gen.rmdir()
    doc = json.loads((root / "map.json").read_text())
    del doc["data"]
    doc["version"] = 2
    (root / "map.json").write_text(json.dumps(doc))


def killed_save(m: TopoMap, target: Path, step: str, **kw) -> int:
    """Save ``m`` in a forked child that SIGKILLs itself right after ``step``; its status."""
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:

            def crash(reached: str) -> None:
                if reached == step:
                    os.kill(os.getpid(), signal.SIGKILL)

            _mapdir.reached = crash
            save_map(m, target, **kw)
        finally:
            os._exit(0)
    deadline = time.monotonic() + 60
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
        time.sleep(0.01)


OLD, NEW = small_map(1, 4), small_map(2, 7)
SWITCH = _mapdir.SAVE_STEPS.index("switched")


def test_every_step_of_a_save_is_reported_in_order(tmp_path, monkeypatch):
    seen: list[str] = []
    monkeypatch.setattr(_mapdir, "reached", seen.append)
    save_map(OLD, tmp_path / "m", keyframes=True)
    assert tuple(seen) == _mapdir.SAVE_STEPS


@pytest.mark.parametrize("layout", ["format 3", "format 2"])
def test_a_save_killed_at_any_step_leaves_the_old_map_or_the_new(tmp_path, layout):
    survived = 0
    for k, step in enumerate(_mapdir.SAVE_STEPS):
        target = tmp_path / f"m{k}"
        save_map(OLD, target)
        if layout == "format 2":
            flat_layout(target)
        status = killed_save(NEW, target, step, keyframes=True, overwrite=True)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, step
        back = load_map(target)
        want = OLD if k < SWITCH else NEW
        assert back.nodes == want.nodes, step
        assert all(
            np.array_equal(back.snapshot(n).descriptors, want.snapshot(n).descriptors)
            for n in want.nodes
        ), step
        assert back.index is not None and back.index.node_ids == tuple(want.nodes), step
        # the next save removes the dead writer's debris and leaves one generation
        save_map(small_map(3, 5), target, overwrite=True)
        assert len(load_map(target)) == 5
        assert sorted(os.listdir(target)) == sorted(["map.json", data_dir(target).name]), step
        survived += 1
    assert survived == len(_mapdir.SAVE_STEPS) == 10


def test_a_first_save_killed_at_any_step_leaves_no_map_or_the_new_one(tmp_path):
    for k, step in enumerate(_mapdir.SAVE_STEPS):
        target = tmp_path / f"m{k}"
        status = killed_save(NEW, target, step)
        assert os.WIFSIGNALED(status), step
        if k < SWITCH:
            with pytest.raises(InputError, match=r"map\.json: missing"):
                load_map(target)
            assert _mapdir.target_kind(target) == "free"  # only debris: no --force needed
            save_map(OLD, target)
            assert load_map(target).nodes == OLD.nodes
        else:
            assert load_map(target).nodes == NEW.nodes
        assert sorted(os.listdir(tmp_path))[-1] == f"m{k}"  # nothing written beside it


def test_debris_of_a_live_writer_is_left_alone_until_it_is_gone(tmp_path):
    target = tmp_path / "m"
    save_map(OLD, target)
    writer = subprocess.Popen(["sleep", "30"])
    try:
        debris = target / f"data-{writer.pid}-0badc0de"
        debris.mkdir()
        (debris / _mapdir.MARKER).write_bytes(debris.name.encode())  # as a save begins
        (debris / "snapshots.npz").write_bytes(b"half written")
        save_map(NEW, target, overwrite=True)
        assert debris.is_dir()  # its writer still runs
    finally:
        writer.kill()
        writer.wait()
    save_map(OLD, target, overwrite=True)
    assert not debris.exists()
    assert sorted(os.listdir(target)) == sorted(["map.json", data_dir(target).name])


def test_saving_over_a_format_2_map_upgrades_it_and_removes_its_files(tmp_path):
    target = tmp_path / "m"
    save_map(OLD, target, keyframes=True)
    flat_layout(target)
    (target / "notes.txt").write_text("mine\n")  # a user's file in a map directory stays
    assert load_map(target).nodes == OLD.nodes
    save_map(NEW, target, overwrite=True)
    assert sorted(os.listdir(target)) == sorted(["map.json", "notes.txt", data_dir(target).name])
    assert json.loads((target / "map.json").read_text())["version"] == 3


def test_the_committed_format_2_map_loads():
    m = load_map(Path(__file__).resolve().parent.parent / "maps" / "apartment")
    assert len(m) > 30 and m.index is not None and m.camera is not None


# -- refusing to clobber -------------------------------------------------------------------


def test_save_map_refuses_a_directory_that_is_not_a_map(tmp_path):
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("important\n")
    before = tree_digest(precious)
    for overwrite in (False, True):
        with pytest.raises(InputError, match=r"holds files that are not a topo_nav map"):
            save_map(OLD, precious, overwrite=overwrite)
    assert tree_digest(precious) == before and sorted(os.listdir(precious)) == ["notes.txt"]
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="exists and is not a directory"):
        save_map(OLD, tmp_path / "afile", overwrite=True)
    (tmp_path / "empty").mkdir()
    save_map(OLD, tmp_path / "empty")  # an empty directory holds nothing to lose
    assert len(load_map(tmp_path / "empty")) == 4


def _no_build(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the long work started before the paths were checked")

    monkeypatch.setattr("topo_nav.mapping.builder.build_map", refuse)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("topo-nav: error:"), err
    return err[0]


def test_map_build_checks_out_first_and_replaces_a_map_only_with_force(
    tmp_path, capsys, monkeypatch
):
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("important\n")
    (tmp_path / "afile").write_text("x")
    existing = tmp_path / "existing"
    save_map(OLD, existing)
    before = tree_digest(existing)
    build = ["map", "build", "--world", "room", "--no-log", "--out"]
    with monkeypatch.context() as mp:
        _no_build(mp)
        for out, force, message in [
            (precious, True, "holds files that are not a topo_nav map (notes.txt)"),
            (tmp_path / "afile" / "map", False, "afile is not a directory"),
            (existing, False, "holds a map already; give --force to replace it"),
        ]:
            assert main([*build, str(out), *(["--force"] if force else [])]) == 2
            assert message in _one_error_line(capsys)
    assert (precious / "notes.txt").read_text() == "important\n"
    assert sorted(os.listdir(precious)) == ["notes.txt"]
    assert tree_digest(existing) == before
    assert main([*build, str(existing), "--step", "0.5", "--features", "200", "--force"]) == 0
    assert len(load_map(existing)) != len(OLD)


def test_demo_never_replaces_a_map_or_a_directory_it_was_not_asked_to(
    tmp_path, capsys, monkeypatch
):
    _no_build(monkeypatch)
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("important\n")
    other_world = tmp_path / "other"
    save_map(OLD, other_world)  # random snapshots: they match no view of the apartment
    before = tree_digest(other_world)
    (tmp_path / "afile").write_text("x")
    log = ["--log", str(tmp_path / "d.mcap")]
    cases = [
        (["--map", str(precious), "--force"], "holds files that are not a topo_nav map"),
        (["--map", str(tmp_path / "afile")], "exists and is not a directory"),
        (["--map", str(other_world)], "does not match world 'apartment'"),
        (["--map", str(other_world), "--log", str(tmp_path)], "is a directory"),
    ]
    for argv, message in cases:
        assert main(["demo", *argv, *log[: 0 if "--log" in argv else 2], "--json"]) == 2
        line = _one_error_line(capsys)
        assert message in line, line
    assert "--force rebuilds it" in _last_stale_message(tmp_path, other_world, capsys)
    assert (precious / "notes.txt").read_text() == "important\n"
    assert sorted(os.listdir(precious)) == ["notes.txt"]
    assert tree_digest(other_world) == before
    assert not (tmp_path / "d.mcap").exists()


def test_the_demo_replay_file_is_checked_before_the_run(tmp_path, capsys, monkeypatch):
    """``--rrd`` (or the log's path with ``.rrd``) that is the log itself, a user's
    file, not a ``.rrd``, inside the map or a directory is refused before any work, and
    the hint says what the demo's ``--force`` also does."""
    _no_build(monkeypatch)
    save_map(OLD, tmp_path / "m")
    (tmp_path / "foo.rrd").write_text("precious\n")
    (tmp_path / "bar.rrd").mkdir()
    (tmp_path / "old.mcap").write_bytes(b"")
    cases = [
        (["--log", "d1.mcap", "--rrd", "d1.mcap"], "--rrd wants a .rrd path"),
        (["--log", "d2.rrd"], "is the run log's path (--log)"),
        (["--log", "d5.rrd", "--rrd", "d5.rrd"], "--rrd d5.rrd: is the run log's path (--log)"),
        (["--log", "foo.mcap"], "foo.rrd: exists and is not a rerun recording"),
        (["--log", "d3.mcap", "--rrd", "out.txt"], "--rrd wants a .rrd path"),
        (["--log", "d4.mcap", "--rrd", "m/x.rrd"], "is the command's own input"),
        (["--log", "bar.mcap"], "bar.rrd: is a directory"),
    ]
    monkeypatch.chdir(tmp_path)
    for argv, message in cases:
        assert main(["demo", "--map", "m", *argv]) == 2
        line = _one_error_line(capsys)
        assert message in line, line
    assert (tmp_path / "foo.rrd").read_text() == "precious\n"
    assert not list(tmp_path.glob("d*.mcap"))  # no run began
    from topo_nav.commands.demo import FORCE_HINT, check_rrd_path

    (tmp_path / "earlier.rrd").write_bytes(b"RRF2" + bytes(60))  # a recording's head
    with pytest.raises(InputError, match=re.escape(FORCE_HINT)):
        check_rrd_path(None, tmp_path / "earlier.mcap", tmp_path / "m", force=False)


def test_a_fresh_logs_replay_never_replaces_a_file_there(tmp_path, caplog):
    """Beside a default log (its name chosen at the run) a file with the replay's name
    is left as it is, with a warning, and no replay is written."""
    from topo_nav.sim.demo import _replayed

    (tmp_path / "run.rrd").write_text("precious\n")
    assert _replayed(tmp_path / "run.mcap", None, fresh_log=True, force=False) is None
    assert (tmp_path / "run.rrd").read_text() == "precious\n"
    assert "not replayed" in caplog.text and "is not a rerun recording" in caplog.text


def _last_stale_message(tmp_path, stale, capsys) -> str:
    assert main(["demo", "--map", str(stale), "--log", str(tmp_path / "d.mcap")]) == 2
    return _one_error_line(capsys)


def test_the_demo_log_takes_a_fresh_name_unless_one_is_given(tmp_path, monkeypatch):
    from topo_nav.sim import demo

    class Stop(Exception):
        pass

    calls = []

    def fake_runlog(path, **kw):
        calls.append((Path(path), kw["unique"]))
        raise Stop

    monkeypatch.setattr("topo_nav.runlog.RunLog", fake_runlog)
    monkeypatch.setattr(demo, "ensure_world_map", lambda *a, **k: (NEW, False))
    monkeypatch.chdir(tmp_path)
    for given in (None, tmp_path / "mine.mcap"):
        with pytest.raises(Stop):
            demo.teach_and_repeat("unused", given, start_xy=(2.5, 6.25), goal_xy=(5.0, 6.25))
    (default, unique_default), (mine, unique_mine) = calls
    assert default.parent.name == "runs" and default.name.endswith("-demo.mcap")
    assert unique_default is True
    assert mine == tmp_path / "mine.mcap" and unique_mine is False
