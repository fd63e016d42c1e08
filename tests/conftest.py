"""Every hypothesis test draws the same examples on every run and machine (derandomize),
so that a failure in CI is the failure you get at home; a test's own ``@settings`` still
sets its example count."""

from hypothesis import settings

settings.register_profile("rangecover", derandomize=True, database=None)
settings.load_profile("rangecover")
