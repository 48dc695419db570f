"""Sensor wedges in a band's plane, without trigonometry per test: the sensors' centre lines and
bounding rays (:func:`sector_rays`, once per reading), whether a disc meets a wedge that still
reads more than a distance (:func:`disc_meets_wedges`, the prune of every band-reading walk: BVH
boxes of meshes, KD-tree boxes of point sets)."""

from __future__ import annotations

import math

from ._jit import nrt_free

#: how many sensors the scratch tables of the point sets' walk hold (more: the trigonometric path)
MAX_SENSORS = 64


@nrt_free
def sector_rays(psi, half, rays):
    """``rays (6, S)``: each sensor's centre line ``(cos, sin)`` and its two bounding rays, for
    :func:`disc_meets_wedges`."""
    for j in range(psi.shape[0]):
        rays[0, j], rays[1, j] = math.cos(psi[j]), math.sin(psi[j])
        for e in range(2):
            a = psi[j] + (half if e == 1 else -half)
            rays[2 + 2 * e, j], rays[3 + 2 * e, j] = math.cos(a), math.sin(a)


@nrt_free
def disc_meets_wedges(X, Y, rad, dbox, row, rays, ch):
    """Whether a box whose bounding sphere has its centre at ``(X, Y)`` in a band's frame (``z``
    aside) and radius ``rad`` can hold a point that improves a reading of that band: some sensor
    reading more than the box's distance ``dbox`` whose wedge meets the sphere's projection, a
    disc.  A disc that does not hold the axis meets a wedge when its centre is inside it or it
    meets one of the wedge's two bounding rays.  ``rays`` (:func:`sector_rays`) the sensors'
    centre lines and bounding rays, ``ch`` the cosine of the half field (no trigonometry per box:
    the test the kernel runs on every box it reaches).  The disc is widened by ``2e-12`` of its
    centre's distance from the axis: the point tests accept directions up to 1e-12 rad beyond a
    wedge's edge, and a prune must keep every box that may hold one."""
    rho = math.sqrt(X * X + Y * Y)
    rad = rad + 2e-12 * rho
    for j in range(row.shape[0]):
        if row[j] <= dbox:
            continue
        if rho <= rad or X * rays[0, j] + Y * rays[1, j] >= rho * ch - 1e-12:
            return True
        for e in range(2):
            ex, ey = rays[2 + 2 * e, j], rays[3 + 2 * e, j]
            t = X * ex + Y * ey
            d = abs(X * ey - Y * ex) if t >= 0.0 else rho
            if d <= rad:
                return True
    return False
