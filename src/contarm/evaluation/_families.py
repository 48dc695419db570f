"""Randomised scene families: seeded generators of scenario dicts, each checked feasible.

Every generator maps ``seed -> scenario dict`` deterministically (``numpy.random.default_rng``).
A scene is *feasible* when the arm, with no obstacles, tracks all its targets from its start
pose (:func:`feasible`), and that start pose is at least 2 r_c from every obstacle
(:func:`start_clear`); generators draw again (from the same seed's stream) until a feasible
scene comes, at most ``MAX_TRIES`` times.

Families
--------
tube
    A straight run (0-0.08 m) and a bend (radius 0.15-0.3 m, angle 45-90 deg, toward a random
    azimuth), inner radius 0.05-0.08 m, the entrance within 1 cm of the resting tip and tilted up
    to 0.15 rad; 20 targets along the centerline; wall rings every 0.03927 m, 8 points.
spheres
    A straight line of 20 targets (0.25 m) in the workspace, and 2-8 static spheres (radius
    1.5-3 cm) placed on the body of the obstacle-free trajectory, their centres 0-1.5 cm outside
    the body's surface line, none within 2 r_c of a target or of the start pose.
cloud
    The same kind of line, and a cluttered surface of 10^4 points (0.3 m square, 5 mm waviness)
    beside the obstacle-free body, 2-4 cm from it at one moment, none within 2 r_c of a target or
    of the start pose (it may lie across the body's path at other moments: then avoidance has to
    find a way round it, which the reactive law may not).
near
    The same kind of line with a surface 1-3 cm from its targets: a plate across the tip's way at
    the last target, a wall beside the line, a sphere beside one target, or a wavy cloud surface
    beside the line (the kind by ``seed % 4``), on the side away from the arm's body; accepted
    when obstacle-free tracking reaches every target without coming within r_s of the surface
    (:func:`near_accepted`): a law that keeps the arm away from every sensed surface by more than
    the gap cannot succeed.
moving
    The same kind of line, and 1-3 spheres (radius 2-3.5 cm) crossing the obstacle-free body at
    random times (20-80 % of the run), points (s in 1-2.8) and speeds (0.05-0.2 m/s).
traps
    Obstacles across the reactive path (:func:`_traps`): a plate (disk, radius 4-7 cm) 5-7 cm
    above the resting tip, tilted up to 0.3 rad, with the target 1.5-3 cm above its centre; a
    wall (disk, radius 7-9 cm) 5-7 cm beside the tip with the target 1.5-3 cm behind it; a dome
    (a hemispherical shell, radius 6-7.5 cm) over the tip, or a concave cup (the dome with a
    cylindrical skirt 1-3 cm long), with the target 1.5-3 cm above its top; a narrow tube (inner
    radius 3.5-5.4 cm) bent once (30-70 deg) or twice (an S, 20-40 deg each way) with 4 targets
    on its centerline.  Surfaces are point sets 7 mm apart (no gap a body can pass with
    r_s = 5 mm: the centre of a grid cell is 4.95 mm from its corners), clearance with 16 samples
    per section (the same 0.05 mm accuracy, half the cost of 64).  A trap scene is *feasible*
    when the global planner solves it (``planning.mode: global``, :func:`solved_globally`), not
    by obstacle-free tracking, and its start pose is at least r_c (not 2 r_c: the narrow tubes)
    from every obstacle.
"""

from __future__ import annotations

import copy

import numpy as np

from ..scenarios import Scenario, example_dict

FAMILIES = ("tube", "spheres", "cloud", "moving", "traps", "near")
TRAP_KINDS = ("plate", "wall", "dome", "cup", "tube", "s-tube")
TRAP_SPACING = 0.007  # m between the points of a trap's surface
MAX_TRIES = 20
R_C = 0.025
R_S = 0.005
NEAR_KINDS = ("plate", "wall", "sphere", "cloud")


def _base(name: str, targets) -> dict:
    d = example_dict("paper-tube")
    d["name"] = name
    d.pop("description", None)
    d["obstacles"] = []
    d["targets"] = np.round(np.asarray(targets, dtype=float), 9).tolist()
    return d


#: the controller settings of the runs that define and accept the scenes (the obstacle-free runs,
#: the global plans of the traps), pinned where a later default would change them: the step's
#: motion bound (``max_point_speed``, session 10) binds in some obstacle-free runs and would move
#: the spheres placed along them, and the tip damper's stops (r_s before session 10; one stop for
#: every surface before session 16) act in the traps' global plans' final approach: so the
#: families stay the scenes they were
SCENE_RUNS = {
    "max_point_speed": None,
    "tip_damper_stop": 0.005,  # (then collision_distance, R_S)
    "tip_stop_behind": 0.0,  # (0: tip_damper_stop for every surface, as before session 16)
    "max_steps_per_target": 500,  # (the default until session 15: it decides which scenes are kept)
    "detour": "sideways",  # (the recovery's detour before session 17)
}


