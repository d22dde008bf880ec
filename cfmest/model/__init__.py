"""The multibody model: Pinocchio model of an OpenSim model (:mod:`.model`), the conversion to URDF
(:mod:`.convert`), the coordinate map (:mod:`.coordinates`), the feet (:mod:`.feet`), the generic human
(:mod:`.human`) and exoskeleton specs (:mod:`.exo`)."""


def __getattr__(name: str):  # ``from cfmest.model import Model`` as before the package (resolved on first use)
    if name == "Model":
        from .model import Model

        return Model
    raise AttributeError(f"module 'cfmest.model' has no attribute {name!r}")
