"""The replay's layout: a rerun blueprint built from what a run log holds.

The world (3D, seen from above for ground robots) on the left; on the right the run's
command line and legend, the camera with its keypoints (and the map graph when nodes
have no known pose), the time series and the event log. Imports rerun when called.
"""

from __future__ import annotations

import inspect
from typing import Any

from .rundata import RunData


def blueprint(run: RunData, seek: tuple[str, float | int] | None = None) -> Any:
    """The layout: the world beside the camera, plots and the event log."""
    import rerun.blueprint as rrb

    lo, hi = run.bounds()
    centre = (lo + hi) / 2
    s = run.scale
    if run.dim == 2 or (hi[2] - lo[2]) < 0.3 * s:
        eye = rrb.EyeControls3D(
            position=[centre[0], centre[1] - 0.6 * s, lo[2] + 1.35 * s],
            look_target=[centre[0], centre[1] - 0.02 * s, lo[2]],
            eye_up=[0.0, 0.0, 1.0],
        )
    else:
        eye = rrb.EyeControls3D(
            position=[centre[0] - 1.1 * s, centre[1] - 1.3 * s, centre[2] + 1.0 * s],
            look_target=list(centre),
            eye_up=[0.0, 0.0, 1.0],
        )
    title = f"World: {run.world_name}" if run.world_name else "World"
    title += " (m) · driven path: thick blue · map edges: thin lilac"
    world = rrb.Spatial3DView(name=title, origin="world", eye_controls=eye, line_grid=False)
    side: list[Any] = []
    if run.has_images:
        side.append(rrb.Spatial2DView(name="Camera: keypoints, matched (green)", origin="camera"))
    if run.unposed_map:  # nodes without a known pose: show the graph on its own
        graph = rrb.GraphView(name="Map graph", origin="map_graph")
        side = [rrb.Tabs(*side, graph)] if side else [graph]
    plots: list[Any] = []
    if run.has_homing or run.has_keyframes:
        plots.append(
            rrb.TimeSeriesView(
                name="RMS error (deg)",
                origin="plots/rms_error_deg",
                plot_legend=rrb.PlotLegend(visible=False),
            )
        )
    if run.has_images or run.has_keyframes:
        plots.append(
            rrb.TimeSeriesView(
                name="Matches, inliers (count)",
                contents=["plots/matches", "plots/inliers"],
                plot_legend=rrb.PlotLegend(corner="LeftTop"),
            )
        )
    if run.has_homing:
        plots.append(
            rrb.TimeSeriesView(
                name="Distance to goal (m, ground truth)",
                origin="plots/distance_to_goal",
                plot_legend=rrb.PlotLegend(visible=False),
            )
        )
    import rerun.blueprint.encodings as rbe
    import rerun.encodings as rre

    events = rrb.TextLogView(
        name="Events",
        origin="events",
        columns=rrb.TextLogColumns(
            text_log_columns=[
                rbe.TextLogColumn(rbe.TextLogColumnKind.LogLevel),
                rbe.TextLogColumn(rbe.TextLogColumnKind.Body),
            ]
        ),
    )
    info = rrb.TextDocumentView(name="Run", origin="run")
    if side:
        shares = [2.6, 5, 3, 2]
        right = rrb.Vertical(info, side[0], rrb.Horizontal(*plots), events, row_shares=shares)
    else:
        right = rrb.Vertical(info, *plots, events, row_shares=[2] + [2] * len(plots) + [2])
    timeline = "cycle" if run.has_homing else ("frame" if run.has_keyframes else "time")
    panel: dict[str, Any] = {"timeline": timeline, "state": "collapsed", "play_state": "following"}
    if seek is not None:
        panel = {"timeline": seek[0], "state": "collapsed", "play_state": "playing"}
        start = seek[1]
        panel["time_selection"] = rre.AbsoluteTimeRange(
            min=_time_int(seek[0], start), max=_time_int(seek[0], _seek_end(run, seek))
        )
        panel["loop_mode"] = "selection"
    return rrb.Blueprint(
        rrb.Horizontal(world, right, column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(**_accepted(rrb.TimePanel, panel)),
    )


def _accepted(cls: Any, kwargs: dict[str, Any]) -> dict[str, Any]:
    """``kwargs`` less what this rerun's ``cls`` does not take (``TimePanel`` lost
    ``play_state`` in rerun 0.46: the viewer then opens at its own default)."""
    accepted = inspect.signature(cls.__init__).parameters
    return {k: v for k, v in kwargs.items() if k in accepted}


def _time_int(timeline: str, value: float | int) -> int:
    """A time on ``timeline`` as rerun stores it: a sequence number or nanoseconds."""
    return int(value) if timeline in ("cycle", "frame") else round(float(value) * 1e9)


def _seek_end(run: RunData, seek: tuple[str, float | int]) -> float | int:
    return max(run.cycles - 1, int(seek[1])) if seek[0] == "cycle" else max(run.t_end, seek[1])
