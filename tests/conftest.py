"""Settings of the whole test suite.

Hypothesis's default deadline (200 ms per example) makes a verdict depend on the machine's load and on
what the first example pays for (numba is loaded, and a compiled function built, on first use): off.
"""

from hypothesis import settings

settings.register_profile("pbrlab", deadline=None)
settings.load_profile("pbrlab")
