"""``ddcs``: DDCS + minimum energy (Li et al. 2023), the estimator's own double-support solution,
as a distributor: its loads are the kernel's for the context's frame (:meth:`cfmest.method.estimator.Estimator.solve`,
run once over all frames when the contexts are made, :mod:`cfmest.baselines.contexts`)."""
from __future__ import annotations

from .base import Context, FootWrenches, Method


class DDCSDistributor(Method):
    """DDCS + minimum energy (Li et al. 2023), the estimator's own double-support solution.

    In split mode the context's total wrench (the measured one) replaces the kinematic
    one: the DDCS, the infeasible-subpoint projection and the energy minimum all run
    on it. The unbalanced pitch moment ``T_X X`` (and any projection shift) is left
    as the frame's residual, as in the estimator. Frames the estimator cannot solve
    give the whole load to the foot nearer the subpoint, flagged. It runs with the
    estimator (settings, weights) the contexts were built with; ``estimator`` is kept for
    reference only.
    """

    name = "ddcs"

    def __init__(self, estimator=None):
        self.estimator = estimator

    def _double(self, ctx: Context) -> FootWrenches:
        assert ctx.kernel_loads is not None  # set for every double-support frame by the contexts
        outputs, row = ctx.kernel_loads
        return _loads(outputs, row)




def _loads(outputs, row: int) -> "FootWrenches":
    """The estimator's loads of one frame of kernel outputs (its own support state and DDCS)."""
    return FootWrenches(outputs.force[row].copy(), outputs.cop[row].copy(), outputs.free_moment[row].copy(),
                        bool(outputs.projected[row]), float(outputs.a[row]), float(outputs.k[row]))
