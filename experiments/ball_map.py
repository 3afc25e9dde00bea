"""``python -m experiments.ball_map``: the group of a ball over a mass x radius grid, from a checkout.

The job is :mod:`jaxpitch.jobs.ball_map` (installed from a wheel: the console script
``jaxpitch-ball-map``); this launcher only runs it.
"""

import sys

from jaxpitch.jobs.ball_map import main

if __name__ == "__main__":
    sys.exit(main())
