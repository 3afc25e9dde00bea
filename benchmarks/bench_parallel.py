"""The sweep and the objective with the ball axis over devices (issue 16, item 4's parallel targets).

    python -m benchmarks.bench_parallel [--devices 1 2] [--repeats 3] [--batches 1 8 64] [--quick]
                                        [--only sweep,objective,map]

1. **Sweep**: the 8-ball sweep (``jaxpitch.sweep.run_sweep``, the default ``OptimizeConfig``, as the
   main job) on 1 and on 2 devices, each in a fresh subprocess (the device count is fixed when JAX
   starts; on a CPU one device per core), the device counts interleaved, ``--repeats`` times each.
   Compile time apart (the sweep's own compile lines), the optimisation after it timed alone; the
   statuses and the largest motion difference from the one-device run are recorded.
2. **Objective value + gradient** per ball at batch 1, 8 and 64 (the Table 2 balls repeated), in one
   subprocess with every device, for these layouts of the ball axis:
   ``vmap`` (one device, the ball axis a leading batch axis: one vectorised program),
   ``map`` (one device, ``lax.map``: one ball after another in one program),
   ``blocks_map`` (what ``run_sweep(devices=n)`` does: one block per device, each device running the
   one-device ``map`` program on its block, all dispatched before any is waited for),
   ``sharded_map`` / ``sharded_vmap`` (the ball axis sharded over every device with ``jax.shard_map``,
   each device mapping / vmapping its contiguous block). Batch 1 is the unbatched function.
   Compile apart (``benchmarks.timing.measure``'s first call), warm-up, then every case timed in interleaved
   rounds (``block_until_ready``), medians.
3. **The ball map** (``--only map``, not in the default sections: minutes): the default 8 x 8 map of one
   initial motion (``python -m experiments.ball_map --initial-motions default --devices N``, the job as a
   user runs it) on the largest device count, cold (a fresh compile cache), once: wall time end to end,
   the job's compile and optimisation lines, the statuses, the child's peak RSS (``os.wait4``).

Prints a table and writes ``benchmarks/results/parallel.json`` atomically (``--out``). Nothing here is
asserted; the machine is shared and noisy: read the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_OUT = os.path.join(ROOT, "benchmarks", "results", "parallel.json")
SCHEMA = 1
LAYOUTS = ("vmap", "map", "blocks_map", "sharded_map", "sharded_vmap")


def _start_jax(devices: int):
    """The entry point's set-up: float64, the jobs' XLA flags, ``devices`` CPU devices (before any computation)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxpitch.jobs.compile_flags import prefer_fast_compile

    prefer_fast_compile()
    jax.config.update("jax_num_cpu_devices", devices)
    return jax


# ------------------------------------------------------------------------------ children (fresh processes)
def child_sweep(devices: int, quick: bool, cache: str | None = None) -> dict:
    """One 8-ball sweep on ``devices`` devices: compile and run times, statuses, the motions.

    cache: a persistent compile cache folder (as the jobs' ``--compile-cache``), or None for none. The
    parent gives the cold run an empty folder and then a warm run the folder the cold run filled.
    """
    jax = _start_jax(devices)
    if cache:
        from jaxpitch.jobs.sweep_balls import setup_compile_cache

        if not setup_compile_cache(cache):
            raise RuntimeError(f"compile cache {cache}: not usable")
    import numpy as np

    from benchmarks.timing import machine
    from jaxpitch.balls import BALLS
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.optimize import OptimizeConfig
    from jaxpitch.sweep import run_sweep

    cfg = OptimizeConfig()
    if quick:
        from jaxpitch import bfgs
        from jaxpitch.objective import ObjectiveSettings

        cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=6),
                             inner=bfgs.BFGSSettings(max_iter=60, gtol=0.0, gtol_value=1e-6), max_outer=2)
    marks = {}

    def progress(line):
        if line.startswith("compiling the optimiser"):
            marks["compiling"] = time.perf_counter()
        elif line.startswith("compiled the optimiser"):
            marks["compiled"] = time.perf_counter()

    arm, motion = default_arm(), default_motion()
    t0 = time.perf_counter()
    res = run_sweep(arm, motion, dict(BALLS), cfg, progress=progress, devices=None if devices == 1 else devices)
    t1 = time.perf_counter()
    return {"devices": devices, "device_list": [str(d) for d in jax.local_devices()], "machine": machine(),
            "cache": bool(cache), "total_s": t1 - t0, "compile_s": marks["compiled"] - marks["compiling"], "run_s": t1 - marks["compiled"],
            "status": res["status"].tolist(), "iterations": np.sum(np.maximum(res["iterations"], 0), axis=1).tolist(),
            "evaluations_per_outer": np.maximum(res["evaluations"], 0).tolist(),
            "q": res["q"].tolist()}


