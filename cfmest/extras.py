"""Optional dependencies ("extras"): one-line errors that say how to install what is missing.

cfmest imports without its optional packages; a feature that needs one calls
:func:`require`, which returns the imported module or raises
:class:`MissingExtraError` (a :class:`~cfmest.errors.CfmestError`, so the
command line prints it as one line and exits with status 2) naming the
``pip install "cfmest[EXTRA]"`` command.
"""
from __future__ import annotations

import importlib

from .errors import CfmestError


class MissingExtraError(CfmestError, ImportError):
    """An optional package that a feature needs is not installed (the message says how to install it)."""


def install_hint(feature: str, package: str, extra: str) -> str:
    """The one-line message: ``<feature> needs <package>: pip install "cfmest[<extra>]"``."""
    return f'{feature} needs the {package} package: pip install "cfmest[{extra}]"'


def require(module: str, feature: str, extra: str, package: str | None = None, attribute: str | None = None):
    """Import ``module`` or raise :class:`MissingExtraError` with the install hint.

    Args:
        module: module to import (e.g. ``"nimblephysics"``).
        feature: what needs it, for the message (e.g. ``"reading AddBiomechanics .b3d files"``).
        extra: the cfmest extra that installs it.
        package: the package's name on PyPI (default ``module``).
        attribute: an attribute the module must have (a version check), if any.
    """
    hint = install_hint(feature, package or module, extra)
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f"{hint} ({exc})") from None
    if attribute is not None and not hasattr(mod, attribute):
        raise MissingExtraError(f"{hint} (the installed version has no {attribute})")
    return mod
