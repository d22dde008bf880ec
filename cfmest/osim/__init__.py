"""OpenSim files: models (:mod:`.model_file`, 3.x upgraded by :mod:`.upgrade`), their functions
(:mod:`.functions`), storage tables and external loads (:mod:`.storage`), plain GRF files (:mod:`.grf`).

``from cfmest.osim import read_osim`` works as before the package.
"""
from .model_file import (GROUND, SUPPORTED_JOINTS, Body, Coordinate, Coupler, Joint, Marker, OsimModel,  # noqa: F401
                         TransformAxis, homogeneous, inertia_matrix, invert, read_osim, rotation_xyz_body_fixed)
