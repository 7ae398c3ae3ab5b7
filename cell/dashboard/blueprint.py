"""The default layout of the viewer: the cell in 3D, large; plots, status and task log beside it."""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from cell.dashboard import scene, series
from cell.dashboard.app import LOG, STATUS, TIMELINE
from cell.dashboard.layout import CellLayout

EYE_BACK_M, EYE_ASIDE_M, EYE_UP_M = 2.2, 2.0, 1.3
"""The camera, from the work zone: back towards the tracker, to the side, up."""


def work_zone(layout: CellLayout) -> np.ndarray:
    """Where the work happens: the mean of the module and drill-frame captos, else the
    point between the tracker and the robot base."""
    places = [m.T_world_capto.position for m in layout.modules if m.T_world_capto is not None]
    if layout.T_world_frame_capto is not None:
        places.append(layout.T_world_frame_capto.position)
    if places:
        return np.mean(places, axis=0)
    base = layout.T_world_base.position if layout.T_world_base is not None else np.zeros(3)
    return 0.8 * base


def _eye(layout: CellLayout) -> rrb.EyeControls3D:
    zone = work_zone(layout)
    back = np.array([-zone[0], -zone[1], 0.0])  # horizontally towards the tracker (origin)
    back = back / np.linalg.norm(back) if np.linalg.norm(back) > 1e-6 else np.array([-1, 0, 0])
    aside = np.cross([0.0, 0.0, 1.0], back)
    eye = zone + EYE_BACK_M * back + EYE_ASIDE_M * aside + [0.0, 0.0, EYE_UP_M]
    return rrb.EyeControls3D(position=eye, look_target=zone, eye_up=[0.0, 0.0, 1.0])


def default_blueprint(layout: CellLayout) -> rrb.Blueprint:
    """3D view of /world on the left (3/5 of the width); on the right the run status, the
    current task's ε_p and ε_r per iteration in decades of their tolerances, the plots
    against time in tabs and the task log."""
    floor_z = layout.T_world_base.position[2] if layout.T_world_base is not None else 0.0
    view3d = rrb.Spatial3DView(
        name="cell (world = tracker frame)",
        origin=scene.WORLD,
        eye_controls=_eye(layout),
        line_grid=rrb.LineGrid3D(
            visible=True,
            spacing=0.5,
            plane=rr.components.Plane3D(normal=[0.0, 0.0, 1.0], distance=-floor_z),
        ),
    )
    per_axis = rrb.Tabs(
        rrb.TimeSeriesView(name="ε_p (µm) and a_p against time", origin=series.EPS_P),
        rrb.TimeSeriesView(name="ε_r (µrad) and a_r against time", origin=series.EPS_R),
        rrb.TimeSeriesView(name="deviation L − B (µm)", origin=series.DEVIATION),
        rrb.TimeSeriesView(name="correction S − R (µm)", origin=series.CORRECTION),
        rrb.TimeSeriesView(name="drilling deviation (µm)", origin=series.DRILLING),
        rrb.TimeSeriesView(name="deviation L − B (µrad)", origin=series.DEVIATION_ROTATION),
        rrb.TimeSeriesView(name="correction S − R (µrad)", origin=series.CORRECTION_ROTATION),
        rrb.TimeSeriesView(name="drilling deviation (µrad)", origin=series.DRILLING_ROTATION),
        rrb.TimeSeriesView(
            name=f"path error per correction pass (mm), timeline {series.PATH_TIMELINE}",
            origin=series.PATH,
        ),
        rrb.TimeSeriesView(name="real-time path error (µm)", origin=series.PATH_ERROR),
        rrb.TimeSeriesView(name="real-time correction (µm)", origin=series.PATH_CORRECTION),
        rrb.TimeSeriesView(name="speed override (%)", origin=series.OVERRIDE),
        rrb.Spatial2DView(name="ballbar, sim truth (mm, deviation ×500)", origin=series.BALLBAR),
        name="per axis",
    )
    side = rrb.Vertical(
        rrb.TextDocumentView(name="run", origin=STATUS),
        rrb.Horizontal(
            rrb.BarChartView(
                name="ε_p / a_p per iteration (log₁₀: 0 is a_p)", origin=series.CONVERGENCE_P
            ),
            rrb.BarChartView(
                name="ε_r / a_r per iteration (log₁₀: 0 is a_r)", origin=series.CONVERGENCE_R
            ),
        ),
        per_axis,
        rrb.TextLogView(name="task log", origin=LOG),
        row_shares=[3, 3, 2, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(view3d, side, column_shares=[3, 2]),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed", play_state="following"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
