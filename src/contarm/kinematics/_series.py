"""Smooth scalar functions of the squared bending angle ``u = x**2``.

A constant-curvature section is written entirely through

    S(u) = sin(x) / x               (x = sqrt(u))
    F(u) = (1 - cos(x)) / x**2

and their derivatives with respect to ``u``.  Written in ``u`` they are
entire functions: there is no ``atan2`` of zeros and no division by the
bending angle, so the straight section (``u = 0``) is an ordinary point.

Two families are provided:

* :func:`exact_terms` -- the closed forms, with a Taylor series below
  ``|x| < 0.5`` where the closed forms lose digits to cancellation;
* :func:`modal_terms` -- the Taylor series truncated at ``x**order``
  (Godage's mode-shape model: every element of the section transform is then
  a polynomial in the arc coordinate and the actuator variables).

All functions take and return arrays of the same shape.
"""

from __future__ import annotations

from math import factorial

import numpy as np

# Below this |x| the closed forms are replaced by their series; with 10 terms
# the series' truncation error at |x| = 0.5 is below 1e-30.
_SERIES_SWITCH = 0.5
_N_SERIES = 10


def _coeffs(n_terms: int) -> tuple[np.ndarray, np.ndarray]:
    """Series coefficients of S and F in powers of u."""
    k = np.arange(n_terms)
    s = np.array([(-1.0) ** i / factorial(2 * i + 1) for i in k])
    f = np.array([(-1.0) ** i / factorial(2 * i + 2) for i in k])
    return s, f


def _horner(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    out = np.full_like(u, c[-1])
    for ck in c[-2::-1]:
        out = out * u + ck
    return out


def _dcoeffs(c: np.ndarray) -> np.ndarray:
    """Coefficients of the derivative d/du of a power series in u."""
    if len(c) <= 1:
        return np.zeros(1)
    return c[1:] * np.arange(1, len(c))


_S_C, _F_C = _coeffs(_N_SERIES)
_DS_C, _DF_C = _dcoeffs(_S_C), _dcoeffs(_F_C)


def exact_terms(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """S, F, dS/du, dF/du at ``u >= 0``, accurate to rounding everywhere.

    Parameters
    ----------
    u : ndarray
        Squared bending angle, rad**2.

    Returns
    -------
    S, F, dS, dF : ndarray, same shape as ``u``
    """
    u = np.asarray(u, dtype=float)
    x = np.sqrt(u)
    small = x < _SERIES_SWITCH
    # series branch (evaluated everywhere: cheap, and avoids masks of masks)
    s_ser = _horner(_S_C, u)
    f_ser = _horner(_F_C, u)
    ds_ser = _horner(_DS_C, u)
    df_ser = _horner(_DF_C, u)
    if small.all():
        return s_ser, f_ser, ds_ser, df_ser
    xs = np.where(small, 1.0, x)
    us = xs * xs
    sn, cs = np.sin(xs), np.cos(xs)
    s_cl = sn / xs
    f_cl = (1.0 - cs) / us
    ds_cl = (xs * cs - sn) / (2.0 * us * xs)
    df_cl = (0.5 * xs * sn - (1.0 - cs)) / (us * us)
    return (
        np.where(small, s_ser, s_cl),
        np.where(small, f_ser, f_cl),
        np.where(small, ds_ser, ds_cl),
        np.where(small, df_ser, df_cl),
    )


_MODAL_CACHE: dict[int, tuple[np.ndarray, ...]] = {}


def modal_coefficients(order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients (in powers of u) of S, F truncated at ``x**order`` and of their derivatives."""
    if order not in _MODAL_CACHE:
        n = order // 2 + 1
        s, f = _coeffs(n)
        _MODAL_CACHE[order] = (s, f, _dcoeffs(s), _dcoeffs(f))
    return _MODAL_CACHE[order]


def modal_terms(u: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """S, F and their u-derivatives as Taylor polynomials truncated at ``x**order``.

    ``order`` is the highest power of the bending angle ``x = xi*phi`` kept
    (an even number >= 0).  The derivatives are the exact derivatives of the
    truncated polynomials, so the modal Jacobian is the exact Jacobian of the
    modal model.
    """
    u = np.asarray(u, dtype=float)
    s, f, ds, df = modal_coefficients(order)
    return _horner(s, u), _horner(f, u), _horner(ds, u), _horner(df, u)
