"""Interrupts and bounded waits of the jobs: SIGINT / SIGTERM, an unreachable coordinator, a platform JAX lacks.

The jobs run as real subprocesses (tests/job_env.py: XLA's quick compilation; the suite's compile
cache, tests/conftest.py). An interrupted run must end within a couple of seconds with ONE stderr
line naming what is saved and the command that resumes, exit 128 + the signal's number, and leave
the checkpoint of its last finished outer iteration, from which that command goes on.
"""

import os
import pathlib
import re
import shlex
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from job_env import quick_compile_env

from jaxpitch.jobs import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: tests/test_faults.py's kill test's settings (the suite's compile cache serves both): 3 outer iterations,
#: none converges; an outer iteration takes ~1 s at XLA's -O0, so a signal sent on reading a progress
#: line lands inside the next one.
SWEEP_ARGS = ["--balls", "golf", "--ball", "medicine:1.0:0.10", "--n-basis", "4", "--max-iter", "100",
              "--max-outer", "3", "--no-animation"]
#: From the signal to the end of the process at most [s]: the deadline plus a margin for a loaded machine.
LATENCY_S = cli.INTERRUPT_DEADLINE_S + 1.5


def _env(**extra):
    return quick_compile_env(JAXPITCH_CACHE_DIR=os.environ["JAXPITCH_CACHE_DIR"], PYTHONUNBUFFERED="1", **extra)


def _interrupt(command, sig, on):
    """Run ``command``, send ``sig`` when a stdout line starts with ``on``: (rc, stdout, stderr lines, s to exit)."""
    p = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    lines = []
    try:
        for line in p.stdout:
            lines.append(line)
            if line.strip().startswith(on):
                sent = time.monotonic()
                p.send_signal(sig)
                break
        else:
            pytest.fail(f"no line {on!r} in the job's output:\n{''.join(lines)}\n{p.stderr.read()[-3000:]}")
        rest, err = p.communicate(timeout=60)
        return p.returncode, "".join(lines) + rest, err.strip().splitlines(), time.monotonic() - sent
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def _one_interrupt_line(err, sig_name, checkpoint):
    """The stderr of an interrupted run: no traceback, one interrupt line naming the checkpoint; its resume command."""
    assert not any("Traceback" in ln for ln in err), "\n".join(err)
    said = [ln for ln in err if "interrupted" in ln]
    assert len(said) == 1 and said[0] == err[-1], "\n".join(err)
    line = said[0]
    assert line.startswith(f"sweep_balls: interrupted by {sig_name}: the last finished outer iteration is saved in "
                           f"{checkpoint}; resume with: "), line
    command = shlex.split(line.split("resume with: ", 1)[1])
    assert command[-1] == "--resume" and command.count("--resume") == 1, line
    return command


def _finished(checkpoint, announced):
    """The checkpoint's outer iterations per ball, checked: each ball's is a finished one, none before ``announced``.

    The devices' queue lets a ball run ahead of another (and a signal may land just after an iteration
    was saved), so a ball may be one iteration further; the resume line must say what the file holds.
    """
    with np.load(checkpoint) as f:
        k = f["k"].tolist()
    assert all(announced <= v <= announced + 1 for v in k), (k, announced)
    lo, hi = min(k), max(k)
    return f"{lo}-{hi} outer iterations done" if lo != hi else f"{hi} outer iteration(s) done"


@pytest.mark.xdist_group("main_job_runs")  # with tests/test_faults.py's kill test: the same programs (see there)
def test_sigint_then_sigterm_then_resume_to_the_end(tmp_path):
    out = tmp_path / "run"
    checkpoint = out / "checkpoint.npz"
    first = [sys.executable, "-m", "experiments.sweep_balls", *SWEEP_ARGS, "--out", str(out)]
    # Ctrl-C inside outer iteration 2: the checkpoint holds outer iteration 1 (a ball may have run ahead)
    rc, stdout, err, latency = _interrupt(first, signal.SIGINT, on="outer 1/3")
    assert rc == 130 and latency < LATENCY_S, (rc, latency, err)
    resume = _one_interrupt_line(err, "SIGINT", checkpoint)
    said = _finished(checkpoint, 1)
    # the printed command resumes; SIGTERM inside its next outer iteration keeps the one it announced
    rc, stdout, err, latency = _interrupt(resume, signal.SIGTERM, on="outer ")  # the resumed run's first iteration
    assert rc == 143 and latency < LATENCY_S, (rc, latency, err)
    assert "resuming from" in stdout and said in stdout, stdout
    assert _one_interrupt_line(err, "SIGTERM", checkpoint) == resume  # --resume given once, not twice
    announced = int(re.findall(r"outer (\d+)/3", stdout)[-1])
    said = _finished(checkpoint, announced)
    # the same command again goes on to the end: outputs written, exit 3 (no ball converges in 100 iterations)
    done = subprocess.run(resume, cwd=ROOT, capture_output=True, text=True, env=_env(), timeout=300)
    assert done.returncode in (0, 3), done.stderr[-3000:]
    assert "resuming from" in done.stdout and said in done.stdout, done.stdout
    assert (out / "table3.csv").exists() and not [p for p in out.iterdir() if ".tmp" in p.name]
    assert "Traceback" not in done.stderr


def test_sigint_restores_the_default_handler_and_reports_once(tmp_path, capsys):
    """In-process: the first SIGINT raises in the job, restores SIG_DFL (a second one kills), one line, 130."""
    before = {s: signal.getsignal(s) for s in cli.INTERRUPT_SIGNALS}
    seen = {}
    checkpoint = tmp_path / "checkpoint.npz"
    checkpoint.write_bytes(b"saved")

    def run(_args):
        cli.set_resume_hint(checkpoint)
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(10)  # the handler raises here
        except KeyboardInterrupt as e:
            seen.update({s: signal.getsignal(s) for s in cli.INTERRUPT_SIGNALS}, error=e)
            raise
        return 0

    t0 = time.monotonic()
    rc = cli.run_guarded("sweep_balls", run, None)
    assert rc == 130 and time.monotonic() - t0 < 2
    assert isinstance(seen["error"], cli.JobInterrupted) and seen["error"].signum == signal.SIGINT
    assert seen[signal.SIGINT] == signal.SIG_DFL and seen[signal.SIGTERM] == signal.SIG_DFL
    assert {s: signal.getsignal(s) for s in cli.INTERRUPT_SIGNALS} == before  # a caller's handlers come back
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0], err
    assert err[0].startswith(f"sweep_balls: interrupted by SIGINT: the last finished outer iteration is saved in "
                             f"{checkpoint}; resume with: "), err
    # SIGTERM, a job without a checkpoint: 143 and a line that says so
    rc = cli.run_guarded("reconstruct", lambda _a: (os.kill(os.getpid(), signal.SIGTERM), time.sleep(10)), None)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 143 and len(err) == 1 and err[0].startswith("reconstruct: interrupted by SIGTERM: nothing to resume")
    # past the deadline the watcher leaves a live caller (this test process) alone
    time.sleep(cli.INTERRUPT_DEADLINE_S + 0.3)


