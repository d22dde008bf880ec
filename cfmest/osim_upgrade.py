"""Upgrading OpenSim 3.x model documents (``Version`` < 40000) to the OpenSim 4 structure.

Placeholder: being written. :func:`upgrade_to_v4` returns the document tree in
the 4.x layout that :mod:`cfmest.osim` reads.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from .errors import ModelError


def upgrade_to_v4(root: ET.Element, version: int, path) -> ET.Element:
    """The OpenSim 4 form of a 3.x ``OpenSimDocument`` tree (not yet implemented)."""
    raise ModelError(f"OpenSim 3.x model format (Version={version}) is not supported yet", path)
