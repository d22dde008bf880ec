"""3-vectors as tuples in compiled code (Numba), and the compile options every compiled module of
the method shares (no Numba-IR inlining: it compiles a callee again in every caller).

The method's per-frame quantities are points, forces and moments in the world: 3-tuples of floats
inside one compiled loop, never small arrays (an array costs an allocation; a tuple lives in
registers). Each helper is one expression, in the order written here, so that a step written with
them gives the same bits wherever it is compiled.

Arithmetic is IEEE double (``error_model="numpy"``: division by zero gives ±inf/NaN as in NumPy,
no ``fastmath``); compiled code is cached on disk (``cache=True``) and releases the GIL. A function
is compiled on its first call (never at import), for the one signature the method calls it with,
and only when that call is run: a first run after installing compiles what it uses (~30 s of CPU),
later runs load it from the cache (docs/performance.md, "Cold start"). While compiling, one line on
stderr says so (:func:`compile_notice`).
"""
from __future__ import annotations

import math
import os
import sys
import threading

from numba import njit
from numba.core import event as _event

#: the compile options of the method's compiled functions
jit = njit(cache=True, error_model="numpy", nogil=True)


class _Notice(_event.Listener):
    """Prints one line on stderr when Numba starts compiling one of cfmest's functions (a cache
    miss: Numba's ``numba:compile`` event fires only then), once per process; not when
    :func:`compile_notice` turned it off or the environment has ``CFMEST_COMPILE_NOTICE=0``
    (``cfmest -q`` sets it, for itself and its worker processes)."""

    def __init__(self):
        self.enabled, self.shown, self._lock = None, False, threading.Lock()

    def on_start(self, event):
        dispatcher = event.data.get("dispatcher") if isinstance(event.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        enabled = self.enabled if self.enabled is not None else os.environ.get("CFMEST_COMPILE_NOTICE", "1") != "0"
        if not enabled or self.shown or not module.startswith("cfmest."):
            return
        with self._lock:
            if self.shown:
                return
            self.shown = True
        where = getattr(getattr(dispatcher, "_cache", None), "cache_path", None) or "Numba's cache"
        print(f"cfmest: compiling cfmest's compiled steps (once, cached in {where}) ...", file=sys.stderr, flush=True)

    def on_end(self, event):
        pass


_NOTICE = _Notice()
_event.register("numba:compile", _NOTICE)


def compile_notice(enabled: bool) -> None:
    """Show (the default) or not the one-line notice on stderr while cfmest's code compiles."""
    _NOTICE.enabled = bool(enabled)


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
