"""``python -m experiments.sweep_balls``: the main job: the 8-ball sweep, from a checkout.

The job is :mod:`jaxpitch.jobs.sweep_balls` (installed from a wheel: the console script
``jaxpitch-sweep``); this launcher only runs it.
"""

import sys

from jaxpitch.jobs.sweep_balls import main

if __name__ == "__main__":
    sys.exit(main())
