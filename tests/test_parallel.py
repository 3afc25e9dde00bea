"""The sweep in parallel (issue 16, item 3): the balls sharded over 2 CPU devices of one process, and over 2
processes on localhost (jax.distributed), each equal to the one-device run to 1e-9; the CLI's parallel options.

The device count is fixed when JAX starts, so every parallel run is a fresh subprocess (a small script that
sets up through the jobs' own helper, ``jaxpitch.jobs.cli.setup_parallel``, then calls ``run_sweep``). The
reference is ``run_sweep(devices=None)``, the one-device program, run in the 2-device process (the same
program as in a 1-device process: measured bitwise equal). Each subprocess pays JAX's import and the
compilation of the sweep step, so the sweep is tiny (3 balls: an odd count, so the ball axis is padded; 4
B-splines, 6 BFGS iterations, 2 outer iterations) and the subprocesses compile with
``--xla_backend_optimization_level=0`` (quicker to compile; every run compared here, the reference included,
uses the same flags, so the comparison is of the layouts, not of XLA's optimisations). With the jobs' own
flags the same comparisons were bitwise equal too (jaxpitch/sweep.py, "Parallel").
"""

import json
import os
import pathlib
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from job_env import quick_compile_env  # XLA's quick compilation (tests/job_env.py)

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: One xdist worker runs this module, so its module-scoped reference run is made once.
pytestmark = pytest.mark.xdist_group("parallel")
#: Agreement with the one-device run: |a - b| <= TOL * max(1, |b|) for every float field.
TOL = 1e-9
BALLS = ("golf", "tennis", "basketball")

WORKER = textwrap.dedent('''
    """Tiny sweep(s) after the jobs' parallel set-up; process 0 saves each run as <out>/<label>.npz."""
    import argparse, json, sys

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxpitch.jobs.compile_flags import prefer_fast_compile

    prefer_fast_compile()
    from jaxpitch.jobs.cli import setup_parallel

    spec = json.loads(sys.argv[1])
    par = setup_parallel(argparse.Namespace(**spec["parallel"]))  # before any computation
    if spec.get("cache"):  # a persistent compile cache of every program
        jax.config.update("jax_compilation_cache_dir", spec["cache"])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    import logging

    class Record(logging.Handler):  # how each device got its program (jaxpitch.sweep's debug lines)
        lines = []

        def emit(self, record):
            Record.lines.append(record.getMessage())

    logging.getLogger("jaxpitch.sweep").addHandler(Record())
    logging.getLogger("jaxpitch.sweep").setLevel(logging.DEBUG)
    import numpy as np
    from jaxpitch import bfgs
    from jaxpitch.balls import BALLS
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import OptimizeConfig
    from jaxpitch.sweep import run_sweep

    cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=4),
                         inner=bfgs.BFGSSettings(max_iter=6, gtol=0.0, gtol_value=1e-6), max_outer=2)
    arm, motion = default_arm(), default_motion()
    balls = {n: BALLS[n] for n in spec["balls"]}

    class Stop(Exception):
        pass

    def stop_after_first(line):
        if line.startswith("outer 1/"):
            raise Stop(line)

    def save(label, res):
        if par.is_main:
            np.savez(f"{spec['out']}/{label}.npz", names=np.asarray(res["names"]),
                     **{k: v for k, v in res.items() if k != "names"})

    for label, devices, out_dir in spec["runs"]:
        save(label, run_sweep(arm, motion, balls, cfg, progress=None, devices=devices, out_dir=out_dir))
    cached_lines = []
    if spec.get("cached"):  # again, the first device's program now read from the persistent cache
        import jaxpitch.sweep as sweep_module

        sweep_module._COMPILED.clear()
        jax.clear_caches()  # and JAX's own in-memory executables
        save("cached", run_sweep(arm, motion, balls, cfg, progress=cached_lines.append, devices=spec["cached"]))
    corrupt_lines, stored = [], {}
    if spec.get("corrupt"):  # the serialised copy kept beside the cache truncated: the others compile, it is removed
        import glob, os
        import jaxpitch.sweep as sweep_module

        kept = lambda: glob.glob(os.path.join(spec["cache"], sweep_module.STORED_STEP_PREFIX + "*"))  # noqa: E731
        stored["before"] = len(kept())
        for name in kept():
            with open(name, "r+b") as f:
                f.truncate(os.path.getsize(name) // 2)
        sweep_module._COMPILED.clear()
        jax.clear_caches()
        save("corrupt", run_sweep(arm, motion, balls, cfg, progress=corrupt_lines.append, devices=spec["corrupt"]))
        stored["after"] = len(kept())
    if spec.get("compile_each"):  # the fallback: each device compiles the program itself
        import jaxpitch.sweep as sweep_module

        sweep_module._COMPILED.clear()
        sweep_module._retargeted = lambda serialized, device: None
        save("each", run_sweep(arm, motion, balls, cfg, progress=None, devices=spec["compile_each"]))
    if spec.get("resume"):  # interrupted on one layout, resumed on another (the checkpoint is the gathered state)
        first, then, out_dir = spec["resume"]
        try:
            run_sweep(arm, motion, balls, cfg, progress=stop_after_first, devices=first, out_dir=out_dir)
        except Stop:
            pass
        save("resumed", run_sweep(arm, motion, balls, cfg, progress=None, devices=then, out_dir=out_dir, resume=True))
    print(json.dumps({"process": par.process, "processes": par.processes, "devices": par.devices,
                      "local": [str(d) for d in jax.local_devices()], "all": len(jax.devices()),
                      "loaded": [m for m in Record.lines if m.startswith("loaded the compiled")],
                      "not_loaded": [m for m in Record.lines if m.startswith("could not load")],
                      "cached_compile": [m for m in cached_lines if m.startswith("compiled")],
                      "corrupt_compile": [m for m in corrupt_lines if m.startswith("compiled")], "stored": stored}))
''')


