"""Static pictures of a plan, in the spirit of the paper's Figs. 7-8, and its animation (matplotlib's
object interface on the Agg canvas, imported lazily: no pyplot, no global figure state)."""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

import numpy as np

from ..io import OutputSet


def _no_glyph_warnings(fn):
    """A scenario's name in a script the font lacks (CJK, say) draws as boxes; matplotlib warns
    once per glyph on stderr, which would break a quiet run's silence (the picture is still written)."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"Glyph \d+ .*missing from", category=UserWarning)
            return fn(*args, **kwargs)

    return wrapped


def _set_equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 1e-3
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def _draw_surface(ax, ob, color: str, alpha: float, max_faces: int):
    """A mesh or a tube's exact wall as a translucent surface; returns its vertices."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ._surfaces import obstacle_surface

    v, f = obstacle_surface(ob, max_faces)
    ax.add_collection3d(Poly3DCollection(v[f], facecolor=color, edgecolor="none", alpha=alpha))
    return v


def _draw_obstacles(ax, obstacles, t: float, alpha: float = 0.25, max_faces: int = 6000):
    from ..world import Mesh, Points, Sphere, Tube

    pts_all = []
    for ob in obstacles:
        if isinstance(ob, Mesh):
            pts_all.append(_draw_surface(ax, ob, "tab:brown", 0.12, max_faces))
        elif isinstance(ob, Tube):
            pts_all.append(_draw_surface(ax, ob, "tab:blue", 0.08, max_faces))
            r = ob.rings
            ax.scatter(r[:, 0], r[:, 1], r[:, 2], s=4, color="tab:blue", alpha=0.8, depthshade=False)
            c = ob.centerline
            ax.plot(c[:, 0], c[:, 1], c[:, 2], color="tab:blue", lw=0.6, ls=":")
            pts_all.append(r)
        elif isinstance(ob, Sphere):
            u, v = np.mgrid[0 : 2 * np.pi : 20j, 0 : np.pi : 10j]
            ctr = ob.center(t)
            x = ctr[0] + ob.radius * np.cos(u) * np.sin(v)
            y = ctr[1] + ob.radius * np.sin(u) * np.sin(v)
            z = ctr[2] + ob.radius * np.cos(v)
            ax.plot_surface(x, y, z, color="tab:red", alpha=alpha, linewidth=0)
            pts_all.append(ctr[None] + ob.radius * np.eye(3))
        elif isinstance(ob, Points):
            p = ob.points
            if len(p) > 5000:
                p = p[np.linspace(0, len(p) - 1, 5000).astype(int)]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1, color="0.4", alpha=0.5, depthshade=False)
            pts_all.append(p)
    return pts_all


def _legend_proxies(ax, obstacles) -> None:
    """Legend entries for the translucent surfaces (a 3-D collection has none of its own)."""
    from ..world import Mesh, Tube

    if any(isinstance(ob, Mesh) for ob in obstacles):
        ax.plot([], [], color="tab:brown", alpha=0.4, lw=6, label="mesh surface")
    if any(isinstance(ob, Tube) for ob in obstacles):
        ax.plot([], [], color="tab:blue", alpha=0.3, lw=6, label="tube wall (exact)")
        ax.plot([], [], ls="none", marker="o", ms=3, color="tab:blue", label="wall rings (sensed)")


