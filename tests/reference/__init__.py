"""The method in NumPy, vectorised over candidates and frames: the test oracles the compiled kernel
(cfmest.method: central_axis, support, ddcs, energy, moments, solve; the one run-time implementation) is held to (tests/test_kernel.py)."""
