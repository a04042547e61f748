"""Sweeps (``topo_nav.sim.sweep``): serial without Dask, a local Dask cluster with exactly
the serial results, the per-trial CSV, and one-line errors for what cannot run."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shared import free_port

from topo_nav.cli import main
from topo_nav.core.homing import HomingConfig, HomingController
from topo_nav.errors import InputError
from topo_nav.sim import sweep as sweep_module
from topo_nav.sim.homing_sweep import sweep_trials, trial_rows
from topo_nav.sim.landmarks import make_world
from topo_nav.sim.sweep import Sweep, load_once, run_sweep, trial_rng, write_trials_csv
from topo_nav.sim.trials import LandmarkTrialConfig, run_landmark_trials

ROOT = Path(__file__).resolve().parent.parent


def same(a: object, b: object) -> bool:
    """Exact equality through dataclasses, tuples, lists, dicts and numpy arrays."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def landmark_common(world: str = "paper3d", features: int = 4):
    w = make_world(world, np.random.default_rng(0))
    return (w, HomingController(HomingConfig()), LandmarkTrialConfig(features=features))


def test_trial_rng_is_the_seed_sequences_child():
    children = np.random.SeedSequence(7).spawn(5)
    for i, child in enumerate(children):
        want = np.random.default_rng(child).random(4)
        np.testing.assert_array_equal(trial_rng(7, i).random(4), want)
    with pytest.raises(ValueError, match="trial index"):
        trial_rng(7, -1)


def test_serial_sweep_keeps_order_and_sees_each_result_in_order():
    seen = []
    out = run_sweep(
        math.sqrt, [9.0, 16.0, 25.0], progress=False, keep=lambda i, r: seen.append(i) or -r
    )
    assert out == [-3.0, -4.0, -5.0] and seen == [0, 1, 2]
    assert run_sweep(divmod, [7, 9], common=100, progress=False) == [(14, 2), (11, 1)]
    assert load_once(math.factorial, 5) == 120 and load_once(math.factorial, 5) == 120


def test_serial_sweep_gives_todays_trials_and_records():
    """The sweep of the CLI gives run_landmark_trials' numbers and records, unchanged."""
    common = landmark_common("paper2d", 3)
    old: list = []
    want = run_landmark_trials(*common, trials=6, seed=4, observer=old.append)
    new: list = []
    with Sweep(progress=False) as sweep:
        got = sweep_trials("landmark", common, 6, 4, sweep, new.append)
    assert same([o.result for o in got], want)
    assert len(new) == len(old) == 1 + 6 * (50 + 2) and same(new, old)
    first = old[2]  # the world, trial 0's start event, then its first cycle
    assert got[0].start_distance == first.distance_to_goal
    assert got[0].start == first.pose and got[0].home == first.home_pose


