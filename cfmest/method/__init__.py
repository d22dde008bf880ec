"""The method (Li et al. 2023), one module per step of docs/method.md: the total wrench and inverse
dynamics (:mod:`.dynamics`, §1), and compiled, the one run-time implementation: the central axis
(:mod:`.central_axis`, §2), the support state (:mod:`.support`, §3), the DDCS (:mod:`.ddcs`, §4), the
minimum energy (:mod:`.energy`, §5), the joint moments (:mod:`.moments`, §6), each foot's contact region
(:mod:`.contact`, §8) and continuity through double support (:mod:`.phases`, §9), over 3-vectors
(:mod:`.vec3`); the frame loops and their named inputs and outputs (:mod:`.solve`); the
:class:`~.estimator.Estimator` that feeds them, the energy weights (:mod:`.weights`), their calibration
(:mod:`.calibrate`, §7) and a sensor log streamed through an observer and the estimator
(:mod:`.replay`)."""
