"""The app's interactive figures (plotly): the occupancy with the three planned stages, and the speed profile."""

from __future__ import annotations

from typing import Any

import numpy as np

STAGE_COLORS = {"approach": "#1f77b4", "manipulate": "#ff7f0e", "return": "#2ca02c"}
POINT_COLORS = {"start": "#d62728", "grasp": "#9467bd", "place": "#17becf"}


def plan_figure(payload: dict[str, Any]) -> Any:
    """3D view (rotate / zoom) of md3d.viz.report.scene_payload: occupied voxels, the object, the A* (dashed)
    and optimised (solid) path of each stage, the per-frame gripper and object tracks, the key points; in
    the table's frame (md3d.viz.table: height above the table up, origin on the table under the object)."""
    import plotly.graph_objects as go

    from md3d.viz.table import AXIS_LABELS, TableFrame

    fig = go.Figure()
    table = TableFrame.from_plane(payload.get("up", [0.0, -1.0, 0.0]), anchor=payload.get("table_origin"))

    def points(key: str) -> np.ndarray:
        return table.to_table(np.asarray(payload.get(key, []), dtype=float).reshape(-1, 3))

    voxels = points("voxels")
    if len(voxels):  # coloured by height above the table, as in report.html
        height = voxels[:, 2]
        fig.add_trace(go.Scatter3d(x=voxels[:, 0], y=voxels[:, 1], z=voxels[:, 2], mode="markers", name="occupied",
                                   marker={"size": 1.6, "color": height, "colorscale": "Earth", "opacity": 0.3}))
    obj = points("object_voxels")
    if len(obj):
        fig.add_trace(go.Scatter3d(x=obj[:, 0], y=obj[:, 1], z=obj[:, 2], mode="markers", name="object",
                                   marker={"size": 2.5, "color": "#3060ff", "opacity": 0.5}))
    for name, pts in payload.get("paths", {}).items():
        p = table.to_table(np.asarray(pts, dtype=float).reshape(-1, 3))
        kind, _, stage = name.partition(" ")
        if name in ("gripper", "object"):
            style = {"color": "#d62728" if name == "gripper" else "#3060ff", "width": 3}
            fig.add_trace(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines+markers", name=f"{name} track",
                                       line=style, marker={"size": 2}))
        else:
            dash = "dash" if kind == "initial" else "solid"
            label = "A*" if kind == "initial" else "optimised"
            fig.add_trace(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="lines", name=f"{stage} ({label})",
                                       line={"color": STAGE_COLORS.get(stage, "#000"), "width": 6, "dash": dash}))
    for name, xyz in payload.get("points", {}).items():
        xyz = table.to_table(np.asarray(xyz, dtype=float))
        fig.add_trace(go.Scatter3d(x=[xyz[0]], y=[xyz[1]], z=[xyz[2]], mode="markers+text", text=[name],
                                   name=name, marker={"size": 6, "color": POINT_COLORS.get(name, "#000")}))
    camera = table.to_table(np.zeros(3))  # the eye where the camera is, raised a little
    eye = camera / (np.linalg.norm(camera) or 1.0) + np.array([0.0, 0.0, 0.3])
    eye = 1.7 * eye / np.linalg.norm(eye)
    fig.update_layout(
        height=480, margin={"l": 0, "r": 0, "t": 30, "b": 0}, legend={"font": {"size": 10}},
        title="occupancy and the planned stages (drag to rotate, scroll to zoom)",
        scene={"aspectmode": "data", "xaxis_title": AXIS_LABELS[0], "yaxis_title": AXIS_LABELS[1],
               "zaxis_title": AXIS_LABELS[2],
               "camera": {"up": {"x": 0.0, "y": 0.0, "z": 1.0}, "eye": dict(zip("xyz", map(float, eye), strict=True))}},
    )
    return fig


def speed_figure(motion: Any) -> Any:
    """Gripper speed per frame (the velocity profile after time reallocation), the three stages shaded."""
    import plotly.graph_objects as go

    from md3d.pipeline.outputs import speeds

    per_frame = speeds(motion.gripper_xyz)
    fig = go.Figure()
    stage = np.asarray(motion.stage)
    for k, name in enumerate(STAGE_COLORS):
        sel = np.flatnonzero(stage == k)
        if len(sel):
            fig.add_vrect(x0=sel[0] - 0.5, x1=sel[-1] + 0.5, fillcolor=STAGE_COLORS[name], opacity=0.12,
                          line_width=0, annotation_text=name, annotation_position="top left")
    fig.add_trace(go.Scatter(x=np.arange(len(per_frame)), y=per_frame, name="gripper speed", mode="lines+markers",
                             line={"color": "#d62728"}))
    fig.update_layout(height=260, margin={"l": 40, "r": 10, "t": 30, "b": 30},
                      title="gripper speed per frame (scene units / frame)", xaxis_title="frame", showlegend=False)
    return fig
