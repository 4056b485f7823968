"""Suite-wide test settings.

Hypothesis runs derandomized under CI (``CI`` set, as ``.ci/run`` does): the same examples
every run, so a property that fails for some inputs fails every time. Locally it explores
fresh examples; ``HYPOTHESIS_PROFILE=ci`` reproduces CI.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))
