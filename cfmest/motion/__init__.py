"""A motion: filters and splines (:mod:`.kinematics`), a motion file to Pinocchio states
(:mod:`.motion`), encoders and IMUs to states (:mod:`.sensors`)."""
