"""The command-line jobs: the ball sweep, the grouping-robustness study, the capture import, DLT reconstruction.

Entry points, not library code: each module enables float64 (``jax_enable_x64``) when
imported, as every entry point does. From a checkout run them as ``python -m
experiments.sweep_balls`` (``experiments/`` holds thin launchers); from an installed wheel
as the console scripts ``jaxpitch-sweep``, ``jaxpitch-robustness`` and
``jaxpitch-import-capture``, ``jaxpitch-reconstruct``. Everything they compute and write is in the library
(:mod:`jaxpitch.sweep`, :mod:`jaxpitch.report`, :mod:`jaxpitch.capture`); they keep the
argument parsing, the progress lines and the exit statuses (:mod:`jaxpitch.jobs.cli`).
"""
