"""The application: the command line (:mod:`.cli`), the end-to-end job (:mod:`.pipeline`), its checks
(:mod:`.plausibility`, :mod:`.flags`), reports (:mod:`.metrics`, :mod:`.plots`), the method comparison
(:mod:`.compare`), inverse dynamics with measured loads (:mod:`.inverse_dynamics`) and the demo."""
