"""The demo's job: teach ``apartment`` (or reuse its map), follow a route across it in
simulation with a run log, and replay the log into an ``.rrd`` (``topo-nav demo``)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .world_maps import ensure_world_map, nearest_node


def teach_and_repeat(
    map_dir: str | Path = "maps/apartment",
    log_path: str | Path | None = None,
    *,
    start_xy: Sequence[float] = (2.5, 6.25),
    goal_xy: Sequence[float] = (9.0, 1.5),
    close_doors: Sequence[str] = (),
    seed: int = 0,
    force: bool = False,
    rrd: bool = False,
    rrd_path: str | Path | None = None,
    show_progress: bool = True,
    argv: Sequence[str] = (),
) -> dict[str, Any]:
    """The demo: teach ``apartment`` (or reuse the map), follow a route across it, log it.

    The route runs from the node nearest ``start_xy`` (living room) to the node nearest
    ``goal_xy`` (guest room) across the corridor. The map is :func:`ensure_world_map`'s
    (``force`` rebuilds it). The run is logged to ``log_path`` (default a fresh
    ``runs/<UTC time>-demo.mcap``, never another run's); with ``rrd_path``, or with
    ``rrd`` beside the log (``.rrd``), it is also replayed into an ``.rrd`` for rerun.
    Returns a summary (JSON-able): the map, the route, success, goal error, the log and
    replay paths.
    """
    from ..runlog import RunLog, default_log_path
    from .teach_repeat import follow_in_sim

    t0 = time.monotonic()
    m, built = ensure_world_map(
        map_dir, "apartment", force=force, seed=seed, show_progress=show_progress
    )
    t_map = time.monotonic() - t0
    start = nearest_node(m, start_xy)
    goal = nearest_node(m, goal_xy)
    log = Path(log_path) if log_path is not None else default_log_path("demo")
    config = {
        "map": str(map_dir),
        "world": "apartment",
        "start": start,
        "goal": goal,
        "close_doors": list(close_doors),
        "map_built": built,
    }
    from ..runlog import LogSetup
    from .robot import default_config

    with RunLog(
        log,
        command="demo",
        argv=list(argv),
        config=config,
        seed=seed,
        unique=log_path is None,
        setup=LogSetup.for_sim(default_config(2), m.camera),
    ) as observer:
        outcome = follow_in_sim(
            m,
            "apartment",
            goal,
            start=start,
            close_doors=close_doors,
            seed=seed,
            observer=observer,
        )
        written = Path(getattr(observer, "path", log))
    t_follow = time.monotonic() - t0 - t_map
    summary: dict[str, Any] = {
        "map": str(map_dir),
        "map_built": built,
        "nodes": len(m),
        "edges": m.graph.number_of_edges(),
        "loop_closures": len(m.loop_closures()),
        "start": start,
        "goal": goal,
        **outcome.to_json(),
        "log": str(written),
        "seconds": {"map": round(t_map, 1), "follow": round(t_follow, 1)},
    }
    if rrd or rrd_path is not None:
        summary["rrd"] = _replayed(written, rrd_path, log_path is None, force)
    return summary


def _replayed(log: Path, rrd_path: str | Path | None, fresh_log: bool, force: bool) -> str | None:
    """The ``.rrd`` of the run ``log``: ``rrd_path``, or the log's path with ``.rrd``.
    Beside a fresh default log that name was not known before the run: where a file is
    there already, it is left as it is, with a warning, and no replay is written (None)."""
    import logging

    from ..errors import InputError
    from ..files.atomic import check_output
    from ..runlog.replay import RRD
    from ..runlog.rrd_file import save_rrd

    rrd_file = Path(rrd_path) if rrd_path is not None else log.with_suffix(".rrd")
    if rrd_path is None and fresh_log:
        try:
            check_output(
                rrd_file, "the replay beside the log", RRD, force=force, force_hint="left as it is"
            )
        except InputError as exc:
            logging.getLogger("topo_nav").warning("%s; not replayed (topo-nav replay %s)", exc, log)
            return None
    save_rrd(log, rrd_file)
    return str(rrd_file)