def test_workers_1_imports_no_dask():
    probe = (
        "import sys; from topo_nav.cli import main;"
        "rc = main(['sim', 'homing', '--trials', '3', '--no-log', '--json', '--workers', '1']);"
        "print(rc, sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip().splitlines()[-1] == "0 []"


@pytest.fixture(scope="module")
def cluster():
    """One local cluster of two worker processes for the tests that need one."""
    pytest.importorskip("distributed")
    with Sweep(workers=2, progress=False) as sweep:
        yield sweep


def test_a_local_cluster_gives_exactly_the_serial_results(cluster, tmp_path):
    common = landmark_common()
    serial_records: list = []
    with Sweep(progress=False) as serial:
        want = sweep_trials("landmark", common, 24, 11, serial, serial_records.append)
    records: list = []
    got = sweep_trials("landmark", common, 24, 11, cluster, records.append)
    assert same(got, want) and same(records, serial_records)
    assert cluster.describe() == "local Dask cluster, 2 worker processes"
    # Results come back in task order whatever order the workers finish in.
    squares = [float(i * i) for i in range(40)]
    for batch in (1, 7, "auto"):
        assert cluster.run(math.sqrt, squares, batch=batch) == list(map(float, range(40)))
    assert cluster.worker_count() == 2
    with pytest.raises(ValueError, match="batch must be"):
        cluster.run(math.sqrt, squares, batch=0)
    # The per-trial tables are the same file, byte for byte.
    paths = []
    for name, outcomes in (("serial", want), ("dask", got)):
        rows = trial_rows(outcomes, 11, 1.0, {"world": "paper3d"})
        paths.append(write_trials_csv(tmp_path / f"{name}.csv", rows))
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_vision_trials_on_a_cluster_match_serial(cluster):
    from topo_nav.io.calibration import load_camera
    from topo_nav.sim.floorplan import make_world as floor_world
    from topo_nav.sim.vision_homing import (
        VisionTrialConfig,
        default_vision_config,
        homing_robot,
    )

    camera = load_camera("equirect:256x128")
    common = (
        floor_world("room", seed=0),
        camera,
        HomingController(HomingConfig(max_step=0.25)),
        default_vision_config(camera, 2, 300),
        VisionTrialConfig(robot=homing_robot(2), iterations=3),
    )
    with Sweep(progress=False) as serial:
        want = sweep_trials("vision", common, 3, 2, serial)
    got = sweep_trials("vision", common, 3, 2, cluster)
    assert same(got, want) and all(o.result.matches is not None for o in got)


def test_a_task_error_reaches_the_caller(cluster):
    with pytest.raises(ValueError, match="math domain error"):
        cluster.run(math.sqrt, [4.0, -1.0, 9.0])


def test_cli_workers_2_prints_the_serial_summary_and_table(capsys, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)
    outs = []
    for workers in ("1", "2"):
        flags = ["--world", "paper3d", "--trials", "12", "--seed", "5", "--workers", workers]
        csv_path = tmp_path / f"w{workers}.csv"
        argv = ["sim", "homing", "--json", "--no-log", *flags, "--trials-csv", str(csv_path)]
        assert main(argv) == 0
        outs.append((json.loads(capsys.readouterr().out), csv_path.read_text()))
    assert outs[0] == outs[1]
    rows = list(csv.DictReader(outs[0][1].splitlines()))
    assert [int(r["trial"]) for r in rows] == list(range(12))
    assert {r["seed"] for r in rows} == {"5"} and {r["world"] for r in rows} == {"paper3d"}
    rate = np.mean([r["success"] == "1" for r in rows])
    assert rate == pytest.approx(outs[0][0]["success_rate"])
    errors = [float(r["final_error"]) for r in rows]
    assert float(np.median(errors)) == outs[0][0]["final_error"]["median"]


def test_cli_scheduler_runs_on_an_existing_cluster(cluster, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    address = cluster._cluster.scheduler_address
    flags = ["sim", "homing", "--json", "--no-log", "--trials", "10", "--seed", "2"]
    assert main(flags) == 0
    serial = json.loads(capsys.readouterr().out)
    assert main([*flags, "--scheduler", address]) == 0
    assert json.loads(capsys.readouterr().out) == serial


def test_unreachable_scheduler_is_one_line(capsys, monkeypatch, tmp_path):
    pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sweep_module, "CONNECT_TIMEOUT_S", 1.0)
    address = f"tcp://127.0.0.1:{free_port()}"
    assert main(["sim", "homing", "--trials", "2", "--scheduler", address]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"--scheduler {address}" in err and "within 1 s" in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_missing_dask_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(InputError, match=r"--workers > 1 needs .*topo-nav\[sweep\]"):
        run_sweep(math.sqrt, [1.0], workers=2)
    with pytest.raises(InputError, match=r"--scheduler needs .*topo-nav\[sweep\]"):
        run_sweep(math.sqrt, [1.0], scheduler="tcp://127.0.0.1:1")


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--workers", "0"], "--workers must be a whole number >= 1, got 0"),
        (["--workers", "2", "--scheduler", "tcp://h:1"], "give it or --scheduler, not both"),
        (["--scheduler", "h:8786"], "--scheduler must be an address like tcp://HOST:PORT"),
        (["--trials-csv", "."], "--trials-csv . is a directory"),
    ],
)
def test_bad_sweep_flags(capsys, flags, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["sim", "homing", "--trials", "2", *flags]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_trials_csv_cells(tmp_path):
    x = 0.1 + 0.2
    rows = [
        {"trial": 0, "v": x, "none": None, "ok": True, "n": np.int64(3)},
        {"trial": 1, "v": float("nan"), "pose": (1.5, 2.0), "ok": False, "n": 4},
        {"trial": 2, "lateral": {"median": 0.25, "max": None}},
    ]
    path = write_trials_csv(tmp_path / "sub" / "t.csv", rows)
    got = list(csv.DictReader(path.read_text().splitlines()))
    assert list(got[0]) == [
        "trial",
        "v",
        "none",
        "ok",
        "n",
        "pose",
        "lateral.median",
        "lateral.max",
    ]
    assert float(got[0]["v"]) == x and got[0]["none"] == "" and got[0]["ok"] == "1"
    assert got[1]["v"] == "" and got[1]["pose"] == "1.5 2.0" and got[1]["ok"] == "0"
    assert (got[2]["lateral.median"], got[2]["lateral.max"], got[2]["v"]) == ("0.25", "", "")
    assert [p.name for p in path.parent.iterdir()] == ["t.csv"]
