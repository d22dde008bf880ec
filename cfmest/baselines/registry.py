"""The registry of distributors: their names and labels, which of them can run here, and one made by
name (:func:`make_distributor`)."""
from __future__ import annotations

from ..errors import InputError
from .base import Distributor
from .ddcs import DDCSDistributor
from .linear import LinearCoMDistributor
from .minnorm import MinNormDistributor
from .qp import QPDistributor, qp_available
from .sta import SmoothTransitionDistributor

METHODS = ("ddcs", "linear", "sta", "qp", "minnorm")
LABELS = {"ddcs": "DDCS + min. energy", "linear": "linear CoM–ankle", "sta": "smooth transition",
          "qp": "full-wrench QP", "minnorm": "minimum norm"}


def available_methods() -> tuple[str, ...]:
    """The methods that can run here (``qp`` needs proxsuite)."""
    return tuple(m for m in METHODS if m != "qp" or qp_available())


def parse_methods(text: str | None) -> tuple[str, ...]:
    """``"ddcs,qp"`` → ``("ddcs", "qp")``; None or "all" → every available method.

    Raises:
        InputError: an unknown method, or "qp" without proxsuite.
    """
    if text is None or text.strip() in ("", "all"):
        return available_methods()
    out = []
    for m in (x.strip() for x in text.split(",")):
        if m not in METHODS:
            raise InputError(f"unknown method {m!r} (methods: {', '.join(METHODS)})")
        if m == "qp" and not qp_available():
            raise InputError("the 'qp' method needs the QP solver proxsuite: pip install 'cfmest[qp]'")
        if m not in out:
            out.append(m)
    return tuple(out)


def make_distributor(name: str, estimator, mu: float = 0.8) -> Distributor:
    """A distributor by name (``estimator`` supplies the DDCS settings)."""
    if name == "ddcs":
        return DDCSDistributor(estimator)
    if name == "linear":
        return LinearCoMDistributor()
    if name == "sta":
        return SmoothTransitionDistributor()
    if name == "qp":
        return QPDistributor(mu=mu)
    if name == "minnorm":
        return MinNormDistributor()
    raise InputError(f"unknown method {name!r} (methods: {', '.join(METHODS)})")