@_no_glyph_warnings
def plot_result(result, scenario, path, snapshots: int = 6, dpi: int = 110) -> Path:
    """Write a PNG: 3-D arm snapshots with obstacles, tip path and targets, and panels of
    tip error, clearance (with the r_s and r_c lines) and joints against their limits."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    arm, c = scenario.arm, scenario.controller
    fig = Figure(figsize=(13, 7.5))
    FigureCanvasAgg(fig)
    # fixed margins: tight_layout measured every text of the figure (a quarter of the drawing time)
    gs = fig.add_gridspec(3, 2, width_ratios=[1.35, 1], left=0.01, right=0.985, bottom=0.07, top=0.93,
                          wspace=0.12, hspace=0.22)  # fmt: skip
    ax = fig.add_subplot(gs[:, 0], projection="3d")
    K = len(result.t)
    idx = np.unique(np.linspace(0, K - 1, snapshots).astype(int))
    cmap = colormaps["viridis"]
    s = np.linspace(0, arm.n_sections, 121)
    pts = [result.tip, np.asarray(scenario.targets)]
    for j, i in enumerate(idx):
        bb = arm.position(result.q[i], s)
        pts.append(bb)
        col = cmap(j / max(1, len(idx) - 1))
        ax.plot(bb[:, 0], bb[:, 1], bb[:, 2], color=col, lw=3, label=f"t = {result.t[i]:.2f} s")
        moving = [ob for ob in scenario.obstacles if getattr(ob, "moving", False)]
        if moving:
            _draw_obstacles(ax, moving, float(result.t[i]), alpha=0.12 + 0.2 * j / len(idx))
    pts += _draw_obstacles(ax, [ob for ob in scenario.obstacles if not getattr(ob, "moving", False)], 0.0)
    tg = np.asarray(scenario.targets)
    ax.plot(result.tip[:, 0], result.tip[:, 1], result.tip[:, 2], color="k", lw=1, label="tip path")
    tracked = getattr(result, "tracked", np.zeros(0, dtype=bool))
    if tracked.any():  # where a global path was followed
        g = np.where(tracked[:, None], result.tip, np.nan)
        ax.plot(g[:, 0], g[:, 1], g[:, 2], color="tab:orange", lw=3, label="global path followed")
    ax.scatter(tg[:, 0], tg[:, 1], tg[:, 2], color="tab:green", s=14, depthshade=False, label="targets")
    _legend_proxies(ax, scenario.obstacles)
    _set_equal_3d(ax, np.concatenate(pts))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ok = "success" if result.success else "FAILED"
    fig.suptitle(f"{result.scenario}: {ok}, {result.reached}/{len(tg)} targets, {result.steps} steps")
    ax.legend(loc="upper left", fontsize=7)

    t = result.t
    err = np.linalg.norm(result.tip - tg[np.minimum(result.target, len(tg) - 1)], axis=1)
    a1 = fig.add_subplot(gs[0, 1])
    a1.plot(t, err, color="k", lw=1)
    if tracked.any():
        a1.fill_between(t, 0, 1, where=tracked, color="tab:orange", alpha=0.2, transform=a1.get_xaxis_transform(),
                        label="global path followed")  # fmt: skip
    a1.axhline(c["tolerance"], color="tab:green", ls="--", lw=0.8, label="d_T")
    a1.set_ylabel("tip error (m)")
    a1.legend(fontsize=7)
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    if np.all(np.isfinite(result.clearance)):
        a2.plot(t, result.clearance, color="tab:blue", lw=1)
    a2.axhline(c["collision_distance"], color="tab:red", ls="--", lw=0.8, label="r_s")
    a2.axhline(c["critical_distance"], color="tab:orange", ls="--", lw=0.8, label="r_c")
    a2.set_ylabel("clearance (m)")
    a2.legend(fontsize=7)
    a3 = fig.add_subplot(gs[2, 1], sharex=a1)
    span = np.where(arm.upper > arm.lower, arm.upper - arm.lower, 1.0)
    norm = (result.q - arm.lower) / span
    for j, name in enumerate(arm.joint_names):
        a3.plot(t, norm[:, j], lw=0.8, label=name)
    a3.set_ylim(-0.05, 1.05)
    a3.set_ylabel("joint / limits")
    a3.set_xlabel("t (s)")
    a3.legend(fontsize=5, ncol=4, loc="upper left")
    path = Path(path)
    with OutputSet() as out:
        fig.savefig(out.file(path), dpi=dpi, format="png")
    return path


def mp4_available() -> bool:
    """Whether .mp4 animations can be written: imageio-ffmpeg, with its own ffmpeg or one on the PATH."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return False
    return True


