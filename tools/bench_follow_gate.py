"""The follower's step on real pixels under each direction gate: TUM photographs set
into level views.

The route follower asks the direction estimator for every step and, where the gate
refuses the answer, steps by the homing law on the same matches
(``FollowConfig.on_no_direction="law"``). Which gate it asks therefore decides the
step. Here every level pair of ``tools/bench_real_panoramas.py`` (the real TUM frames
resampled into level panoramas and fisheye images) is one cycle of the follower:
the current view matched with the home view by the follower's perception
(``vision_config_for``, a ground robot's planar verification), then
``RouteFollower``'s own step, once with the camera's gate (``gate_for``, the follower's
since 2026-12-23) and once with the pinhole's (a second solver within 60 deg; the
follower's for every camera before). Error = the angle between the step and the true
horizontal direction home (motion capture).

With ``--tilt``, section ``follow_gate-tilt``: the same cycles with each view's
bearings turned by a seeded pitch and roll of up to 0, 1, 2 and 4 deg (a tripod
levelled by eye, a robot on an uneven floor), the camera's gate only. There the level
check of verification (``VisionConfig.level_check``) finds some matches ``unlevel``;
the rows compare the step ``planar-2pt-refined`` gives them (its own path, since
2026-12-23) with the one before, the linear eight-point fit (``"epipolar"``).

    .venv/bin/python tools/bench_follow_gate.py          # writes BENCHMARKS.md
    .venv/bin/python tools/bench_follow_gate.py --tilt   # section follow_gate-tilt
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses
import sys
from pathlib import Path

import cv2
import networkx as nx
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from _tum_panoramas import TumPanoramas, load  # noqa: E402
from bench_real_pairs import DEFAULT_DATA  # noqa: E402
from bench_real_panoramas import views_of  # noqa: E402

from tools.kit import Benchmark, table  # noqa: E402
from topo_nav.core.rotations import rotation_from_rpy  # noqa: E402
from topo_nav.core.snapshot import Snapshot  # noqa: E402
from topo_nav.navigation.follow import FollowConfig, RouteFollower  # noqa: E402
from topo_nav.navigation.perception import VisionPerception  # noqa: E402
from topo_nav.vision.camera import Equirectangular, fisheye150  # noqa: E402
from topo_nav.vision.confidence import GATES, ConfidenceGate  # noqa: E402
from topo_nav.vision.direction import best_method_for, gate_for  # noqa: E402
from topo_nav.vision.matching import match_snapshots, vision_config_for  # noqa: E402

cv2.setNumThreads(1)
WRONG = 45.0


class _OneNode:
    """The follower's map: the home view as its one node."""

    def __init__(self, home: Snapshot) -> None:
        self.graph = nx.Graph()
        self.graph.add_node("home", snapshot=home)

    def snapshot(self, node: str) -> Snapshot:
        return self.graph.nodes[node]["snapshot"]


class _Ground:
    """A ground robot, as far as a step needs one."""

    dim = 2


def _angle(step: np.ndarray, truth: np.ndarray) -> float:
    a = np.r_[step[:2], 0.0] / np.linalg.norm(step[:2])
    b = np.r_[truth[:2], 0.0] / np.linalg.norm(truth[:2])
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def steps(pano: TumPanoramas) -> dict[str, list[tuple[float, bool]]]:
    """Per gate (``"law"``: the homing law alone, ``"camera"``, ``"pinhole"``), every pair
    of ``pano``'s step error (deg) and whether the step was the law's (a refusal)."""
    camera = pano.camera
    vision = vision_config_for(camera)
    views = views_of(pano, vision)
    perception = VisionPerception(camera, vision)
    config = FollowConfig(direction=best_method_for(camera, planar=True))
    gates: dict[str, ConfidenceGate | None] = {
        "law": None,
        "camera": gate_for(camera),
        "pinhole": GATES["pinhole"],
    }
    out: dict[str, list[tuple[float, bool]]] = {k: [] for k in gates}
    for i, j in pano.pairs:
        match = match_snapshots(views[i], views[j], np.random.default_rng([i, j]), vision)
        law_follower, follower = (
            RouteFollower(_OneNode(views[j]), _Ground(), perception, lambda _: None, c)
            for c in (FollowConfig(direction="bisector"), config)
        )
        law = law_follower._homing(match, np.random.default_rng([i, j, 1]))
        for name, gate in gates.items():
            if gate is None:
                hs = law
            else:
                # the camera's gate by default (RouteFollower)
                follower.direction = dataclasses.replace(follower.direction, gate=gate)
                hs = follower._homing(match, np.random.default_rng([i, j, 1]))
            if hs is None or not np.any(hs.step):
                continue  # too few matches, or arrived: no step either way
            took_law = law is not None and np.allclose(hs.step, law.step)
            out[name].append((_angle(hs.step, pano.truth(i, j)), took_law))
    return out


