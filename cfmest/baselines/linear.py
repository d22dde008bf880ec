"""``linear``: the linear CoM–ankle distribution (the simplified planar approach)."""
from __future__ import annotations

import numpy as np

from .base import LEFT, RIGHT, Context, FootWrenches, Method, on_ground, complete_cops


def linear_share(com, ankle_left, ankle_right, up) -> float:
    """Left foot's share ``s_L`` of the linear CoM–ankle method (module docstring), in [0, 1]."""
    up = np.asarray(up, float)
    aL, aR, c = (np.asarray(x, float) - (np.asarray(x, float) @ up) * up for x in (ankle_left, ankle_right, com))
    d = aR - aL
    L2 = float(d @ d)
    if L2 < 1e-12:
        return 0.5
    return float(np.clip((aR - c) @ d / L2, 0.0, 1.0))


def nearest_on_segment(p, a, b) -> np.ndarray:
    """Point of segment ``a b`` nearest to ``p``."""
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-24), 0.0, 1.0))
    return a + t * ab


class LinearCoMDistributor(Method):
    """Linear CoM–ankle distribution: the vertical load (and every other force component) shared
    by where the centre of mass lies, horizontally, between the two ankles.

    Centres of pressure: completed (:func:`complete_cops`) from, per foot, the point of
    its sole segment (heel → toe) nearest the total wrench's centre of pressure.
    """

    name = "linear"

    def share(self, ctx: Context) -> float:
        assert ctx.feet is not None  # a valid frame
        return linear_share(ctx.com, ctx.feet[LEFT].origin, ctx.feet[RIGHT].origin, ctx.up)

    def _double(self, ctx: Context) -> FootWrenches:
        s = self.share(ctx)
        force = np.stack([s * ctx.force, (1.0 - s) * ctx.force])
        S = ctx.total_cop()
        if not np.all(np.isfinite(S)):
            S = on_ground(ctx.com, ctx.up, ctx.h)
        assert ctx.feet is not None  # a valid frame
        nominal = np.stack([nearest_on_segment(S, ft.heel, ft.toe) for ft in ctx.feet])
        return complete_cops(ctx, force, nominal)