#: A job whose one compiled call runs for seconds: the main thread cannot take a signal until it returns.
STUCK_JOB = """
import sys, jax, jax.numpy as jnp
from jaxpitch.jobs import cli

def said(x):  # from inside the compiled call: the main thread is in it when the test reads the line
    print("computing", flush=True)

def body(x):
    jax.debug.callback(said, x)
    return jax.lax.fori_loop(0, 2_000_000_000, lambda i, y: y * 1.0000001 + 1e-9, x)

def run(_args):
    x = jnp.ones(())
    step = jax.jit(body).lower(x).compile()
    return int(step(x) > 0)

def main():
    return cli.run_guarded("stuck", run, None)

sys.exit(main())
"""


def test_a_job_stuck_in_a_compiled_call_still_ends_in_time_and_a_second_signal_at_once(tmp_path):
    job = tmp_path / "stuck.py"
    job.write_text(STUCK_JOB)
    procs = [subprocess.Popen([sys.executable, str(job)], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=_env()) for _ in range(2)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "computing", p.stderr.read()[-2000:]
        time.sleep(0.3)  # the printing callback has returned: the main thread is in the compiled loop
        sent = time.monotonic()
        for p in procs:
            p.send_signal(signal.SIGINT)
        time.sleep(0.2)
        procs[1].send_signal(signal.SIGINT)  # the second Ctrl-C
        ended = [None, None]
        while None in ended and time.monotonic() - sent < 30:
            for k, p in enumerate(procs):
                if ended[k] is None and p.poll() is not None:
                    ended[k] = time.monotonic() - sent
            time.sleep(0.01)
        for p in procs:
            _, err = p.communicate(timeout=30)
            lines = err.strip().splitlines()
            assert p.returncode == 130 and len(lines) == 1, err[-2000:]
            assert lines[0].startswith("stuck: interrupted by SIGINT: nothing to resume"), lines
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    # the first ends at the watcher's deadline, the second at once after the second signal
    assert cli.INTERRUPT_DEADLINE_S - 0.1 < ended[0] < LATENCY_S and ended[1] < 1.0, ended


#: A job whose compiled call runs Python host callbacks (as the inner BFGS progress lines do): a signal
#: the handler takes inside one reaches run_guarded as JAX's runtime error, and must still be an interrupt.
CALLBACK_JOB = """
import sys, time, jax, jax.numpy as jnp
from jaxpitch.jobs import cli

def tick(i):
    if int(i) == 0:
        print("computing", flush=True)
    time.sleep(0.02)

def body(x):
    return jax.lax.fori_loop(0, 5000, lambda i, y: (jax.debug.callback(tick, i, ordered=True), y + 1.0)[1], x)

def run(_args):
    return int(jax.jit(body)(jnp.zeros(())) > 0)

sys.exit(cli.run_guarded("ticking", run, None))
"""


def test_a_signal_taken_inside_a_host_callback_is_an_interrupt(tmp_path):
    job = tmp_path / "ticking.py"
    job.write_text(CALLBACK_JOB)
    p = subprocess.Popen([sys.executable, str(job)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=_env())
    try:
        assert p.stdout.readline().strip() == "computing", p.stderr.read()[-2000:]
        time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    lines = err.strip().splitlines()
    assert p.returncode == 143 and len(lines) == 1 and "Traceback" not in err, err[-3000:]
    assert lines[0].startswith("ticking: interrupted by SIGTERM: nothing to resume"), lines


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_coordinator_fails_in_one_line_within_the_timeout(tmp_path):
    port = _closed_port()
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "experiments.sweep_balls", "--processes", "2", "--coordinator",
                        f"127.0.0.1:{port}", "--process-id", "1", "--coordinator-timeout", "3", "--balls", "golf",
                        "--out", str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True, env=_env(),
                       timeout=60)
    took = time.monotonic() - t0
    err = p.stderr.strip().splitlines()
    assert p.returncode == cli.EXIT_BAD_INPUT and took < 15, (p.returncode, took, p.stderr[-2000:])
    assert len(err) == 1 and err[0].startswith(f"sweep_balls: error: --coordinator 127.0.0.1:{port}: no answer from "
                                               "process 0 within 3 s"), err


def test_a_coordinator_port_in_use_or_closed_is_named_before_jax_joins():
    """In-process, the checks before jax.distributed.initialize (whose timeout is an XLA fatal error)."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        with pytest.raises(ValueError, match=f"--coordinator 127.0.0.1:{port}: process 0 cannot listen on port {port}"):
            cli._check_coordinator_port(f"127.0.0.1:{port}", 0, time.monotonic() + 1, 1)
        cli._check_coordinator_port(f"127.0.0.1:{port}", 1, time.monotonic() + 1, 1)  # process 0 answers
    t0 = time.monotonic()
    with pytest.raises(ValueError, match="no answer from process 0 within 0.5 s"):
        cli._check_coordinator_port(f"127.0.0.1:{port}", 1, time.monotonic() + 0.5, 0.5)
    assert 0.5 <= time.monotonic() - t0 < 2


def test_a_platform_jax_cannot_start_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "experiments.sweep_balls", "--balls", "golf", "--out",
                        str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True,
                       env=_env(JAX_PLATFORMS="bogus"), timeout=60)
    err = p.stderr.strip().splitlines()
    assert p.returncode == cli.EXIT_BAD_INPUT and len(err) == 1, p.stderr[-2000:]
    assert err[0].startswith("sweep_balls: error: JAX_PLATFORMS='bogus': ") and "cpu" in err[0], err


@pytest.mark.parametrize("value", ["0", "-1", "nan", "soon"])
def test_bad_coordinator_timeout_is_one_line(tmp_path, capsys, value):
    from jaxpitch.jobs import sweep_balls

    with pytest.raises(SystemExit) as e:
        sweep_balls.parse_args(["--coordinator-timeout", value, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == cli.EXIT_BAD_INPUT and len(err) == 1 and "--coordinator-timeout" in err[0], err
