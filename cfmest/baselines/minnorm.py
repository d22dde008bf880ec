"""``minnorm``: the minimum-norm split of the six balance equations (the naive floor)."""
from __future__ import annotations

import numpy as np

from .base import LEFT, RIGHT, Context, FootWrenches, Method, from_reference_wrenches, skew


class MinNormDistributor(Method):
    """Minimum-norm split: ``x = A⁺ (f, τ_O)`` for the six balance equations
    ``f_L + f_R = f``, ``o_L × f_L + m_L + o_R × f_R + m_R = τ_O`` (moments about the
    sole-polygon centroids ``o_i``; N and N·m weighted alike), i.e. the least
    ``|f_L|² + |m_L|² + |f_R|² + |m_R|²`` that balances. Symmetric wrenches on a
    symmetric stance split symmetrically; nothing keeps a force unilateral or a CoP
    under its foot (the naive floor)."""

    name = "minnorm"

    def _double(self, ctx: Context) -> FootWrenches:
        refs = np.stack([ctx.centroid(i) for i in (LEFT, RIGHT)])
        I3, Z3 = np.eye(3), np.zeros((3, 3))
        A = np.block([[I3, Z3, I3, Z3], [skew(refs[0]), I3, skew(refs[1]), I3]])
        x = np.linalg.pinv(A) @ np.concatenate([ctx.force, ctx.moment])
        return from_reference_wrenches(ctx, x, refs)