@_no_glyph_warnings
def animate_result(result, scenario, path, frames: int = 60, fps: int = 15, dpi: int = 80, progress=None) -> Path:
    """Write a GIF (Pillow) or MP4 (imageio-ffmpeg) of the arm moving with the obstacles.

    The static scene (obstacles, targets, legend) is drawn once and kept as a picture; each frame
    restores it and draws only what moves on top, in this order: the moving spheres, the tip path,
    the arm and the time (blitting; a whole redraw of the paper tube's 3-D scene took ~90 ms a
    frame). So the arm is always drawn over the obstacles, even where one passes in front of it
    (mplot3d does not sort lines and surfaces by depth either; the PNG draws the arm under them).
    The 3-D axes are off. The GIF's frames share one palette, made from the last frame (which holds
    the whole tip path) by octree, which keeps the background near white (#fefefe; median cut made it
    #fcfcfc). MP4 frames are cropped to even sizes (H.264 needs
    them). ``progress(frame, n_frames)`` is called after each frame when given."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    mp4 = path.suffix.lower() == ".mp4"
    if mp4 and not mp4_available():
        raise RuntimeError("writing .mp4 needs ffmpeg (pip install imageio-ffmpeg)")
    arm = scenario.arm
    s = np.linspace(0, arm.n_sections, 81)
    K = len(result.t)
    idx = np.unique(np.linspace(0, K - 1, frames).astype(int))
    fig = Figure(figsize=(6, 6), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    tg = np.asarray(scenario.targets)
    bbs = [arm.position(result.q[i], s) for i in idx]
    allpts = np.concatenate(
        [*bbs, tg, *[ob.rings for ob in scenario.obstacles if hasattr(ob, "rings")]]
        + [ob.vertices for ob in scenario.obstacles if getattr(ob, "kind", "") == "mesh"]
    )
    static = [ob for ob in scenario.obstacles if not getattr(ob, "moving", False)]
    moving = [ob for ob in scenario.obstacles if getattr(ob, "moving", False)]
    _draw_obstacles(ax, static, 0.0, max_faces=2500)
    _legend_proxies(ax, scenario.obstacles)
    if any(getattr(ob, "kind", "") in ("mesh", "tube") for ob in scenario.obstacles):
        ax.legend(loc="upper left", fontsize=6)
    ax.scatter(tg[:, 0], tg[:, 1], tg[:, 2], color="tab:green", s=10, depthshade=False)
    (tip_line,) = ax.plot([], [], [], color="k", lw=0.8, animated=True)
    (arm_line,) = ax.plot([], [], [], color="tab:purple", lw=4, animated=True)
    _set_equal_3d(ax, allpts)
    ax.set_axis_off()
    title = fig.text(0.5, 0.95, "", ha="center", va="top", fontsize=12, animated=True)
    canvas.draw()  # the static scene (animated artists are left out), and the projection they use
    background = canvas.copy_from_bbox(fig.bbox)
    w, h = canvas.get_width_height()
    if mp4:  # yuv420p needs even sizes (a dpi of 80.5 makes 483 x 483)
        w, h = w - w % 2, h - h % 2

    def frame(j: int) -> np.ndarray:
        i = idx[j]
        canvas.restore_region(background)
        if moving:
            before = set(ax.collections)
            _draw_obstacles(ax, moving, float(result.t[i]))
            for a in [a for a in ax.collections if a not in before]:
                a.do_3d_projection()
                ax.draw_artist(a)
                a.remove()
        tip_line.set_data_3d(result.tip[: i + 1, 0], result.tip[: i + 1, 1], result.tip[: i + 1, 2])
        b = bbs[j]
        arm_line.set_data_3d(b[:, 0], b[:, 1], b[:, 2])
        title.set_text(f"{result.scenario}  t = {result.t[i]:.2f} s")
        ax.draw_artist(tip_line)
        ax.draw_artist(arm_line)
        fig.draw_artist(title)
        return np.asarray(canvas.buffer_rgba())[:h, :w, :3].copy()

    n = len(idx)
    with OutputSet() as out:
        tmp = out.file(path)
        if mp4:
            import imageio_ffmpeg

            writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=fps, macro_block_size=1)
            writer.send(None)
            try:
                for j in range(n):
                    writer.send(frame(j))
                    if progress is not None:
                        progress(j + 1, n)
            finally:
                writer.close()
        else:
            from PIL import Image

            images = []
            for j in range(n):
                images.append(Image.fromarray(frame(j)))
                if progress is not None:
                    progress(j + 1, n)
            palette = images[-1].quantize(colors=256, method=Image.Quantize.FASTOCTREE)  # (background #fefefe)
            gif = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
            gif[0].save(tmp, format="GIF", save_all=True, append_images=gif[1:], duration=round(1000 / fps), loop=0)
    return path


def plot_gains(path, critical: float = 0.025, sensor_range: float = 0.05, collision: float = 0.005, gain: float = 2.0):
    """Paper Fig. 6: alpha_n (eq. 8) and alpha_o (eq. 9) against the obstacle distance."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..sensing import alpha_n, alpha_o

    d = np.linspace(0.0, 1.3 * sensor_range, 600)
    fig = Figure(figsize=(6, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(d, alpha_n(d, critical, sensor_range), label="alpha_n (eq. 8)")
    ax.plot(d, alpha_o(d, critical, gain), label=f"alpha_o (eq. 9), k2 = {gain}")
    for x, name, col in (
        (collision, "r_s", "tab:red"),
        (critical, "r_c", "tab:orange"),
        (sensor_range, "r_0", "tab:gray"),
    ):
        ax.axvline(x, color=col, ls="--", lw=0.8)
        ax.text(x, ax.get_ylim()[1] * 0.95, f" {name}", color=col)
    ax.set_xlabel("distance to obstacle d (m)")
    ax.set_ylabel("coefficient")
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    with OutputSet() as out:
        fig.savefig(out.file(path), dpi=110, format="png")
    return path
