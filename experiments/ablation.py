"""``python -m experiments.ablation``: the ablation study (single changes against the default), from a checkout.

The job is :mod:`jaxpitch.jobs.ablation`; this launcher only runs it.
"""

import sys

from jaxpitch.jobs.ablation import main

if __name__ == "__main__":
    sys.exit(main())
