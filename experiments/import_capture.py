"""``python -m experiments.import_capture``: a motion-capture import with its fit report, from a checkout.

The job is :mod:`jaxpitch.jobs.import_capture` (installed from a wheel: the console script
``jaxpitch-import-capture``); this launcher only runs it.
"""

import sys

from jaxpitch.jobs.import_capture import main

if __name__ == "__main__":
    sys.exit(main())
