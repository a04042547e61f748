"""``topo-nav sim homing``: JSON output, the readable table, bad flags."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from topo_nav.cli import main

ROOT = Path(__file__).resolve().parent.parent
KEYS = {
    "world", "dim", "trials", "features", "features_counted", "iterations", "success_radius",
    "seed", "success_rate", "final_error", "iterations_to_success", "log",
}  # fmt: skip


@pytest.fixture(autouse=True)
def in_tmp_dir(tmp_path, monkeypatch):
    """Run each command in a fresh directory, so its default ``runs/`` log lands there."""
    monkeypatch.chdir(tmp_path)


def run_json(capsys, *flags):
    assert main(["sim", "homing", "--json", *flags]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


def test_json_2d_defaults(capsys):
    s = run_json(capsys, "--trials", "8", "--seed", "3")
    assert set(s) == KEYS
    assert (s["world"], s["dim"], s["features"], s["iterations"]) == ("paper2d", 2, 3, 50)
    assert s["trials"] == 8 and s["seed"] == 3 and s["success_radius"] == 1.0
    assert set(s["final_error"]) == {"median", "p90", "max"}
    assert set(s["iterations_to_success"]) == {"median", "max"}
    assert s["success_rate"] >= 0.75 and s["final_error"]["median"] < 1.0


def test_features_says_what_it_counts_in_the_json_and_the_table(capsys):
    """Landmarks picked per cycle in a landmark world, the most keypoints an image gives
    with --vision: ``features_counted`` says which, and the table's row is named so."""
    s = run_json(capsys, "--trials", "2", "--landmarks-per-cycle", "5", "--no-log")
    assert (s["features"], s["features_counted"]) == (5, "landmarks_per_cycle")
    vision = ["--world", "room", "--vision", "--image-size", "192x96", "--trials", "1"]
    vision += ["--iterations", "2", "--features", "300", "--no-log"]
    v = run_json(capsys, *vision)
    assert (v["features"], v["features_counted"]) == (300, "max_keypoints_per_image")
    assert set(v) == KEYS | {"matches", "inliers", "camera", "image_size"}
    assert main(["sim", "homing", "--trials", "2", "--no-log"]) == 0
    assert "\nlandmarks per cycle           3\n" in capsys.readouterr().out
    assert main(["sim", "homing", *vision]) == 0
    assert "\nmax keypoints per image       300\n" in capsys.readouterr().out


def test_json_3d_unicycle_is_rejected_and_flyer_runs(capsys):
    assert main(["sim", "homing", "--world", "paper3d", "--kinematics", "unicycle"]) == 2
    assert "unicycle kinematics work in 2D only" in capsys.readouterr().err
    s = run_json(
        capsys, "--world", "paper3d", "--kinematics", "flyer", "--trials", "4", "--scale", "1"
    )
    assert s["dim"] == 3 and s["features"] == 4 and s["success_radius"] == 0.01
    tilted = run_json(capsys, "--world", "paper3d", "--tilt-deg", "10", "--trials", "4")
    assert tilted["success_rate"] >= 0.75


def test_same_seed_same_result_and_scale_invariance(capsys):
    a = run_json(capsys, "--trials", "3", "--scale", "1")
    b = run_json(capsys, "--trials", "3", "--scale", "10000")
    assert a["success_rate"] == b["success_rate"]
    assert a["final_error"]["median"] * 1e4 == pytest.approx(b["final_error"]["median"])


def test_table_output_and_default_log(capsys, tmp_path):
    assert main(["sim", "homing", "--trials", "2", "--iterations", "5"]) == 0
    out = capsys.readouterr().out
    assert "success rate" in out and "final error median" in out
    logs = list((tmp_path / "runs").glob("*-sim-homing.mcap"))
    assert len(logs) == 1 and logs[0].stat().st_size > 0


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--scale", "-1"], "--scale must be a positive number"),
        (["--landmarks-per-cycle", "2"], "--landmarks-per-cycle must be at least 3 in 2D"),
        (["--features", "2"], "--features (now --landmarks-per-cycle) must be at least 3 in 2D"),
        (["--features", "4", "--landmarks", "3"], "must be at least --features (now --landmarks"),
        (["--world", "paper3d", "--landmarks-per-cycle", "3"], "must be at least 4 in 3D"),
        (["--trials", "0"], "--trials must be at least 1"),
        (["--iterations", "0"], "--iterations must be at least 1"),
        (["--noise-deg", "-1"], "--noise-deg must be >= 0"),
        (["--outliers", "1.5"], "--outliers must be a fraction"),
        (["--max-step", "0"], "--max-step must be a positive number"),
        (["--success-radius", "nan"], "--success-radius must be a positive number"),
        (["--landmarks", "2"], "--landmarks (2) must be at least --landmarks-per-cycle (3)"),
        (["--world", "paper2d", "--dim", "3"], "--world paper2d is 2D"),
        (["--vision"], "--vision needs a rendered --world (room, apartment, office, house)"),
        (["--tilt-deg", "5"], "--tilt-deg applies to 3D worlds only"),
        (["--image-size", "64x32"], "--image-size applies to --vision only"),
        # --vision used to rewrite or ignore these
        (["--world", "room", "--features", "0"], "--features must be at least 8, got 0"),
        (["--world", "room", "--scale", "nan"], "--scale applies to landmark worlds only"),
        (["--world", "room", "--landmarks-per-cycle", "5"], "--landmarks-per-cycle applies to"),
        (["--world", "room", "--noise-deg", "1"], "--noise-deg applies to landmark worlds"),
        (["--world", "room", "--max-step", "nan"], "--max-step must be a positive number"),
        (["--world", "room", "--trials", "0"], "--trials must be at least 1"),
        (["--world", "room", "--image-size", "big"], "--image-size must look like WIDTHxHEIGHT"),
        (["--world", "room", "--image-size", "8x8"], "--image-size must be at least 16x16"),
        (["--world", "room", "--dim", "2", "--kinematics", "flyer"], "flyer kinematics work in"),
        # bounded before anything is allocated
        (["--trials", "1000000000"], "--trials must be at most 1,000,000, got 1,000,000,000"),
        (["--world", "room", "--trials", "1000001"], "--trials must be at most 1,000,000"),
        (["--world", "room", "--image-size", "100000x50000"], "more than the limit of"),
        # squared distances would overflow or underflow
        (["--scale", "1e300"], "--scale must be between 1e-06 and 1e+06 m, got 1e+300"),
        (["--scale", "1e-300"], "--scale must be between 1e-06 and 1e+06 m, got 1e-300"),
    ],
)
def test_bad_flags_give_one_line_and_exit_2(capsys, flags, message):
    assert main(["sim", "homing", *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_console_script_prints_one_json_object():
    exe = ROOT / ".venv" / "bin" / "topo-nav"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "topo_nav.cli"]
    out = subprocess.run(
        [*cmd, "sim", "homing", "--json", "--trials", "3", "--world", "paper3d"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    s = json.loads(out.stdout)
    assert set(s) == KEYS and s["dim"] == 3 and out.stdout.count("\n") == 1


def test_robust_flag(capsys):
    flags = ["--trials", "3", "--landmarks-per-cycle", "20", "--outliers", "0.1", "--robust", "2"]
    s = run_json(capsys, *flags)
    assert s["features"] == 20
    again = run_json(capsys, *[f.replace("landmarks-per-cycle", "features") for f in flags])
    assert {**again, "log": None} == {**s, "log": None}  # each run its own log
    assert main(["sim", "homing", "--robust", "-1"]) == 2
    assert "--robust must be a positive number" in capsys.readouterr().err
