"""``python -m experiments.reconstruct``: joint centres from digitised video (DLT), from a checkout.

The job is :mod:`jaxpitch.jobs.reconstruct` (installed from a wheel: the console script
``jaxpitch-reconstruct``); this launcher only runs it.
"""

import sys

from jaxpitch.jobs.reconstruct import main

if __name__ == "__main__":
    sys.exit(main())