TILTS_DEG = (0.0, 1.0, 2.0, 4.0)


def _tilted(view: Snapshot, turn: np.ndarray) -> Snapshot:
    """``view`` from a camera turned by ``turn`` (body frame): its bearings ``turn^T b``."""
    return Snapshot(view.keypoints_px, view.bearings @ turn, view.descriptors)


def tilted_steps(pano: TumPanoramas, tilt_deg: float) -> dict[str, list[tuple[float, bool]]]:
    """Every pair of ``pano`` with each view pitched and rolled by up to ``tilt_deg``
    (seeded per pair), one follower cycle under the camera's gate: per way of answering
    (``"shipped"``; ``"before"``: an unlevel match answered by ``"epipolar"``), the step
    error (deg, against the horizontal truth in the tilted camera's frame) and whether
    the match was unlevel."""
    camera = pano.camera
    vision = vision_config_for(camera)
    views = views_of(pano, vision)
    perception = VisionPerception(camera, vision)
    out: dict[str, list[tuple[float, bool]]] = {"shipped": [], "before": []}
    for i, j in pano.pairs:
        a = np.radians(np.random.default_rng([3, i, j]).uniform(-tilt_deg, tilt_deg, 4))
        tc, th = rotation_from_rpy(a[0], a[1], 0.0), rotation_from_rpy(a[2], a[3], 0.0)
        cur, home = _tilted(views[i], tc), _tilted(views[j], th)
        match = match_snapshots(cur, home, np.random.default_rng([i, j]), vision)
        shipped, before = (
            RouteFollower(_OneNode(home), _Ground(), perception, lambda _: None,
                          FollowConfig(direction=d))
            for d in (best_method_for(camera, planar=True), "epipolar")
        )  # fmt: skip
        truth = tc.T @ pano.truth(i, j)
        for name, follower in (("shipped", shipped), ("before", shipped if not match.unlevel
                                                          else before)):  # fmt: skip
            hs = follower._homing(match, np.random.default_rng([i, j, 1]))
            if hs is None or not np.any(hs.step):
                continue
            out[name].append((_angle(hs.step, truth), match.unlevel))
    return out


