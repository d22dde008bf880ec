"""A motion: filters and splines (:mod:`.kinematics`), a motion file to Pinocchio states
(:mod:`.motion`), encoders and IMUs to states (:mod:`.sensors`)."""

_NAMES = {"motion_kinematics": "motion", "MotionState": "motion", "with_defaults": "motion", "FilterSpec": "kinematics"}


def __getattr__(name: str):  # ``from cfmest.motion import motion_kinematics`` as before the package
    if name in _NAMES:
        import importlib

        return getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(f"module 'cfmest.motion' has no attribute {name!r}")