def _env():
    return quick_compile_env(PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def _worker(tmp_path, spec):
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    return [sys.executable, str(script), json.dumps({"balls": list(BALLS), "out": str(tmp_path), **spec})]


def _load(path):
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def assert_same(got, ref, what):
    assert list(got["names"]) == list(ref["names"]) == list(BALLS), what
    for k, r in ref.items():
        g = got[k]
        assert g.shape == r.shape, (what, k)
        if r.dtype.kind == "f":
            both_nan = np.isnan(g) & np.isnan(r)
            err = np.where(both_nan, 0.0, np.abs(g - r) / np.maximum(1.0, np.abs(r)))
            assert np.all(err <= TOL), f"{what}: {k} differs by {np.nanmax(err):.3g} (relative) from one device"
        else:
            np.testing.assert_array_equal(g, r, err_msg=f"{what}: {k}")


@pytest.fixture(scope="module")
def two_devices(tmp_path_factory):
    """One process with 2 CPU devices and a persistent compile cache: the one-device program (reference), the balls
    over 2 devices (XLA compiles once, the executable is loaded onto the second device), the same again with the
    first device's program read from the cache (the second's loaded from the copy kept beside the cache), again with
    that copy truncated, with each device compiling, and a run interrupted on 2 devices and resumed on one."""
    tmp = tmp_path_factory.mktemp("two_devices")
    spec = {"parallel": {"devices": 2, "processes": None, "coordinator": None, "process_id": None},
            "runs": [["one", None, None], ["two", 2, None]], "compile_each": 2, "resume": [2, None, str(tmp)],
            "cache": str(tmp / "xla"), "cached": 2, "corrupt": 2}
    p = subprocess.run(_worker(tmp, spec), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    info = json.loads(p.stdout.strip().splitlines()[-1])
    return tmp, info


def test_two_cpu_devices_equal_one_device(two_devices):
    tmp, info = two_devices
    assert info["devices"] == 2 and len(info["local"]) == 2  # setup_parallel made 2 CPU devices
    ref = _load(tmp / "one.npz")
    assert set(ref["status"].tolist()) != {-1} and np.all(ref["iterations"] > 0)  # the runs did work
    assert not np.allclose(ref["q"][0], ref["q"][2])  # the balls really differ (a wrong gather would show)
    assert_same(_load(tmp / "two.npz"), ref, "3 balls over 2 devices")
    # XLA compiled the step once: the second device ran that executable, loaded onto it (jaxpitch.sweep._retargeted);
    # in the run from the persistent cache it was loaded again, from the copy the first compile kept beside the cache
    # (the cached executable itself fails to run once serialised again: "Function ..._kernel not found")
    assert len(info["loaded"]) == 2, info
    assert len(info["not_loaded"]) == 1 and "truncated" in info["not_loaded"][0], info  # the truncated copy's, below
    assert all(f"onto {info['local'][1]} " in line for line in info["loaded"]), info
    assert_same(_load(tmp / "each.npz"), ref, "3 balls over 2 devices, each device compiling the step")
    assert len(info["cached_compile"]) == 1 and "from the persistent compile cache)" in info["cached_compile"][0]
    assert "of 2 from" not in info["cached_compile"][0], info  # nothing compiled: one program read, one loaded
    assert_same(_load(tmp / "cached.npz"), ref, "3 balls over 2 devices, the program from the compile cache")
    # the kept copy truncated: it is removed and the second device compiles its program (equal results)
    assert info["stored"] == {"before": 1, "after": 0}, info
    assert len(info["corrupt_compile"]) == 1 and "1 of 2 from the persistent compile cache" in info["corrupt_compile"][0]
    assert_same(_load(tmp / "corrupt.npz"), ref, "3 balls over 2 devices, the kept copy truncated")


def test_an_executable_that_cannot_be_moved_is_compiled_instead():
    """_retargeted answers None (compile instead) for anything it cannot load onto a device."""
    import jax

    from jaxpitch.sweep import _retargeted

    assert _retargeted(object(), jax.devices()[0]) is None


def test_a_checkpoint_resumes_on_another_device_count(two_devices):
    tmp, _ = two_devices
    assert_same(_load(tmp / "resumed.npz"), _load(tmp / "one.npz"), "interrupted on 2 devices, resumed on 1")


def _free_port():
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_equal_one_device(two_devices, tmp_path):
    """2 processes on localhost (1 CPU device each): process 0's gathered result equals the one-device run."""
    ref_dir, _ = two_devices
    coordinator = f"localhost:{_free_port()}"
    procs = []
    for k in (0, 1):
        spec = {"parallel": {"devices": 1, "processes": 2, "coordinator": coordinator, "process_id": k},
                "runs": [["multi", 1, str(tmp_path)]]}
        procs.append(subprocess.Popen(_worker(tmp_path, spec), cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    outs = []
    try:
        for p in procs:
            outs.append(p.communicate(timeout=300))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    infos = [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]
    assert [(i["process"], i["processes"], len(i["local"]), i["all"]) for i in infos] == [(0, 2, 1, 2), (1, 2, 1, 2)]
    assert_same(_load(tmp_path / "multi.npz"), _load(ref_dir / "one.npz"), "3 balls over 2 processes")
    # process 0 alone wrote: the checkpoint (the gathered state of all 3 balls) and nothing else of the others'
    with np.load(tmp_path / "checkpoint.npz") as f:
        assert f["q"].shape[0] == len(BALLS)
    assert sorted(os.listdir(tmp_path)) == ["checkpoint.npz", "multi.npz", "worker.py"]


# ------------------------------------------------------------------------------ the CLI's options
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "experiments.sweep_balls", *map(str, args)], cwd=ROOT,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"}, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args, needle", [
    (["--devices", "0"], "--devices: expected a positive integer or 'all', got 0"),
    (["--devices", "two"], "--devices: expected a positive integer or 'all'"),
    (["--processes", "2", "--process-id", "0"], "--processes 2: needs --coordinator HOST:PORT"),
    (["--processes", "2", "--coordinator", "localhost:1234"], "--processes 2: needs --process-id K"),
    (["--coordinator", "localhost:1234"], "--coordinator: only applies to a run of several processes"),
    (["--processes", "2", "--coordinator", "nowhere", "--process-id", "0"], "--coordinator: expected HOST:PORT"),
    (["--processes", "2", "--coordinator", "localhost:1", "--process-id", "2"], "--process-id: expected 0 .. 1"),
])
def test_bad_parallel_options_are_one_line_errors(tmp_path, capsys, monkeypatch, args, needle):
    """In-process through the job's main (these fail before JAX starts): one line, exit status 2."""
    import warnings

    from jaxpitch.jobs import sweep_balls

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # main() installs a one-line printer
    monkeypatch.delenv("JAX_COORDINATOR_ADDRESS", raising=False)
    try:
        rc = sweep_balls.main([*args, "--out", str(tmp_path / "out"), "--no-compile-cache"])
    except SystemExit as e:  # argparse's errors
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and err.startswith("sweep_balls: error: ") and needle in err, err


def test_more_devices_than_cores_is_a_one_line_error(tmp_path):
    """Through the real CLI in a fresh process (the device count is set before JAX starts)."""
    from jaxpitch.jobs.cli import cpu_cores

    n = cpu_cores() + 1
    p = _cli("--devices", n, "--balls", "golf", "--quick", "--no-animation", "--out", tmp_path / "out",
             "--no-compile-cache")
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sweep_balls: error: --devices {n}: only "), p.stderr
    assert "device(s) available" in lines[0] and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()  # nothing was made


def test_the_queue_runs_the_costliest_ball_first_and_waits_at_no_barrier(tmp_path, monkeypatch):
    """sweep._run_queue with a stand-in step (each ball's cost and chain of outer iterations scripted): every ball
    runs its chain, unstarted balls go first, then the most evaluations in the last outer iteration (LPT), a ball
    runs ahead of the others (no barrier), and a progress line and a checkpoint come once per finished outer
    iteration, k increasing; each task's block is 2 entries, the second a finished copy left unchanged."""
    import jax
    import jax.numpy as jnp

    import jaxpitch.sweep as sweep
    from jaxpitch import bfgs
    from jaxpitch.balls import BALLS, stack_balls
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import RUNNING, OptimizeConfig, Status, outer_init, state_from_arrays

    names = ["golf", "tennis", "basketball", "baseball"]
    chains = {0: [1, 1], 1: [1, 1, 1], 2: [5, 9, 9, 9], 3: [2, 1]}  # evaluations of each outer iteration
    cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=4), inner=bfgs.BFGSSettings(max_iter=2), max_outer=4)
    arm, motion = default_arm(), default_motion()
    stacked = stack_balls([BALLS[n] for n in names])
    host = jax.device_get(jax.vmap(lambda b: outer_init(arm, motion, b, cfg))(stacked))
    masses = np.asarray(stacked.mass).tolist()
    dispatched, blocks = [], []

    def fake_step(arm_d, t_d, st, bl):
        st = jax.tree.map(lambda x: np.array(x), st)
        blocks.append((len(st.status), np.asarray(st.status).tolist()))
        for j, m in enumerate(np.asarray(bl.mass).tolist()):
            if st.status[j] != RUNNING:
                continue
            b, k = masses.index(m), int(st.k[j])
            dispatched.append((b, k))
            st.evaluations[j, k] = chains[b][k]
            st.k[j] = k + 1
            st.status[j] = Status.CONVERGED if k + 1 == len(chains[b]) else RUNNING
        return jax.tree.map(jnp.asarray, st)

    monkeypatch.setattr(sweep, "_compiled_steps", lambda per_device, *a, **kw: [fake_step] * len(per_device))
    lines = []
    dev = jax.devices()[0]
    path = str(tmp_path / "checkpoint.npz")
    out = sweep._run_queue(arm, motion, stacked, host, [dev, dev], cfg, 1, None, lambda _l: None, lines.append,
                           path, "key", names)
    assert [int(k) for k in out.k] == [len(chains[b]) for b in range(4)] and set(out.status.tolist()) == {0}
    for b in range(4):
        assert out.evaluations[b, : len(chains[b])].tolist() == chains[b]
    assert all(n == 2 and s[1] == sweep._PAD_STATUS for n, s in blocks)  # batch 1: the ball and a finished copy
    assert dispatched[:4] == [(0, 0), (1, 0), (2, 0), (3, 0)]  # unstarted first, in order
    assert dispatched[4] == (2, 1)  # then the costliest last outer iteration (5 evaluations)
    assert dispatched.index((2, 2)) < dispatched.index((1, 1))  # ran ahead: no barrier after outer iteration 1
    ks = [int(ln.split("/")[0].split()[1]) for ln in lines]
    assert ks == sorted(set(ks)) and ks[-1] == 4 and lines[-1].startswith("outer 4/4: 4/4 done (4 converged)")
    with np.load(path) as f:  # the last checkpoint is the finished state
        saved = state_from_arrays({k: f[k] for k in f.files}, host)
    assert [int(k) for k in saved.k] == [int(k) for k in out.k]

    # vmapped groups (batch 3): one group of 3 per task, finished copies only where fewer balls were left
    blocks.clear()
    out = sweep._run_queue(arm, motion, stacked, host, [dev, dev], cfg, 3, None, lambda _l: None, None, None, "key",
                           names)
    assert [int(k) for k in out.k] == [len(chains[b]) for b in range(4)]
    assert all(n == 3 for n, _ in blocks) and blocks[0][1] == [RUNNING] * 3
    assert blocks[1][1] == [RUNNING, sweep._PAD_STATUS, sweep._PAD_STATUS]  # the fourth ball alone on the other device


def test_the_queues_order():
    """_priority: a ball not yet started before any other, then more evaluations in the last outer iteration first."""
    from types import SimpleNamespace

    from jaxpitch.sweep import _priority

    host = SimpleNamespace(k=np.array([0, 1, 2, 1]), evaluations=np.array([[-1, -1], [30, -1], [5, 40], [7, -1]]))
    assert sorted(range(4), key=lambda b: (_priority(host, b), b)) == [0, 2, 1, 3]