def child_objective(devices: int, batches, repeats: int) -> dict:
    """Per-ball value + gradient at each batch for each layout, on ``devices`` devices."""
    jax = _start_jax(devices)
    import functools

    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    from benchmarks import bench_scaling as bs
    from benchmarks.timing import machine, measure, stats_of

    mesh = Mesh(jax.local_devices(), ("balls",))
    vg = jax.value_and_grad(bs._loss)

    def local(kind):
        if kind == "vmap":
            return jax.vmap(vg)
        return lambda ys, args: jax.lax.map(lambda ya: vg(*ya), (ys, args))

    fns = {"vmap": jax.jit(local("vmap")), "map": jax.jit(local("map"))}
    for kind in ("map", "vmap"):
        fns[f"sharded_{kind}"] = jax.jit(jax.shard_map(local(kind), mesh=mesh, in_specs=(P("balls"), P("balls")),
                                                       out_specs=P("balls"), check_vma=False))
    args = bs.setup_args(bs.BALL_NAMES)
    out = {"devices": len(mesh.devices), "device_list": [str(d) for d in mesh.devices.flat], "machine": machine(),
           "figures": {}}
    n_dev = len(mesh.devices)
    cases = {"batch_1": (1, "unbatched", bs.value_and_grad_1, (bs.sample_y(args[0]), args[0]))}
    for b in batches:
        if b == 1:
            continue
        ys, stacked = bs.batch_inputs(args, b)
        for layout in LAYOUTS:
            if not layout.startswith(("vmap", "map")) and b % n_dev:
                continue
            fn = fns.get(layout)
            if layout.startswith("sharded"):
                put = functools.partial(jax.device_put, device=NamedSharding(mesh, P("balls")))
                inputs = (put(ys), jax.tree.map(put, stacked))
            elif layout == "blocks_map":  # what run_sweep does: each device the one-device program on its block
                k = b // n_dev
                part = lambda x, i: x[i * k:(i + 1) * k]  # noqa: E731
                inputs = ([jax.device_put((part(ys, i), jax.tree.map(lambda x: part(x, i), stacked)), d)  # noqa: B023
                           for i, d in enumerate(mesh.devices.flat)],)
                fn = lambda blocks: [fns["map"](*blk) for blk in blocks]  # noqa: E731 - dispatched, then waited for
            else:
                inputs = (ys, stacked)
            cases[f"batch_{b}_{layout}"] = (b, layout, fn, inputs)
    # compile (first call) and warm up every case, then time them in interleaved rounds: the machine's
    # drift (other users of the cores) hits every layout alike; medians over the rounds
    compile_s, times = {}, {name: [] for name in cases}
    for name, (b, _, fn, inputs) in cases.items():
        compile_s[name] = measure(fn, *inputs, repeats=1, warmup=2)["compile_s"]
    rounds = max(3, repeats // 3)
    for _ in range(rounds):
        for name, (b, _, fn, inputs) in cases.items():
            for _ in range(max(1, 64 // b)):  # about the same time per case and round
                t0 = time.perf_counter()
                jax.block_until_ready(fn(*inputs))
                times[name].append(time.perf_counter() - t0)
    for name, (b, layout, _, _) in cases.items():
        st = {"compile_s": compile_s[name], **stats_of(times[name])}
        out["figures"][name] = {**st, "balls": b, "layout": layout, "per_ball_s": st["median_s"] / b}
    return out


# ------------------------------------------------------------------------------ the parent
def _spawn(args: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "out.json")
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": ROOT}
        p = subprocess.run([sys.executable, "-m", "benchmarks.bench_parallel", *args, "--child-out", path], cwd=ROOT,
                           env=env, capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"child {' '.join(args)} failed:\n{p.stderr[-4000:]}")
        with open(path) as f:
            return json.load(f)


def run(devices=(1, 2), repeats: int = 3, batches=(1, 8, 64), obj_repeats: int = 30, quick: bool = False,
        sections=("sweep", "objective"), log=print) -> dict:
    """Both sections, each child a fresh process; returns the report."""
    import numpy as np

    from benchmarks.timing import stats_of

    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    t_start = time.perf_counter()
    report = {"schema": SCHEMA, "started": started, "quick": quick, "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "sections": {}}
    if "sweep" in sections:
        runs = {n: [] for n in devices}
        warm = {n: [] for n in devices}
        for r in range(repeats):  # interleaved: the machine's drift hits every device count alike
            for n in devices:
                with tempfile.TemporaryDirectory() as cache:  # cold: an empty cache, as a user's first run
                    for kind, store in (("cold", runs[n]), ("warm", warm[n])):  # warm: the cache the cold run filled
                        log(f"[bench_parallel] sweep on {n} device(s), {kind}, repeat {r + 1}/{repeats} ...")
                        store.append(_spawn(["--child", "sweep", "--devices", str(n), "--cache", cache]
                                            + (["--quick"] if quick else [])))
                        log(f"  total {store[-1]['total_s']:.1f} s (compile {store[-1]['compile_s']:.1f} s, "
                            f"run {store[-1]['run_s']:.1f} s)")
        ref_q = np.asarray(runs[devices[0]][0]["q"])

        def figure(n, rs, q_diff, **extra):  # one device count's cold or warm runs
            return {"devices": n, "device_list": rs[0]["device_list"], "device": rs[0]["machine"]["device"],
                    **{part: stats_of([x[f"{part}_s"] for x in rs]) for part in ("total", "compile", "run")},
                    "status": rs[0]["status"], "iterations": rs[0]["iterations"], "max_abs_q_diff_vs_first": q_diff,
                    **extra}

        figs = {}
        for n, rs in runs.items():
            q_diff = max(float(np.max(np.abs(np.asarray(x["q"]) - ref_q))) for x in rs + warm[n])
            figs[f"sweep_{n}_devices"] = figure(n, rs, q_diff)
            figs[f"sweep_{n}_devices_warm"] = figure(
                n, warm[n], q_diff, note="a fresh process reading the persistent compile cache its cold run filled")
        base = figs[f"sweep_{devices[0]}_devices"]
        derived = {}
        ev = np.asarray(runs[devices[0]][0]["evaluations_per_outer"])  # (balls, outer): the work, ball by ball
        for n in devices[1:]:  # the best speedup n devices allow with this work (load balance)
            pad = -(-len(ev) // n) * n - len(ev)
            padded = np.concatenate([ev, np.zeros((pad, ev.shape[1]))])
            blocks = np.stack([padded[d::n].sum(axis=0) for d in range(n)])  # (device, outer): dealt round-robin
            derived[f"barrier_bound_{n}_devices"] = float(ev.sum() / blocks.max(axis=0).sum())  # a barrier per outer
            # any schedule: no better than n devices all busy, nor than the longest ball's chain of outer iterations
            derived[f"balance_bound_{n}_devices"] = float(ev.sum() / max(ev.sum() / n, ev.sum(axis=1).max()))
        for n in devices[1:]:
            f = figs[f"sweep_{n}_devices"]
            derived[f"speedup_run_{n}_vs_{devices[0]}"] = base["run"]["median_s"] / f["run"]["median_s"]
            derived[f"speedup_total_{n}_vs_{devices[0]}"] = base["total"]["median_s"] / f["total"]["median_s"]
        report["sections"]["sweep"] = {"figures": figs, "derived": derived, "machine": runs[devices[0]][0]["machine"]}
        report["goals"] = sweep_goals(figs, derived, max(devices))
    if "objective" in sections:
        n = max(devices)
        log(f"[bench_parallel] objective value + gradient per ball on {n} device(s), batches {list(batches)} ...")
        o = _spawn(["--child", "objective", "--devices", str(n), "--batches", *map(str, batches),
                    "--repeats", str(obj_repeats)])
        one = o["figures"]["batch_1"]["per_ball_s"]
        derived = {f"per_ball_ratio_{k[len('batch_'):]}_vs_1": f["per_ball_s"] / one for k, f in o["figures"].items()
                   if k != "batch_1"}
        report["sections"]["objective"] = {"figures": o["figures"], "derived": derived, "machine": o["machine"],
                                           "devices": o["devices"], "device_list": o["device_list"]}
    if "map" in sections:
        n = max(devices)
        log(f"[bench_parallel] the default 64-ball map on {n} device(s), cold ...")
        report["sections"]["map"] = map_run(n)
        f = report["sections"]["map"]
        log(f"  {f['total_s']:.1f} s, {f['statuses']}, peak RSS {f['peak_rss_mb']:.0f} MB")
    report["wall_s"] = time.perf_counter() - t_start
    return report


#: Issue 17's sweep targets (2 cores): cold end to end, warm end to end, the cold compile [s]; issue 16's speedup.
SWEEP_GOALS = (("cold 8-ball sweep to convergence, compile included (issue 17)", "", "total", 15.0),
               ("warm 8-ball sweep (the persistent compile cache filled; issue 17)", "_warm", "total", 6.0),
               ("the sweep's cold compile (issue 17)", "", "compile", 3.0))
SPEEDUP_GOAL = 1.7


def sweep_goals(figs: dict, derived: dict, n: int) -> list:
    """Every sweep goal as a ratio (measured / target), from this run's medians on ``n`` devices."""
    goals = []
    for text, suffix, part, target in SWEEP_GOALS:
        f = figs.get(f"sweep_{n}_devices{suffix}")
        if f is None:
            continue
        m = f[part]["median_s"]
        goals.append(dict(goal=f"{text}, {n} devices <= {target:g} s", measured=m, target=target, ratio=m / target,
                          met=bool(m <= target), unit="s"))
    sp = derived.get(f"speedup_total_{n}_vs_1")
    if sp is not None:
        goals.append(dict(goal=f"sweep {n} devices vs 1, end to end, >= {SPEEDUP_GOAL:g} x (issue 16)", measured=sp,
                          target=SPEEDUP_GOAL, ratio=sp / SPEEDUP_GOAL, met=bool(sp >= SPEEDUP_GOAL), unit="x"))
    return goals


def map_run(devices: int) -> dict:
    """``python -m experiments.ball_map --initial-motions default --devices N`` cold: time, statuses, peak RSS."""
    import csv

    from benchmarks.timing import machine

    with tempfile.TemporaryDirectory() as d:
        out, log_path = os.path.join(d, "out"), os.path.join(d, "log.txt")
        cmd = [sys.executable, "-m", "experiments.ball_map", "--initial-motions", "default", "--devices", str(devices),
               "--out", out, "--compile-cache", os.path.join(d, "xla")]  # a fresh cache: cold
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
        with open(log_path, "w") as fh:
            t0 = time.perf_counter()
            p = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT, text=True)
            _, status, usage = os.wait4(p.pid, 0)  # this child's own resource usage
            total = time.perf_counter() - t0
        text = open(log_path).read()
        rc = os.waitstatus_to_exitcode(status)
        if rc not in (0, 3):  # 3: a ball did not converge (the map is written; its statuses say which)
            raise RuntimeError(f"ball_map failed (exit {rc}):\n{text[-4000:]}")
        with open(os.path.join(out, "ball_map.csv")) as f:
            rows = list(csv.DictReader(f))
    statuses = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    lines = [ln.strip() for ln in text.splitlines()]
    return {"devices": devices, "balls": len(rows), "total_s": total, "statuses": statuses, "exit_status": rc,
            "peak_rss_mb": usage.ru_maxrss / 1024.0, "cpu_s": usage.ru_utime + usage.ru_stime,
            "compile_line": next((ln for ln in lines if ln.startswith("compiled the optimiser")), None),
            "last_lines": lines[-12:], "machine": machine()}


def harness_section(report: dict) -> dict:
    """``report`` as a section of ``python -m benchmarks`` (figures with median_s/min_s/max_s/repeats)."""
    figs = {}
    for name, f in report["sections"].get("sweep", {}).get("figures", {}).items():
        for part in ("total", "compile", "run"):
            figs[f"{name}_{part}"] = {**f[part], "devices": f["devices"], "status": f["status"]}
    for name, f in report["sections"].get("objective", {}).get("figures", {}).items():
        figs[f"value_and_grad_{name}"] = {k: f[k] for k in ("median_s", "min_s", "max_s", "repeats", "compile_s",
                                                            "balls", "per_ball_s")}
    derived = {**report["sections"].get("sweep", {}).get("derived", {}),
               **report["sections"].get("objective", {}).get("derived", {})}
    mp = report["sections"].get("map")
    if mp:
        figs["ball_map_64_cold"] = {"median_s": mp["total_s"], "min_s": mp["total_s"], "max_s": mp["total_s"],
                                    "repeats": 1, "devices": mp["devices"], "statuses": mp["statuses"],
                                    "peak_rss_mb": mp["peak_rss_mb"]}
    return {"title": "The ball axis over devices: the 8-ball sweep on 1 and 2 devices, per-ball cost by layout",
            "figures": figs, "derived": derived}


def table(report: dict) -> str:
    lines = []
    sw = report["sections"].get("sweep")
    if sw:
        m = sw["machine"]
        lines += [f"8-ball sweep ({m['cpu']}, {m['cores']} cores, {m['device']}); median (min-max) over repeats:",
                  "| devices | total | compile | run (after compile) | statuses | max |dq| vs first |",
                  "|---|---|---|---|---|---|"]
        for f in sw["figures"].values():
            s = lambda k: f"{f[k]['median_s']:.2f} s ({f[k]['min_s']:.2f}-{f[k]['max_s']:.2f})"  # noqa: E731
            warm = ", warm cache" if f.get("note") else ", cold"
            lines.append(f"| {f['devices']} ({', '.join(f['device_list'])}{warm}) | {s('total')} | {s('compile')} | {s('run')} "
                         f"| {f['status']} | {f['max_abs_q_diff_vs_first']:.2e} |")
        lines += ["", "speedups: " + ", ".join(f"{k} {v:.2f} x" for k, v in sw["derived"].items()), ""]
        if report.get("goals"):
            lines += ["| goal | measured | target | ratio | result |", "|---|---|---|---|---|"]
            lines += [f"| {g['goal']} | {g['measured']:.2f} {g['unit']} | {g['target']:g} {g['unit']} | {g['ratio']:.3f} "
                      f"| {'MET' if g['met'] else 'NOT MET'} |" for g in report["goals"]]
            lines.append("")
    ob = report["sections"].get("objective")
    if ob:
        lines += [f"objective value + gradient per ball ({ob['devices']} devices: {', '.join(ob['device_list'])}):",
                  "| batch | layout | median | per ball | per ball / batch 1 | compile |", "|---|---|---|---|---|---|"]
        one = ob["figures"]["batch_1"]["per_ball_s"]
        for f in ob["figures"].values():
            lines.append(f"| {f['balls']} | {f['layout']} | {1e3 * f['median_s']:.3f} ms | {1e3 * f['per_ball_s']:.3f} ms "
                         f"| {f['per_ball_s'] / one:.2f} | {f['compile_s']:.2f} s |")
    mp = report["sections"].get("map")
    if mp:
        lines += ["", f"default 64-ball map on {mp['devices']} devices, cold: {mp['total_s']:.1f} s end to end, "
                      f"statuses {mp['statuses']}, peak RSS {mp['peak_rss_mb']:.0f} MB, CPU {mp['cpu_s']:.0f} s; "
                      f"{mp['compile_line']}"]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--devices", type=int, nargs="+", default=[1, 2], help="device counts of the sweep (default 1 2)")
    p.add_argument("--repeats", type=int, default=3, help="sweeps per device count, interleaved (default 3)")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64], help="objective batches (default 1 8 64)")
    p.add_argument("--obj-repeats", type=int, default=30, help="timed calls per objective figure at batch 8 "
                                                                "(scaled by 8/batch, at least 3)")
    p.add_argument("--only", default="sweep,objective", help="sections: sweep, objective, map (minutes)")
    p.add_argument("--quick", action="store_true", help="a short sweep (6 B-splines, 60 BFGS iterations, 2 outer): "
                                                        "a smoke test, the times mean little")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"JSON report (default {os.path.relpath(DEFAULT_OUT, ROOT)})")
    p.add_argument("--child", choices=("sweep", "objective"), help=argparse.SUPPRESS)
    p.add_argument("--child-out", help=argparse.SUPPRESS)
    p.add_argument("--cache", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        res = (child_sweep(a.devices[0], a.quick, a.cache) if a.child == "sweep"
               else child_objective(a.devices[0], a.batches, a.obj_repeats))
        with open(a.child_out, "w") as f:
            json.dump(res, f)
        return 0
    sections = tuple(s.strip() for s in a.only.split(",") if s.strip())
    report = run(tuple(a.devices), a.repeats, tuple(a.batches), a.obj_repeats, a.quick, sections)
    print(table(report))
    from jaxpitch.files import atomic_write_text  # the project's atomic writer (imports no device)

    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    atomic_write_text(a.out, json.dumps(report, indent=1) + "\n")
    print(f"wrote {a.out} ({report['wall_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
