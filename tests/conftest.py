"""Test-session settings: the hypothesis profile.

With ``CI`` set (as CI's runner sets it), property tests are derandomized (the same examples on
every run, so a failure reproduces), keep no example database, and have no deadline (the machine
is shared with the other test worker). ``HYPOTHESIS_PROFILE`` picks a profile by name.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))
