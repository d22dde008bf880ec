"""cfmest: ground contact forces and moments from kinematics alone.

Method: Li et al. 2023 (Biomimetics 8:558), dynamic decoupled coordinate
system and minimum-energy hypothesis. See ``docs/method.md``; the layout and the
data's way through it: the README's "Architecture".

The public API is importable from here (``from cfmest import Model, Estimator``).
The names are resolved on first use (PEP 562), so ``import cfmest`` and
``cfmest --help`` do not import NumPy, Pinocchio or Numba.
"""
from __future__ import annotations

import importlib

from .errors import CfmestError, DataNotFoundError, InputError, ModelError

__version__ = "0.1.0"

#: public name → module that defines it
_EXPORTS = {
    "Model": "cfmest.model.model",
    "Estimator": "cfmest.method.estimator",
    "EstimatorConfig": "cfmest.method.estimator",
    "Estimate": "cfmest.method.estimator",
    "FrameEstimate": "cfmest.method.estimator",
    "Support": "cfmest.method.support",
    "SupportConfig": "cfmest.method.support",
    "FilterSpec": "cfmest.motion.kinematics",
    "MotionState": "cfmest.motion.motion",
    "motion_kinematics": "cfmest.motion.motion",
    "with_defaults": "cfmest.motion.motion",
    "read_storage": "cfmest.osim.storage",
    "Table": "cfmest.osim.storage",
    "write_mot": "cfmest.osim.frames",
    "write_sto": "cfmest.osim.frames",
    "data_path": "cfmest.data",
}

__all__ = ["CfmestError", "DataNotFoundError", "InputError", "ModelError", "__version__"]
__all__ += list(_EXPORTS)  # the lazily imported names


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cfmest' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # resolved once
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
