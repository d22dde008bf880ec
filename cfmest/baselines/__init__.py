"""Other ways to distribute the total ground wrench between the feet, for comparison with the DDCS.

A *distributor* maps a frame's :class:`Context` (total wrench, feet, energy selection, support
state) to the two feet's :class:`FootWrenches` (:mod:`.base`: the types, the rules shared by
every method and :func:`distribute`; the registry, :mod:`.registry`). The contexts of a motion come from the
estimator's public path (:mod:`.contexts`). One module per method: :mod:`.ddcs` (the
estimator's own solution), :mod:`.linear`, :mod:`.sta`, :mod:`.qp` (needs proxsuite, the
``qp`` extra), :mod:`.minnorm`. The comparison study that runs them is
:mod:`cfmest.app.compare`.
"""
from .base import (LEFT, RIGHT, SIDES, Context, Distribution, Distributor, FootState,  # noqa: F401
                   FootWrenches, Method, Phase, complete_cops, distribute, from_reference_wrenches,
                   on_ground, outside_double, single_support, skew)
from .contexts import contexts_from_kinematics, contexts_from_wrench, mark_phases  # noqa: F401
from .ddcs import DDCSDistributor  # noqa: F401
from .linear import LinearCoMDistributor, linear_share, nearest_on_segment  # noqa: F401
from .minnorm import MinNormDistributor  # noqa: F401
from .qp import QPDistributor, QPProblem, qp_available, qp_problem  # noqa: F401
from .registry import LABELS, METHODS, available_methods, make_distributor, parse_methods  # noqa: F401
from .sta import SmoothTransitionDistributor, sta_anterior, sta_vertical  # noqa: F401
