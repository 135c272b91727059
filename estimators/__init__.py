"""Estimators of the test-mass mass centre and spin (paper Sec. VII)."""
