"""3-vectors as tuples in compiled code (Numba), and the compile options every compiled module of
the method shares.

The method's per-frame quantities are points, forces and moments in the world: 3-tuples of floats
inside one compiled loop, never small arrays (an array costs an allocation; a tuple lives in
registers). Each helper is one expression, in the order written here, so that a step written with
them gives the same bits wherever it is compiled.

Arithmetic is IEEE double (``error_model="numpy"``: division by zero gives ±inf/NaN as in NumPy,
no ``fastmath``); compiled code is cached on disk (``cache=True``) and releases the GIL.
"""
from __future__ import annotations

import math

from numba import njit

#: the compile options of the method's compiled functions
jit = njit(cache=True, error_model="numpy", nogil=True)
#: the same, inlined where called (in Numba's IR): for functions that take the frame's records, whose
#: call would cost ~1 µs a frame in argument passing
inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")


@jit
def add(a, b):
    """``a + b``."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit
def sub(a, b):
    """``a − b``."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jit
def scale(s, a):
    """``s a``."""
    return (s * a[0], s * a[1], s * a[2])


@jit
def dot(a, b):
    """``a · b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jit
def cross(a, b):
    """``a × b``."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit
def norm(a):
    """``|a|``."""
    return math.sqrt(dot(a, a))


@jit
def row(x, i):
    """Row ``i`` of an (n, 3) array as a tuple."""
    return (x[i, 0], x[i, 1], x[i, 2])


@jit
def project(x, up, h):
    """Orthogonal projection on the ground plane ``u·x = h``."""
    return sub(x, scale(dot(x, up) - h, up))
