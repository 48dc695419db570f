"""A self-contained interactive 3-D viewer of a plan (plotly, its script embedded: no network)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _sphere_mesh(center, radius, n=14):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    x = center[0] + radius * np.cos(u) * np.sin(v)
    y = center[1] + radius * np.sin(u) * np.sin(v)
    z = center[2] + radius * np.cos(v)
    return x, y, z


def _sphere_trace(ob, t: float):
    import plotly.graph_objects as go

    x, y, z = _sphere_mesh(ob.center(t), ob.radius)
    red = [[0, "firebrick"], [1, "firebrick"]]
    return go.Surface(x=x, y=y, z=z, showscale=False, opacity=0.5, colorscale=red, name="sphere")


def _surface_trace(ob, color: str, name: str):
    """A mesh (decimated for display above 20 000 faces) or a tube's exact wall, translucent."""
    import plotly.graph_objects as go

    from ._surfaces import obstacle_surface

    v, f = obstacle_surface(ob)
    return go.Mesh3d(
        x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
        color=color, opacity=0.25, name=name, showlegend=True, flatshading=True, hoverinfo="skip",
    )  # fmt: skip


def html_figure(result, scenario, frames: int = 80):
    """The plotly figure: static obstacles and targets, and per frame the arm, the tip path so far
    and the moving spheres; play/pause buttons and a time slider."""
    import plotly.graph_objects as go

    from ..world import Mesh, Points, Sphere, Tube

    arm = scenario.arm
    s = np.linspace(0, arm.n_sections, 91)
    K = len(result.t)
    idx = np.unique(np.linspace(0, K - 1, min(frames, K)).astype(int))
    tg = np.asarray(scenario.targets)
    static = []
    for ob in scenario.obstacles:
        if isinstance(ob, Mesh):
            static.append(_surface_trace(ob, "sienna", "mesh surface"))
        if isinstance(ob, Tube):
            static.append(_surface_trace(ob, "royalblue", "tube wall (exact)"))
            r = ob.rings
            static.append(
                go.Scatter3d(
                    x=r[:, 0],
                    y=r[:, 1],
                    z=r[:, 2],
                    mode="markers",
                    marker=dict(size=2, color="royalblue"),
                    name="wall rings",
                )
            )
        elif isinstance(ob, Points):
            p = (
                ob.points
                if len(ob.points) <= 20000
                else ob.points[np.linspace(0, len(ob.points) - 1, 20000).astype(int)]
            )
            static.append(
                go.Scatter3d(
                    x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="markers", marker=dict(size=1, color="gray"), name="points"
                )
            )
        elif isinstance(ob, Sphere) and not ob.moving:
            static.append(_sphere_trace(ob, 0.0))
    static.append(
        go.Scatter3d(
            x=tg[:, 0], y=tg[:, 1], z=tg[:, 2], mode="markers", marker=dict(size=3, color="green"), name="targets"
        )
    )
    tracked = getattr(result, "tracked", np.zeros(0, dtype=bool))
    if tracked.any():  # where a global path was followed: the tip there, NaN-separated stretches
        g = np.where(tracked[:, None], result.tip, np.nan)
        static.append(
            go.Scatter3d(
                x=g[:, 0], y=g[:, 1], z=g[:, 2], mode="lines", line=dict(width=6, color="orange"),
                name="global path followed", connectgaps=False,
            )
        )  # fmt: skip
    moving = [ob for ob in scenario.obstacles if isinstance(ob, Sphere) and ob.moving]

    def dynamic(i):
        bb = arm.position(result.q[i], s)
        traces = [
            go.Scatter3d(
                x=bb[:, 0], y=bb[:, 1], z=bb[:, 2], mode="lines", line=dict(width=8, color="purple"), name="arm"
            ),
            go.Scatter3d(
                x=result.tip[: i + 1, 0],
                y=result.tip[: i + 1, 1],
                z=result.tip[: i + 1, 2],
                mode="lines",
                line=dict(width=2, color="black"),
                name="tip path",
            ),
        ]
        for ob in moving:
            traces.append(_sphere_trace(ob, float(result.t[i])))
        return traces

    n_static = len(static)
    first = dynamic(idx[0])
    fig = go.Figure(data=static + first)
    dyn_ids = list(range(n_static, n_static + len(first)))
    fig.frames = [go.Frame(data=dynamic(i), traces=dyn_ids, name=f"{result.t[i]:.2f}") for i in idx]
    pts = [tg, result.tip] + [arm.position(result.q[i], s) for i in idx[:: max(1, len(idx) // 10)]]
    pts += [ob.rings for ob in scenario.obstacles if isinstance(ob, Tube)]
    pts += [ob.vertices for ob in scenario.obstacles if isinstance(ob, Mesh)]
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 0.01
    axes = {k: dict(range=[c[j] - r, c[j] + r], title=f"{k[0]} (m)") for j, k in enumerate(("xaxis", "yaxis", "zaxis"))}
    status = "success" if result.success else "FAILED"
    fig.update_layout(
        title=f"{result.scenario}: {status}, {result.reached}/{len(tg)} targets, min clearance {result.min_clearance * 1000:.1f} mm",
        scene=dict(**axes, aspectmode="cube"),
        updatemenus=[
            dict(
                type="buttons",
                showactive=False,
                direction="left",
                x=0.0,
                y=0.0,
                xanchor="left",
                yanchor="top",
                buttons=[
                    dict(
                        label="Play",
                        method="animate",
                        args=[None, dict(frame=dict(duration=60, redraw=True), fromcurrent=True)],
                    ),
                    dict(
                        label="Pause",
                        method="animate",
                        args=[[None], dict(frame=dict(duration=0, redraw=False), mode="immediate")],
                    ),
                ],
            )
        ],
        sliders=[
            dict(
                x=0.2,
                len=0.8,
                currentvalue=dict(prefix="t = ", suffix=" s"),
                steps=[
                    dict(
                        method="animate",
                        label=f.name,
                        args=[[f.name], dict(mode="immediate", frame=dict(duration=0, redraw=True))],
                    )
                    for f in fig.frames
                ],
            )
        ],
    )
    return fig


def write_html(result, scenario, path, frames: int = 80) -> Path:
    """Write the viewer as one HTML file with plotly's script embedded."""
    fig = html_figure(result, scenario, frames)
    from ..io import OutputSet

    path = Path(path)
    with OutputSet() as out:
        fig.write_html(out.file(path), include_plotlyjs=True, full_html=True, auto_play=False)
    return path