def feasible(d: dict) -> tuple[bool, object]:
    """Whether the arm tracks every target with no obstacles; returns (ok, the obstacle-free result)."""
    from ..planning import plan

    free = copy.deepcopy(d)
    free["obstacles"] = []
    free["controller"] = dict(free.get("controller", {}), recovery=False, **SCENE_RUNS)
    free["planning"] = {"mode": "reactive"}  # the reactive law alone: the scenes do not depend on planning
    res = plan(Scenario.from_dict(free))
    return bool(res.reached == len(d["targets"])), res


def _line_targets(rng) -> np.ndarray:
    p0 = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.45)])
    v = rng.normal(size=3)
    v[2] = abs(v[2]) * 0.5
    v /= np.linalg.norm(v)
    u = np.arange(1, 21) / 20
    return p0[None] + 0.25 * u[:, None] * v[None]


def _line_scene(rng, name: str):
    """A line of targets, its scene dict, the obstacle-free run and the arm (``None`` when the
    targets cannot be tracked: the caller draws again)."""
    from ..kinematics import Arm

    targets = _line_targets(rng)
    d = _base(name, targets)
    ok, free = feasible(d)
    return targets, d, free, (Arm.paper() if ok else None)


def _tube(rng, seed):
    from ..world import Tube

    tilt_axis = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0])
    tilt = rng.uniform(0.0, 0.15)
    direction = np.cos(tilt) * np.array([0, 0, 1.0]) + np.sin(tilt) * np.cross(tilt_axis, [0, 0, 1.0])
    az = rng.uniform(0, 2 * np.pi)
    toward = np.array([np.cos(az), np.sin(az), 0.0])
    entrance = np.array([rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.45])
    radius = rng.uniform(0.05, 0.08)
    tube = Tube.bend(
        radius=radius,
        bend_radius=rng.uniform(0.15, 0.3),
        bend_angle=rng.uniform(np.pi / 4, np.pi / 2),
        straight=rng.uniform(0.0, 0.08),
        entrance=entrance,
        direction=direction,
        toward=toward,
    )
    d = _base(f"tube-{seed}", tube.point_at(np.arange(1, 21) / 20 * tube.length))
    d["obstacles"] = [
        {"type": "tube", "centerline": np.round(tube.centerline, 9).tolist(), "radius": float(radius),
         "ring_spacing": 0.03927, "ring_points": 8}
    ]  # fmt: skip
    return d, None


def _near_targets(p, targets, margin):
    return np.min(np.linalg.norm(targets - p, axis=1)) < margin


