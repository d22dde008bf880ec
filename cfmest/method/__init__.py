"""The method (Li et al. 2023): total wrench and inverse dynamics (:mod:`.dynamics`), the compiled
per-frame steps (:mod:`.kernel`, the one run-time implementation), the :class:`~.estimator.Estimator`
that feeds it, the energy weights (:mod:`.weights`) and their calibration (:mod:`.calibrate`)."""
