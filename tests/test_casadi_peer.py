"""The CasADi peer of the benchmarks computes our objective: tests/casadi_peer_checks.py, in a process of its own.

OpenSim's wheel bundles its own libcasadi.so.3.7, of another build than the casadi package's: once
one of them is loaded, importing the other fails (undefined casadi symbols). The suite's workers
import opensim (tests/test_export_osim.py), so the CasADi checks (E and its gradient equal to ours
at random y, a changed weight or D-H length breaks the equality, the release time and speed) run
in a child pytest that imports casadi and never opensim. Skips when casadi (the optional extra
``casadi``) is absent.
"""

import importlib.util
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CHECKS = ROOT / "tests" / "casadi_peer_checks.py"
#: The checks the child must pass (every test of casadi_peer_checks.py).
N_CHECKS = 3


@pytest.mark.skipif(importlib.util.find_spec("casadi") is None,
                    reason="casadi not installed (optional extra 'casadi': pip install casadi)")
def test_casadi_rebuild_equals_ours_in_a_process_of_its_own():
    p = subprocess.run([sys.executable, "-m", "pytest", str(CHECKS), "-n", "0", "-p", "no:cacheprovider"],
                       cwd=ROOT, env=dict(os.environ), capture_output=True, text=True, timeout=600)
    tail = p.stdout[-3000:] + p.stderr[-2000:]
    assert p.returncode == 0, tail
    assert f"{N_CHECKS} passed" in p.stdout and "skipped" not in p.stdout, tail
