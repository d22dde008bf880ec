"""The multibody model: Pinocchio model of an OpenSim model (:mod:`.model`), the conversion to URDF
(:mod:`.convert`), the coordinate map (:mod:`.coordinates`), the feet (:mod:`.feet`), the generic human
(:mod:`.human`) and exoskeleton specs (:mod:`.exo`)."""
