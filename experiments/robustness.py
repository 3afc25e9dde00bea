"""``python -m experiments.robustness``: the grouping-robustness study, from a checkout.

The job is :mod:`jaxpitch.jobs.robustness` (installed from a wheel: the console script
``jaxpitch-robustness``); this launcher only runs it.
"""

import sys

from jaxpitch.jobs.robustness import main

if __name__ == "__main__":
    sys.exit(main())
