"""The decorator of the compiled hot path's inner kernels.

``nrt_free`` compiles a kernel without numba's reference counting (NRT): such a kernel may not
allocate arrays nor return them, and it may call only functions that return no arrays (calling an
NRT kernel that returns nothing, or scalars, is balanced inside that kernel).  Why: a record (a
namedtuple of arrays, as :class:`.obstacles.World`) passed to a compiled function is
reference-counted array by array on the way in and out; the world holds ~66 arrays, so each call
of a kind kernel cost ~2.3 µs of atomic counter traffic before any geometry (one tube distance of
one point: 2.3 µs with NRT, 0.47 µs without, measured on this 2-core machine).  The callers keep
their arguments alive for the call, so nothing is freed under a kernel's feet.

numba passes the setting on to the functions a kernel calls unless they set it themselves: a
function that needs reference counting (it allocates, or returns arrays) and is called from an
``nrt_free`` kernel is decorated ``nrt_kept`` (the mesh kernels, whose BVH search allocates).
"""

from __future__ import annotations

from numba import njit

#: ``@nrt_free``: ``njit(cache=True)`` without reference counting (see the module docstring)
nrt_free = njit(cache=True, _nrt=False)

#: ``@nrt_kept``: ``njit(cache=True)`` with reference counting even when called from an
#: ``nrt_free`` kernel (numba would otherwise compile it without, and refuse its allocations)
nrt_kept = njit(cache=True, _nrt=True)