def _spheres(rng, seed):
    targets, d, free, arm = _line_scene(rng, f"spheres-{seed}")
    if arm is None:
        return d, free
    start_bb = arm.backbone(arm.start, 61)
    k = int(rng.integers(2, 9))
    obs = []
    tries = 0
    while len(obs) < k and tries < 200:
        tries += 1
        i = int(rng.integers(len(free.t) // 5, len(free.t)))
        s = rng.uniform(0.5, 2.8)
        T = arm.transform(free.q[i], s)
        n = np.cross(T[:3, 2], rng.normal(size=3))
        n /= np.linalg.norm(n)
        rad = rng.uniform(0.015, 0.03)
        c = T[:3, 3] + n * (rad + rng.uniform(0.0, 0.015))
        if _near_targets(c, targets, rad + 2 * R_C) or np.min(np.linalg.norm(start_bb - c, axis=1)) < rad + 2 * R_C:
            continue
        obs.append({"type": "sphere", "radius": float(round(rad, 6)), "center": np.round(c, 9).tolist()})
    d["obstacles"] = obs
    return d, free


def _cloud(rng, seed):
    targets, d, free, arm = _line_scene(rng, f"cloud-{seed}")
    if arm is None:
        return d, free
    i = int(rng.integers(len(free.t) // 3, len(free.t)))
    s = rng.uniform(1.2, 2.6)
    T = arm.transform(free.q[i], s)
    t_ax = T[:3, 2]
    n = np.cross(t_ax, rng.normal(size=3))
    n /= np.linalg.norm(n)
    b = np.cross(n, t_ax)
    centre = T[:3, 3] + n * rng.uniform(0.02, 0.04)
    uv = rng.uniform(-0.15, 0.15, (10_000, 2))
    wav = 0.005 * np.sin(40 * uv[:, 0]) * np.cos(35 * uv[:, 1])
    pts = centre + uv[:, :1] * t_ax + uv[:, 1:] * b + (wav + 0.0)[:, None] * n
    # keep the targets and the start pose clear: drop points near them
    dmin = np.min(np.linalg.norm(pts[:, None, :] - targets[None], axis=2), axis=1)
    start_bb = arm.backbone(arm.start, 61)
    dstart = np.min(np.linalg.norm(pts[:, None, :] - start_bb[None], axis=2), axis=1)
    pts = pts[(dmin > 2 * R_C) & (dstart > 2 * R_C + 0.01)]  # margin: the backbone is sampled
    d["obstacles"] = [{"type": "points", "points": np.round(pts, 6).tolist()}]
    return d, free


def _moving(rng, seed):
    targets, d, free, arm = _line_scene(rng, f"moving-{seed}")
    if arm is None:
        return d, free
    obs = []
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.uniform(0.2, 0.8) * (len(free.t) - 1))
        tc = float(free.t[i])
        T = arm.transform(free.q[i], rng.uniform(1.0, 2.8))
        side = np.cross(T[:3, 2], rng.normal(size=3))
        side /= np.linalg.norm(side)
        speed = rng.uniform(0.05, 0.2)
        half = 0.25 / speed
        times = [max(0.0, tc - half), tc, tc + half]
        p = T[:3, 3]
        centers = [p - side * speed * (tc - times[0]), p, p + side * speed * half]
        obs.append(
            {"type": "sphere", "radius": float(round(rng.uniform(0.02, 0.035), 6)),
             "path": {"times": [round(x, 9) for x in times], "centers": np.round(centers, 9).tolist()}}
        )  # fmt: skip
    d["obstacles"] = obs
    return d, free


def _frame(n):
    n = np.asarray(n, dtype=float)
    n = n / np.linalg.norm(n)
    a = np.cross(n, [1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.cross(n, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    return n, a, np.cross(n, a)


def disk_points(center, radius: float, normal, h: float = TRAP_SPACING) -> np.ndarray:
    """Points ``h`` apart on a square grid over a disk (a plate or a wall)."""
    _, a, b = _frame(normal)
    g = np.arange(-radius, radius + 1e-12, h)
    U, V = np.meshgrid(g, g)
    m = U**2 + V**2 <= radius**2
    return np.asarray(center, dtype=float) + U[m][:, None] * a + V[m][:, None] * b


def dome_points(center, radius: float, axis, skirt: float = 0.0, h: float = TRAP_SPACING) -> np.ndarray:
    """A hemispherical shell about ``axis`` (its open side toward ``-axis``), about ``h`` apart,
    and a cylindrical skirt of length ``skirt`` below its rim (a concave cup)."""
    from ..world._obstacles import fibonacci_sphere

    n, a, b = _frame(axis)
    f = fibonacci_sphere(int(np.ceil(4 * np.pi * radius**2 / h**2)))
    f = f[f[:, 2] >= 0]
    pts = [f[:, :1] * a + f[:, 1:2] * b + f[:, 2:] * n]
    if skirt > 0:
        z = -np.arange(h, skirt + 1e-12, h)
        ang = np.arange(0.0, 2 * np.pi, h / radius)
        Z, A = np.meshgrid(z, ang)
        pts.append(np.cos(A).reshape(-1, 1) * a + np.sin(A).reshape(-1, 1) * b + (Z.reshape(-1, 1) / radius) * n)
    return np.asarray(center, dtype=float) + radius * np.vstack(pts)


def _s_tube(rng, entrance, radius):
    """A tube bent twice, the second bend back the other way (an S)."""
    from ..world import Tube

    az = rng.uniform(0, 2 * np.pi)
    u = np.array([np.cos(az), np.sin(az), 0.0])
    t = np.array([0.0, 0.0, 1.0])
    pts = [np.asarray(entrance, dtype=float)]
    p = pts[0] + 0.03 * t
    pts.append(p)
    for sign in (1.0, -1.0):
        R, A = rng.uniform(0.12, 0.2), rng.uniform(np.radians(20), np.radians(40))
        side = sign * u - np.dot(sign * u, t) * t
        side /= np.linalg.norm(side)
        for g in np.linspace(0, A, 16)[1:]:
            pts.append(p + R * (np.sin(g) * t + (1 - np.cos(g)) * side))
        t = np.cos(A) * t + np.sin(A) * side
        p = pts[-1]
    return Tube(np.array(pts), radius)


def solved_globally(d: dict):
    """Plan ``d`` with ``planning.mode: global``: the feasibility of a trap scene."""
    from ..planning import plan

    g = copy.deepcopy(d)
    g["controller"] = dict(g.get("controller", {}), **SCENE_RUNS)
    g["planning"] = dict(g.get("planning", {}), mode="global")
    return plan(Scenario.from_dict(g))


def _traps(rng, seed):
    from ..world import Tube

    kind = TRAP_KINDS[int(rng.integers(len(TRAP_KINDS)))]
    tip = np.array([0.0, 0.0, 0.45])  # the resting tip
    lean = rng.normal(size=3) * np.array([1.0, 1.0, 0.0])
    lean /= np.linalg.norm(lean)
    if kind == "plate":
        n = np.array([0.0, 0.0, 1.0]) + np.tan(rng.uniform(0.0, 0.3)) * lean
        n /= np.linalg.norm(n)
        c = tip + rng.uniform(0.05, 0.07) * np.array([0.0, 0.0, 1.0])
        obs = [disk_points(c, rng.uniform(0.04, 0.07), n)]
        targets = [c + rng.uniform(0.015, 0.03) * n]
    elif kind == "wall":
        c = tip + rng.uniform(0.05, 0.07) * lean - np.array([0.0, 0.0, rng.uniform(0.0, 0.05)])
        obs = [disk_points(c, rng.uniform(0.07, 0.09), lean)]
        targets = [c + rng.uniform(0.015, 0.03) * lean]
    elif kind in ("dome", "cup"):
        r = rng.uniform(0.06, 0.075)
        axis = np.array([0.0, 0.0, 1.0]) + np.tan(rng.uniform(0.0, 0.2)) * lean
        axis /= np.linalg.norm(axis)
        skirt = rng.uniform(0.01, 0.03) if kind == "cup" else 0.0
        obs = [dome_points(tip, r, axis, skirt)]
        targets = [tip + (r + rng.uniform(0.015, 0.03)) * axis]
    else:
        radius = rng.uniform(0.035, 0.054)
        entrance = tip + np.array([rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), 0.0])
        if kind == "tube":
            az = rng.uniform(0, 2 * np.pi)
            tube = Tube.bend(
                radius=radius, bend_radius=rng.uniform(0.15, 0.25), bend_angle=rng.uniform(np.pi / 6, 7 * np.pi / 18),
                straight=rng.uniform(0.0, 0.05), entrance=entrance, toward=(np.cos(az), np.sin(az), 0.0),
            )  # fmt: skip
        else:
            tube = _s_tube(rng, entrance, radius)
        targets = tube.point_at(np.arange(1, 5) / 4 * tube.length)
        obs = [tube]
    d = _base(f"traps-{seed}", targets)
    d["description"] = f"trap: {kind}"
    d["controller"] = dict(d.get("controller", {}), clearance_samples=16)
    # the budget of state checks, not the clock, ends a search: the scene does not depend on the load
    d["planning"] = {"time_limit": 60.0}
    if isinstance(obs[0], Tube):
        d["obstacles"] = [
            {"type": "tube", "centerline": np.round(obs[0].centerline, 9).tolist(), "radius": float(round(radius, 9)),
             "ring_spacing": 0.03927, "ring_points": 8}
        ]  # fmt: skip
    else:
        d["obstacles"] = [{"type": "points", "points": np.round(obs[0], 6).tolist()}]
    return d, None


def _grid(centre, e1, e2, half1, half2, h=0.005):
    a = np.arange(-half1, half1 + 1e-12, h)
    b = np.arange(-half2, half2 + 1e-12, h)
    A, B = np.meshgrid(a, b, indexing="ij")
    return centre + A.reshape(-1, 1) * e1 + B.reshape(-1, 1) * e2


def _unit(v):
    return v / np.linalg.norm(v)


def _near(rng, seed):
    targets, d, free, arm = _line_scene(rng, f"near-{seed}")
    if arm is None:
        return d, free
    kind = NEAR_KINDS[seed % len(NEAR_KINDS)]
    gap = rng.uniform(0.01, 0.03)
    v = _unit(targets[-1] - targets[0])
    # the side of the line away from the arm's body (its upper half, over the run)
    body = np.concatenate([arm.backbone(q, 13)[6:] for q in free.q[:: max(1, len(free.q) // 20)]])
    mid = targets[len(targets) // 2]
    off = body.mean(axis=0) - mid
    off -= np.dot(off, v) * v
    side = -_unit(off) if np.linalg.norm(off) > 1e-6 else _unit(np.cross(v, [0.0, 0.0, 1.0]))
    ang = rng.uniform(-np.pi / 4, np.pi / 4)
    n = np.cos(ang) * side + np.sin(ang) * np.cross(v, side)
    w = np.cross(n, v)
    if kind == "plate":
        tip = arm.transform(free.q[-1], float(arm.n_sections))
        ax = tip[:3, 2]
        e1 = _unit(np.cross(ax, rng.normal(size=3)))
        pts = _grid(targets[-1] + ax * gap, e1, np.cross(ax, e1), 0.06, 0.06)
        obs = [{"type": "points", "points": np.round(pts, 6).tolist()}]
    elif kind == "wall":
        pts = _grid(mid + n * gap, v, w, 0.16, 0.06)
        obs = [{"type": "points", "points": np.round(pts, 6).tolist()}]
    elif kind == "sphere":
        rad = rng.uniform(0.03, 0.05)
        k = int(rng.integers(3, len(targets) - 3))
        obs = [{"type": "sphere", "radius": float(round(rad, 6)),
                "center": np.round(targets[k] + n * (gap + rad), 9).tolist()}]  # fmt: skip
    else:
        uv = rng.uniform(-1.0, 1.0, (6000, 2)) * [0.16, 0.06]
        wav = 0.003 * np.sin(40 * uv[:, 0]) * np.cos(35 * uv[:, 1])
        pts = mid + n * (gap + 0.003) + uv[:, :1] * v + uv[:, 1:] * w + wav[:, None] * n
        obs = [{"type": "points", "points": np.round(pts, 6).tolist()}]
    # every target 1 cm or more from the surface (the nearest ones at the gap)
    if kind == "sphere":
        o = obs[0]
        nearest = np.linalg.norm(targets - np.asarray(o["center"]), axis=1) - o["radius"]
    else:
        P = np.asarray(obs[0]["points"])
        nearest = np.sqrt(np.min(((targets[:, None, :] - P[None]) ** 2).sum(axis=2), axis=1))
    d["obstacles"] = obs if float(nearest.min()) >= 0.01 else []  # empty: drawn again
    d["description"] = f"near: {kind}"
    return d, None


def near_accepted(d: dict) -> bool:
    """Whether obstacle-free tracking of ``d`` reaches every target while keeping at least r_s
    from its obstacles (the acceptance of the ``near`` family)."""
    from ..planning import plan

    blind = copy.deepcopy(d)
    blind["controller"] = dict(blind.get("controller", {}), avoidance=False, recovery=False, **SCENE_RUNS)
    blind["planning"] = dict(blind.get("planning", {}), mode="reactive")
    res = plan(Scenario.from_dict(blind))
    return bool(res.reached == len(d["targets"]) and res.min_clearance >= R_S)


_GEN = {"tube": _tube, "spheres": _spheres, "cloud": _cloud, "moving": _moving, "traps": _traps, "near": _near}
_ACCEPT = {"near": near_accepted}


def _nonempty(o: dict) -> bool:
    return o["type"] != "points" or len(o["points"]) > 0


def start_clear(d: dict, distance: float = 2 * R_C) -> bool:
    """Whether the start pose is at least ``distance`` (default ``2 r_c``) from every obstacle at ``t = 0``."""
    from ..world import clearance

    sc = Scenario.from_dict(d)
    return bool(clearance(sc.arm, sc.arm.start, sc.obstacles, 0.0).value >= distance)


def generate(family: str, seed: int) -> dict:
    """A feasible scenario dict of ``family`` for ``seed`` (raises if none in ``MAX_TRIES`` draws):
    the arm tracks every target with no obstacles (traps: the global planner solves the scene), and
    its start pose is clear (:func:`start_clear`)."""
    if family not in _GEN:
        raise ValueError(f"Expected a family in {FAMILIES}, got {family!r}")
    rng = np.random.default_rng([FAMILIES.index(family), int(seed)])
    for _ in range(MAX_TRIES):
        d, free = _GEN[family](rng, seed)
        if family == "traps":
            ok = bool(d["obstacles"]) and start_clear(d, R_C) and solved_globally(d).success
            if ok:
                return d
            continue
        if free is None:
            ok, free = feasible(d)
        else:
            ok = free.reached == len(d["targets"])
        ok = ok and bool(d["obstacles"]) and all(_nonempty(o) for o in d["obstacles"]) and start_clear(d)
        if ok and (family not in _ACCEPT or _ACCEPT[family](d)):
            return d
    raise RuntimeError(f"no feasible {family} scene for seed {seed} in {MAX_TRIES} draws")
