"""The write policy (``topo_nav.files.atomic``): one test per data-loss defect of the second
hostile-input review (``reviews/bad-input-2.md``), built as the review reproduced it."""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
from pathlib import Path

import pytest
from shared import APARTMENT_MAP

from topo_nav.cli import main
from topo_nav.errors import InputError
from topo_nav.files.atomic import OutputKind, atomic_file, check_output
from topo_nav.mapping.store import data_dir, load_map

ROOT = Path(__file__).resolve().parent.parent
IMAGES = ROOT / "datasets" / "apartment_seq" / "images"
COMMITTED = APARTMENT_MAP


def digest(path: Path) -> str:
    """A hash of a file or of a whole tree (names and bytes)."""
    h = hashlib.sha256()
    for p in sorted([path, *path.rglob("*")] if path.is_dir() else [path]):
        h.update(str(p.relative_to(path)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def one_error(capsys) -> str:
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("topo-nav: error: ")
    return line


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("six")
    for p in sorted(IMAGES.iterdir())[:6]:
        shutil.copy(p, d / p.name)
    return d


def build(six: Path, out: Path, *extra: str) -> int:
    argv = ["map", "build", "--images", str(six), "--camera", "equirect", "--no-log", "--json"]
    return main([*argv, "--features", "200", "--out", str(out), *extra])


@pytest.fixture
def a_map(tmp_path) -> Path:
    m = tmp_path / "M"
    shutil.copytree(COMMITTED, m)
    return m


# -- 1. a folder named like save debris ---------------------------------------------------


def test_a_users_dated_folder_is_never_save_debris(six, tmp_path, capsys):
    dated = tmp_path / "dated"
    (dated / "data-2024-05").mkdir(parents=True)
    (dated / "data-2024-05" / "survey.csv").write_text("x\n")
    before = digest(dated)
    assert build(six, dated) == 2
    assert "holds files that are not a topo_nav map (data-2024-05)" in one_error(capsys)
    assert digest(dated) == before
    # inside a map, with --force: the map is replaced and the user's folder stays
    m = tmp_path / "usermap"
    assert build(six, m) == 0
    (m / "data-2023-11").mkdir()
    (m / "data-2023-11" / "survey.csv").write_text("y\n")
    capsys.readouterr()
    assert build(six, m, "--force") == 0
    assert (m / "data-2023-11" / "survey.csv").read_text() == "y\n"
    assert sorted(os.listdir(m)) == sorted(["map.json", "data-2023-11", data_dir(m).name])


# -- 2. keyframes/, index.npz, snapshots.npz of the user in a format 3 map -----------------


def test_a_save_leaves_the_users_files_in_a_current_map(six, tmp_path, capsys):
    m = tmp_path / "usermap"
    assert build(six, m) == 0
    (m / "keyframes").mkdir()
    (m / "keyframes" / "best.jpg").write_bytes(b"x")
    (m / "index.npz").write_bytes(b"y")
    (m / "snapshots.npz").write_bytes(b"z")
    (m / "notes.txt").write_text("mine\n")
    mine = {n: digest(m / n) for n in ("keyframes", "index.npz", "snapshots.npz", "notes.txt")}
    assert build(six, m, "--force") == 0
    assert {n: digest(m / n) for n in mine} == mine
    assert len(load_map(m)) >= 1


def test_upgrading_a_format_2_map_removes_only_what_its_map_json_named(a_map, tmp_path):
    from topo_nav.mapping.store import save_map

    (a_map / "keyframes").mkdir(exist_ok=True)
    (a_map / "keyframes" / "best-of-the-user.jpg").write_bytes(b"x")
    m = load_map(a_map)
    save_map(m, a_map, overwrite=True)
    assert not (a_map / "snapshots.npz").exists()  # the old map's own, by its map.json
    assert (a_map / "keyframes" / "best-of-the-user.jpg").read_bytes() == b"x"
    assert len(load_map(a_map)) == len(m)


# -- 3. map export --out onto anything ------------------------------------------------------


@pytest.mark.parametrize("fmt", ["graphml", "geojson", "tmap2", "rrd"])
def test_export_refuses_its_own_map_and_a_file_not_its_kind(fmt, a_map, tmp_path, capsys):
    before = digest(a_map)
    for force in ([], ["--force"]):
        argv = ["map", "export", str(a_map), "--format", fmt, "--out", str(a_map / "map.json")]
        assert main([*argv, *force]) == 2
        assert "is the command's own input" in one_error(capsys)
    assert digest(a_map) == before and len(load_map(a_map)) > 1
    precious = tmp_path / "precious.txt"
    precious.write_text("important\n")
    out = ["map", "export", str(a_map), "--format", fmt, "--out"]
    assert main([*out, str(precious), "--force"]) == 2
    assert f"exists and is not a {fmt} export" in one_error(capsys)
    assert precious.read_text() == "important\n"
    # an earlier export of the same format: refused, then replaced with --force
    again = tmp_path / f"m.{fmt}"
    assert main([*out, str(again)]) == 0
    assert main([*out, str(again)]) == 2 and "give --force" in one_error(capsys)
    assert main([*out, str(again), "--force"]) == 0


# -- 4. follow --log onto a text file, an earlier log, the map's own map.json -----------------


def test_follow_log_refuses_what_is_not_an_earlier_log(a_map, tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    follow = ["follow", "--map", str(a_map), "--world", "apartment", "--start", "0"]
    follow += ["--goal", "1", "--log"]
    before = digest(a_map)
    assert main([*follow, str(notes)]) == 2
    assert "exists and is not a topo-nav run log" in one_error(capsys)
    assert main([*follow, str(a_map / "map.json"), "--force"]) == 2
    assert "is the command's own input" in one_error(capsys)
    assert notes.read_text() == "mine\n" and digest(a_map) == before
    # an earlier run's log is kept unless --force is given
    previous = tmp_path / "previous_run.mcap"
    homing = ["sim", "homing", "--trials", "1", "--iterations", "3", "--json", "--log"]
    assert main([*homing, str(previous)]) == 0
    first = previous.read_bytes()
    capsys.readouterr()
    assert main([*follow, str(previous)]) == 2
    assert "give --force to replace it" in one_error(capsys)
    assert previous.read_bytes() == first
    assert main([*homing, str(previous), "--seed", "7", "--force"]) == 0
    assert previous.read_bytes() != first


# -- 5. replay X --save X ---------------------------------------------------------------------


def test_replay_never_saves_over_its_input(tmp_path, capsys):
    log = tmp_path / "run.rrd"  # the MCAP log, named .rrd as in the review
    assert main(["sim", "homing", "--trials", "1", "--iterations", "3", "--log", str(log)]) == 0
    before = log.read_bytes()
    capsys.readouterr()
    for force in ([], ["--force"]):
        assert main(["replay", str(log), "--save", str(log), *force]) == 2
        assert "is the command's own input" in one_error(capsys)
    assert log.read_bytes() == before
    link = tmp_path / "link.rrd"
    link.symlink_to(log)
    assert main(["replay", str(log), "--save", str(link), "--force"]) == 2
    assert log.read_bytes() == before


# -- 6. device nodes, FIFOs and symbolic links ----------------------------------------------------


def test_a_fifo_at_out_is_refused_and_left(a_map, tmp_path, capsys):
    fifo = tmp_path / "out.geojson"
    os.mkfifo(fifo)
    argv = ["map", "export", str(a_map), "--format", "geojson", "--out", str(fifo), "--force"]
    assert main(argv) == 2
    assert "is a FIFO; refusing to write there" in one_error(capsys)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod of a character device needs root")
def test_a_device_node_at_out_is_refused_and_left(a_map, tmp_path, capsys):
    dev = tmp_path / "fakedev.geojson"
    os.mknod(dev, stat.S_IFCHR | 0o600, os.makedev(1, 3))  # /dev/null's numbers
    argv = ["map", "export", str(a_map), "--format", "geojson", "--out", str(dev), "--force"]
    assert main(argv) == 2
    assert "is a character device" in one_error(capsys)
    assert stat.S_ISCHR(os.lstat(dev).st_mode)


def test_a_symlink_is_written_through_and_stays_a_link(a_map, tmp_path, capsys):
    target = tmp_path / "real.geojson"
    link = tmp_path / "link.geojson"
    out = ["map", "export", str(a_map), "--format", "geojson", "--out"]
    assert main([*out, str(target)]) == 0
    link.symlink_to(target)
    first = target.read_bytes()
    target.write_bytes(first.replace(b"FeatureCollection", b"FeatureCollection", 1) + b" ")
    assert main([*out, str(link), "--force"]) == 0
    assert link.is_symlink() and target.read_bytes() == first
    dangling = tmp_path / "dangling.geojson"
    dangling.symlink_to(tmp_path / "nowhere" / "x.geojson")
    capsys.readouterr()
    assert main([*out, str(dangling)]) == 2
    assert "is a symbolic link to" in one_error(capsys)


# -- the policy itself ----------------------------------------------------------------------------


def test_check_output_rules(tmp_path):
    kind = OutputKind("note", lambda head: head.startswith(b"NOTE"))
    mine, other = tmp_path / "mine.txt", tmp_path / "other.txt"
    mine.write_bytes(b"NOTE 1")
    other.write_bytes(b"something else")
    assert check_output(tmp_path / "new.txt", "--out", kind) == tmp_path / "new.txt"
    assert check_output(mine, "--out", kind, force=True) == mine
    with pytest.raises(InputError, match=r"^--out .*mine.txt: exists \(a note\); give --force"):
        check_output(mine, "--out", kind)
    with pytest.raises(InputError, match="exists and is not a note; refusing to replace it"):
        check_output(other, "--out", kind, force=True)
    with pytest.raises(InputError, match="is a directory"):
        check_output(tmp_path, "--out", kind, force=True)
    with pytest.raises(InputError, match="own input"):
        check_output(mine, "--out", kind, force=True, inputs=[mine])
    with pytest.raises(InputError, match="own input"):
        check_output(tmp_path / "new.txt", "--out", kind, force=True, inputs=[tmp_path])


def test_atomic_file_leaves_the_old_file_on_an_error(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError), atomic_file(p) as f:
        f.write("half")
        raise RuntimeError("boom")
    assert p.read_text() == "old" and os.listdir(tmp_path) == ["f.txt"]
    link = tmp_path / "l.txt"
    link.symlink_to(p)
    with atomic_file(link) as f:
        f.write("new")
    assert link.is_symlink() and p.read_text() == "new"


def test_trials_csv_replaces_only_an_earlier_trials_csv(tmp_path, capsys):
    notes = tmp_path / "notes.csv"
    notes.write_text("a,b\n1,2\n")
    homing = ["sim", "homing", "--trials", "2", "--iterations", "3", "--no-log", "--json"]
    assert main([*homing, "--trials-csv", str(notes), "--force"]) == 2
    assert "exists and is not a trials CSV of sim homing" in one_error(capsys)
    assert notes.read_text() == "a,b\n1,2\n"
    csv = tmp_path / "trials.csv"
    assert main([*homing, "--trials-csv", str(csv)]) == 0
    assert main([*homing, "--trials-csv", str(csv)]) == 2 and "give --force" in one_error(capsys)
    assert main([*homing, "--trials-csv", str(csv), "--force"]) == 0