def tilt_section(args) -> str:
    rows = []
    for cam, label in CAMERAS:
        turn = 180.0 if isinstance(cam, Equirectangular) else 30.0
        pano = load(args.data, cam, args.seed, turn_deg=turn)
        for tilt in TILTS_DEG:
            got = tilted_steps(pano, tilt)
            for name, way in (("shipped", "**its own path** (shipped)"),
                              ("before", "the eight-point fit (`epipolar`, before)")):  # fmt: skip
                e = np.array([x for x, _ in got[name]])
                u = np.array([x for x, unlevel in got[name] if unlevel])
                rows.append([
                    label, f"{tilt:g}", way, str(len(e)), str(len(u)),
                    f"{e.mean():.1f}", f"{np.median(e):.2f}", str(int((e > WRONG).sum())),
                    f"{u.mean():.1f}" if len(u) else "-", str(int((u > WRONG).sum())),
                ])  # fmt: skip
            print(f"{label} tilt {tilt:g} done", file=sys.stderr)
    header = [
        "camera", "tilt up to (deg)", "an unlevel match's step", "steps", "unlevel",
        "error mean (deg)", "median", f"> {WRONG:.0f} deg", "unlevel: mean",
        f"unlevel: > {WRONG:.0f} deg",
    ]  # fmt: skip
    return "\n".join([
        "## The follower's step on tilted real pixels: an unlevel match (issue 19)",
        "",
        f"The views of section `follow_gate` (seed {args.seed}), each one's bearings turned "
        "by a pitch and a roll drawn in [-T, T] (seeded per pair), as a camera tilted on its "
        "mount would see them; one follower cycle a pair with the camera's gate. Where the "
        "planar model keeps under half the matches and the general model twice as many, "
        "the match is `unlevel` (`VisionConfig.level_check`). `planar-2pt-refined` then "
        "solves it as any other (since 2026-12-23); before, it handed it to the linear "
        "eight-point fit (`epipolar`). Error = the angle between the step and the true "
        "direction home in the tilted camera's horizontal plane.",
        "",
        table(header, rows),
    ])  # fmt: skip


CAMERAS = (
    (Equirectangular(2048, 1024), "equirect 2048 x 1024"),
    (Equirectangular(1024, 512), "equirect 1024 x 512"),
    (fisheye150(640, 480), "fisheye150 640 x 480"),
)


def rows_of(label: str, got: dict[str, list[tuple[float, bool]]]) -> list[list[str]]:
    names = {
        "law": "the homing law alone (`--direction bisector`)",
        "camera": "**the camera's gate** (`gate_for`, shipped)",
        "pinhole": "the pinhole's gate (a second solver within 60 deg; before)",
    }
    rows = []
    for key, name in names.items():
        e = np.array([x for x, _ in got[key]])
        law_steps = "-" if key == "law" else str(sum(took for _, took in got[key]))
        rows.append(
            [
                label,
                name,
                str(len(e)),
                f"{e.mean():.1f}",
                f"{np.median(e):.2f}",
                str(int((e > WRONG).sum())),
                law_steps,
            ]
        )
    return rows


def section(args) -> str:
    rows = []
    for cam, label in CAMERAS:
        turn = 180.0 if isinstance(cam, Equirectangular) else 30.0
        rows += rows_of(label, steps(load(args.data, cam, args.seed, turn_deg=turn)))
    header = [
        "camera",
        "the follower's step",
        "steps",
        "error mean (deg)",
        "median",
        f"> {WRONG:.0f} deg",
        "steps by the law (a refusal)",
    ]
    return "\n".join(
        [
            "## The follower's step on real pixels under each direction gate (issue 19)",
            "",
            f"The real TUM frames (`{args.data.name}`) set into level views as in "
            "`tools/bench_real_panoramas.py` (seed "
            f"{args.seed}); every level pair under 1 m is one follower cycle: the follower's "
            "perception (`vision_config_for`), then `RouteFollower`'s step with the camera's "
            "default direction (`best_method_for`), a refused answer stepping by the homing "
            "law on the same matches (`on_no_direction='law'`). Error = the angle between the "
            "step and the true horizontal direction home. A pair the law calls arrived, or "
            "with too few matches, takes no step under any gate and is left out. The "
            "photograph fills 62 x 48 deg of each view: the law's bisectors all point at one "
            "desk, so it senses a move across them hardly at all.",
            "",
            table(header, rows),
        ]
    )


def main(argv: list[str] | None = None) -> int:
    bench = Benchmark(__doc__, __file__)
    ap = bench.parser
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="TUM sequence directory")
    ap.add_argument("--seed", type=int, default=0, help="the views' random headings")
    ap.add_argument("--tilt", action="store_true", help="tilted views (section follow_gate-tilt)")
    args = bench.parse(argv)
    if args.tilt:
        bench.publish(tilt_section(args), part="tilt")
    else:
        bench.publish(section(args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
