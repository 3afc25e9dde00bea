"""The ball sweep: one compiled outer iteration for all balls, driven from Python, resumable.

The outer loop of Figure 3 runs here in Python: each pass calls the jitted
:func:`jaxpitch.optimize.outer_step` on the stacked :class:`~jaxpitch.optimize.OuterState`
of all balls (the same pure step :func:`jaxpitch.optimize.optimize` drives in a
``lax.while_loop``, so both share one convergence test; members that have
terminated are left unchanged by it), so that progress can be shown and a
checkpoint written after each one: an interrupted sweep resumes from its last
finished outer iteration. Inside each pass everything (inner BFGS, line search,
dynamics) is one compiled program.

Inside that program the balls go through ``lax.map`` in groups of ``batch``
that are vmapped together. On 2 CPU cores ``batch=1`` (one ball after another)
is as fast as vmapping and compiles the smaller program, so it is the default
(benchmarks/README.md). On an accelerator, where a batch costs little more than
one ball, ``batch=len(balls)`` vmaps them all.
File I/O only through :mod:`jaxpitch.files`; never imported by the core.

Progress (INFO on the ``jaxpitch.sweep`` logger by default, or any ``progress``
callable): the compilation of the step, ahead of time, with its duration (the
first outer iteration then runs the compiled program and is timed alone); then
one line per outer iteration with its time, the total and an ETA. The ETA is the
outer iterations left to ``max_outer`` times the last one's time: a bound on the
remaining time as long as outer iterations do not get slower, which they rarely
do (finished balls are skipped, and the inner loops start warm and need fewer
iterations: golf and basketball at the main job's settings take 6.9, 0.85, 0.12,
0.03, 0.02, 0.01 s on 2 CPU cores), so it is written ``ETA <= ...``; balls usually
converge long before ``max_outer``, so it is often far above the time left.

Parallel, one process (``devices=``): every ball's outer iterations are tasks queued to the
devices; a device that finishes its task takes the next at once, so no device waits at the end
of an outer iteration for the slowest ball of another. The queue's order is longest first: balls
not started, then the most evaluations in their last outer iteration (:func:`_priority`), which
starts the chain of a hard ball early (on the default 64-ball map one ball needs 16 % of all
evaluations in 12 outer iterations of 3000 BFGS iterations; with a barrier after every outer
iteration the other device idled for 30 s while it ran alone, 129 s -> 107 s end to end). A task
is the one-device program on a block of its ball and a finished copy (:func:`_run_queue`), so
each ball's result is the one-device run's, bitwise as measured (tests/test_parallel.py). The
progress line of outer iteration k, and the checkpoint (each ball's latest state, whatever its own
outer iteration), come when every ball still running has done k.
Not one SPMD program (``jax.shard_map`` over the mesh, tried first): XLA compiles
the partitioned program's arithmetic differently (measured, jaxlib 0.10.2 on a CPU:
E agrees, dE/dy differs by 1e-12 relative at the first evaluation) and BFGS
amplifies that (1e-6 apart after 16 iterations; a full run may end in another local
optimum, docs/model.md "Convergence"). An executable is bound to its
device (and the compile cache's key names the device on a CPU), so XLA compiles the
program once, for the first device, and every other device gets that executable
serialised and loaded onto it (:func:`_retargeted`, ~0.7 s instead of a ~5 s compile;
results bitwise the same, tests/test_parallel.py); where loading fails, each device
compiles its own copy (in parallel threads). An executable read from the persistent compile
cache fails to run once serialised again (XLA:CPU, jaxlib 0.10: "Function ..._kernel not
found"), so the first compile also keeps its serialised payload in the cache's folder
(:func:`_stored_path`) and a run whose program came from the cache loads that copy onto the other
devices: a setting's later runs on D devices compile nothing.

Across processes (``jax.distributed``) the ball axis is padded to a multiple of the device count
(the padding repeats the last ball, starts as finished and is dropped); each process optimises
its contiguous share of the balls, dealt round-robin (device d gets balls d, d + D, ...:
neighbours in a sweep or a map are alike in cost) in equal blocks over a 1-D
:class:`jax.sharding.Mesh` of its devices with axis ``"balls"`` (the state is one ``jax.Array``
with a ``NamedSharding``), each device running the one-device program on its block; after every
outer iteration the states are gathered
(:func:`jax.experimental.multihost_utils.process_allgather`, over JAX's CPU
collectives, gloo, or NCCL on GPUs), so every process takes the same loop decisions
and holds the whole result; process 0 alone reads and writes the checkpoint and
reports progress. The checkpoint is the gathered (host) state, the same file
whatever the device or process count, so a run may resume with another.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import io
import logging
import os
import time
from collections import OrderedDict

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxpitch.balls import stack_balls
from jaxpitch.files import atomic_save_npz, atomic_write_bytes
from jaxpitch.log import format_seconds
from jaxpitch.motion import Motion
from jaxpitch.optimize import (
    RUNNING, OptimizeConfig, Status, outer_init, outer_step, result, state_from_arrays, state_to_arrays, status_name,
)

CHECKPOINT = "checkpoint.npz"
#: The mesh axis the balls are sharded over.
BALL_AXIS = "balls"
#: The status the padding entries start with (finished: the loop never waits for them; dropped).
_PAD_STATUS = int(Status.MAX_ITERATIONS)

#: The default destination of the progress lines (INFO; jaxpitch.log lists the loggers).
logger = logging.getLogger(__name__)


#: The checkpoint's layout (its fields and their meaning); part of the fingerprint, so a checkpoint
#: written by code of another layout is set aside, never resumed.
CHECKPOINT_FORMAT = 2


def fingerprint(arm, names, motion: Motion, config: OptimizeConfig, balls) -> str:
    """A hash of everything a checkpoint's result depends on; not ``progress_every``, which changes no result.

    The arm (every segment and joint constant), the ball names and their pytrees, the initial
    motion (times and coordinates), the settings and :data:`CHECKPOINT_FORMAT`.
    """
    h = hashlib.sha256()
    h.update(repr((CHECKPOINT_FORMAT, tuple(names), dataclasses.replace(config, progress_every=0))).encode())
    h.update(np.asarray(motion.t).tobytes())
    h.update(np.asarray(motion.q).tobytes())
    for tree in (arm, balls):
        leaves, treedef = jax.tree.flatten(tree)
        h.update(repr(treedef).encode())
        for leaf in leaves:
            a = np.asarray(leaf)
            h.update(repr((a.shape, a.dtype.str)).encode())
            h.update(a.tobytes())
    return h.hexdigest()[:16]


def _set_aside(path, tag, progress, why):
    """Rename the checkpoint at ``path`` to ``checkpoint.<tag>.npz`` (never overwrite one) and say so."""
    root, ext = os.path.splitext(path)
    dest, n = f"{root}.{tag}{ext}", 1
    while os.path.exists(dest):
        dest, n = f"{root}.{tag}-{n}{ext}", n + 1
    os.replace(path, dest)
    if progress:
        progress(f"checkpoint {path} {why}; kept as {dest}; starting afresh")


def _save_checkpoint(path, key, host):
    """Write the stacked host state with its fingerprint ``key`` to ``path``, atomically."""
    atomic_save_npz(path, fingerprint=np.asarray(key), **state_to_arrays(host))
    logger.debug(f"checkpoint written: {path}")


def _checkpoint_state(path, key, like, resume, progress):
    """The stacked OuterState to resume from ``path``, or None to start afresh.

    A checkpoint that is not resumed (other inputs, no ``resume``, or
    unreadable) is renamed, never overwritten: ``checkpoint.<its fingerprint>.npz``,
    or ``checkpoint.corrupt.npz`` when it cannot be read.
    """
    try:
        with np.load(path) as f:
            d = {k: f[k] for k in f.files}
        found = str(d.get("fingerprint", "none"))
    except Exception as e:  # noqa: BLE001 - any unreadable file is reported by name and set aside
        _set_aside(path, "corrupt", progress, f"cannot be read ({type(e).__name__}: {e})")
        return None
    if not resume or found != key:
        _set_aside(path, found, progress, "is for other inputs" if resume else "exists and --resume was not given")
        return None
    try:
        state = state_from_arrays(d, like)
    except ValueError as e:
        _set_aside(path, "corrupt", progress, f"does not hold a sweep state ({e})")
        return None
    if progress:
        k = np.asarray(state.k)  # per ball: finished balls stop early, and the devices' queue lets balls run ahead
        done = (f"{int(k.min())}-{int(k.max())} outer iterations" if k.min() != k.max()
                else f"{int(k.max())} outer iteration(s)")
        progress(f"resuming from {path}: {done} done")
    return state


@functools.partial(jax.jit, static_argnames=("config",))
def _initial_states(arm, motion: Motion, balls, *, config: OptimizeConfig):
    """``outer_init`` for every ball of the stacked ``balls``: one compiled program (vmapped op by op: 26, 1.0 s)."""
    return jax.vmap(lambda b: outer_init(arm, motion, b, config))(balls)


@functools.partial(jax.jit, static_argnames=("config", "batch", "labels"))
def _sweep_step(arm, t, state, balls, *, config: OptimizeConfig, batch: int, labels=None):
    """One outer iteration for every ball: ``lax.map`` over groups of ``batch`` vmapped balls (one compile per settings).

    labels: (mass, name) pairs naming the balls in the inner progress lines (``config.progress_every > 0``).
    """
    return _map_balls(arm, t, state, balls, config, batch, labels)


def _map_balls(arm, t, state, balls, config: OptimizeConfig, batch: int, labels):
    """``outer_step`` for each ball of the stacked ``state``/``balls``: ``lax.map`` over groups of ``batch``."""
    one = lambda sb: outer_step(arm, t, sb[1], sb[0], config, ball_labels=labels)  # noqa: E731
    return jax.lax.map(one, (state, balls), batch_size=batch if batch > 1 else None)


def _ball_labels(names, stacked) -> tuple:
    """(mass, name) pairs for the inner progress lines; balls of equal mass share a label ("a/b")."""
    by_mass = {}
    for n, m in zip(names, np.asarray(stacked.mass).tolist()):
        by_mass.setdefault(m, []).append(n)
    return tuple((m, "/".join(ns)) for m, ns in by_mass.items())


#: Compiled :func:`_sweep_step` programs by (settings, batch, input types), most recent last: a
#: sweep compiles its step ahead of time (so that compilation is reported and timed on its own)
#: and later sweeps with the same settings reuse it, as jit's own cache would.
_COMPILED: OrderedDict = OrderedDict()
_COMPILED_MAX = 8
#: JAX's monitoring event of a persistent compile-cache hit.
_CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"


#: Up to this many balls, each outer iteration's progress line lists every ball (status, BFGS iterations,
#: motion change); above it (a ball map), how many still run, and their names once
#: PROGRESS_RUNNING_NAMED or fewer are left.
PROGRESS_BALLS_LISTED = 16
PROGRESS_RUNNING_NAMED = 8


def _serialized(compiled):
    """``jax.experimental.serialize_executable.serialize(compiled)``, or None (said at DEBUG) if it fails."""
    try:
        from jax.experimental.serialize_executable import serialize

        return serialize(compiled)
    except Exception as e:  # noqa: BLE001  (any failure: each device compiles its own copy)
        logger.debug("could not serialise the compiled sweep step (%s: %s)", type(e).__name__, e)
        return None


def _retargeted(serialized, device):
    """A one-device executable, as :func:`_serialized` gave it, loaded onto ``device``; None if it cannot be.

    XLA:CPU binds an executable to its device, and the compile cache's key includes the device, so
    each device would compile the same program again (~5 s here). The machine code is the same for
    every device of a backend: the executable is serialised once (``jax.experimental.serialize_executable``)
    and loaded with its device replaced (0.16 s to serialise, 0.5 s to load; results bitwise those of
    the original, tested in tests/test_parallel.py). Any failure (another JAX's internals) returns
    None: compile instead.
    """
    try:
        from jax.experimental import serialize_executable as se

        from jax._src.compiler import get_compile_options

        payload, in_tree, out_tree = serialized
        options = get_compile_options(1, 1, device_assignment=np.asarray([[device]], dtype=object),
                                      backend=device.client)

        class _Unpickler(se._JaxPjrtUnpickler):  # the executable and every device of the payload -> ``device``
            def persistent_load(self, pid):
                if pid[0] == "exec":
                    return self.backend.deserialize_executable(pid[1], self.execution_devices, options)
                return device if pid[0] == "device" else super().persistent_load(pid)

        unloaded, args_info_flat, no_kwargs = _Unpickler(io.BytesIO(payload), device.client, [device]).load()
        loaded = unloaded.load()
        return jax.stages.Compiled(loaded, [], in_tree.unflatten(args_info_flat), out_tree, no_kwargs=no_kwargs)
    except Exception as e:  # noqa: BLE001  (any failure: compile as before)
        logger.debug("could not load the compiled sweep step onto %s (%s: %s); compiling it", device,
                     type(e).__name__, e)
        return None


#: File name prefix of the serialised sweep step kept beside JAX's persistent compile cache (:func:`_stored_path`).
STORED_STEP_PREFIX = "jaxpitch-sweep-step-"


def _stored_path(lowered, device) -> str | None:
    """Where the serialised step of ``lowered`` is kept in the persistent compile cache's folder; None without one.

    JAX's cache keys an executable by its devices too, and the executable it reads back cannot be
    serialised again (see :func:`_compiled_steps`), so a warm run on n devices would find the first
    device's program and compile it again for the others (~3.5 s here). The first compile therefore
    also keeps its serialised payload (:func:`_serialized`, ~1.6 MB) under a name from the program's
    text and what else shapes its machine code (jax, jaxlib, ``XLA_FLAGS``, the backend).
    """
    folder = jax.config.jax_compilation_cache_dir
    if not folder:
        return None
    import jaxlib

    digest = hashlib.sha256()
    for part in (jax.__version__, jaxlib.__version__, os.environ.get("XLA_FLAGS", ""), device.platform,
                 device.client.platform_version, lowered.as_text()):
        digest.update(part.encode() + b"\0")
    return os.path.join(folder, f"{STORED_STEP_PREFIX}{digest.hexdigest()[:40]}.bin")


def _stored(path, compiled):
    """The payload kept at ``path`` in :func:`_serialized`'s form (its trees from ``compiled``), or None."""
    try:
        with open(path, "rb") as f:
            payload = f.read()
    except OSError:
        return None
    return payload, jax.tree.flatten(compiled.args_info)[1], compiled.out_tree


def _store(path, serialized) -> None:
    """Keep ``serialized``'s payload at ``path`` (atomically; a failure is said at DEBUG and changes nothing else)."""
    try:
        atomic_write_bytes(path, serialized[0])
    except OSError as e:
        logger.debug("could not keep the serialised sweep step at %s (%s)", path, e)


def _compiled_steps(per_device, config: OptimizeConfig, batch: int, labels, say, devices):
    """The compiled :func:`_sweep_step` for each ``args`` of ``per_device`` (on ``devices[i]``; None: unplaced).

    From memory, or compiled now: lowered and compiled by XLA once, for the first device; the other
    devices get that executable loaded onto them (:func:`_retargeted`). Where the first device's program
    came from the persistent compile cache (whose executables fail to run once serialised again), the
    payload that its first compile kept beside the cache is loaded instead (:func:`_stored_path`). Where
    neither works, the program is lowered for each other device and XLA compiles those in parallel
    threads, or reads them from the cache. Compiling says so before and after
    (with the duration: tracing and XLA, and whether XLA's program came from the persistent compile cache).
    """
    keys = []
    for args, dev in zip(per_device, devices):
        leaves, tree = jax.tree.flatten(args)
        keys.append((config, batch, labels, dev, tree, tuple(jax.typeof(x) for x in leaves)))
    missing = [i for i, k in enumerate(keys) if k not in _COMPILED]
    if missing:
        n_dev = "" if len(per_device) == 1 else f" for {len(per_device)} devices"
        say(f"compiling the optimiser{n_dev} (once per settings)...")
        t0 = time.perf_counter()
        tracing = 0.0

        def lower(i):
            nonlocal tracing
            start = time.perf_counter()
            out = _sweep_step.lower(*per_device[i], config=config, batch=batch, labels=labels)
            tracing += time.perf_counter() - start
            return out

        hits = []

        def on_event(event, **_kw):
            if event == _CACHE_HIT_EVENT:
                hits.append(event)

        jax.monitoring.register_event_listener(on_event)
        try:
            first = missing[0]
            lowered = lower(first)
            compiled = {first: lowered.compile()}
            serialized = None
            if len(missing) > 1:  # serialised once (or as kept by the first compile), loaded onto each other device
                path = None if devices[first] is None else _stored_path(lowered, devices[first])
                if hits:  # an executable read from the cache fails to run when serialised again
                    serialized = None if path is None else _stored(path, compiled[first])
                    if serialized is None:
                        logger.debug("the compiled sweep step came from the persistent compile cache and no "
                                     "serialised copy was kept beside it: compiling it for each other device")
                else:
                    serialized = _serialized(compiled[first])
                    if serialized is not None and path is not None:
                        _store(path, serialized)
            for i in missing[1:]:
                moved = None if serialized is None or devices[i] is None else _retargeted(serialized, devices[i])
                if moved is not None:
                    compiled[i] = moved
                    logger.debug("loaded the compiled sweep step onto %s (compiled for %s)", devices[i], devices[first])
                elif hits and serialized is not None:  # the kept copy does not load (corrupt, truncated): drop it
                    logger.debug("the serialised sweep step kept at %s does not load; removed", path)
                    serialized = None
                    with contextlib.suppress(OSError):
                        os.remove(path)
            rest = [i for i in missing[1:] if i not in compiled]
            if len(rest) == 1:
                compiled[rest[0]] = lower(rest[0]).compile()
            elif rest:
                from concurrent.futures import ThreadPoolExecutor

                lowered = {i: lower(i) for i in rest}
                with ThreadPoolExecutor(len(rest)) as pool:
                    compiled.update(zip(rest, pool.map(lambda i: lowered[i].compile(), rest)))
        finally:
            jax.monitoring.unregister_event_listener(on_event)
        t2 = time.perf_counter()
        n_xla = 1 + len(rest)  # programs XLA compiled (or read from the cache); the others were loaded
        cached = "" if not hits else (", from the persistent compile cache)" if len(hits) >= n_xla
                                       else f", {len(hits)} of {n_xla} from the persistent compile cache)")
        say(f"compiled the optimiser in {format_seconds(t2 - t0)} (tracing {tracing:.1f} s, "
            f"XLA {t2 - t0 - tracing:.1f} s"
            + (cached or ")"))
        for i in missing:
            _COMPILED[keys[i]] = compiled[i]
    for k in keys:
        _COMPILED.move_to_end(k)
    out = [_COMPILED[k] for k in keys]
    while len(_COMPILED) > max(_COMPILED_MAX, len(keys)):
        _COMPILED.popitem(last=False)
    return out


def _progress_line(host, names, config: OptimizeConfig, k: int, spent: float, total: float) -> str:
    """The progress line after outer iteration ``k`` (every ball still running has done ``k``); times in s."""
    n_b = len(names)
    st = [status_name(s) for s in host.status]
    done = sum(s != "running" for s in st)
    conv = sum(s == "converged" for s in st)
    last = [int(kk) - 1 for kk in host.k]
    if n_b <= PROGRESS_BALLS_LISTED:
        per = ", ".join(f"{n} {'*' if s == 'running' else s[:4]} it {int(host.iterations[i, last[i]])} "
                        f"dq {float(host.change[i, last[i]]):.1e}" for i, (n, s) in enumerate(zip(names, st)))
    else:  # a map's many balls: the ones still running, by name while they are few
        running = [n for n, s in zip(names, st) if s == "running"]
        named = 0 < len(running) <= PROGRESS_RUNNING_NAMED
        per = f"{len(running)} running" + (f": {', '.join(running)}" if named else "")
    left = config.max_outer - k if done < n_b else 0
    timing = f"{format_seconds(spent)} (total {format_seconds(total)})"
    if left:  # the module says why this bounds the remaining time
        timing += (f", ETA <= {format_seconds(left * spent)} "
                   f"({left} more outer iteration{'s' if left > 1 else ''} at most)")
    return f"outer {k}/{config.max_outer}: {done}/{n_b} done ({conv} converged); {per}; {timing}"


#: How often the queue looks for a device that has finished its task [s] (a task takes 10 ms to a minute).
_POLL_S = 0.002


def _priority(host, b: int) -> float:
    """The queue's order (lowest first): balls not yet started, then the most evaluations in their last outer iteration.

    Longest task first (Graham 1969, LPT): the last outer iteration's cost predicts the next one's, and
    a ball that needs many evaluations usually needs many outer iterations, so its chain starts early
    and the other devices fill in around it (on the default map: the makespan of 2 devices 159.7k
    evaluations with a barrier after every outer iteration, 138.6k with this order = half the total).
    """
    k = int(host.k[b])
    return -np.inf if k == 0 else -float(host.evaluations[b, k - 1])


def _run_queue(arm, motion: Motion, stacked, host, devices, config: OptimizeConfig, batch: int, labels, say,
               progress, path, key, names):
    """Every ball's outer iterations as tasks queued to ``devices``: the finished stacked host state.

    A task is one outer iteration of up to ``batch`` balls on one device, with the one-device
    program. With ``batch=1``: ``_sweep_step`` over a block of the ball and a finished copy that it
    skips (its ``lax.map`` then stays a loop, as in the one-device program over all balls; XLA
    inlines a loop of one and rounds differently: 2e-8 relative in q at
    ``--xla_backend_optimization_level=0``), and each ball's result is bitwise that of the one-device
    run (tests/test_parallel.py). With ``batch > 1``: one vmapped group of ``batch`` (padded with
    finished copies, which under vmap cost as much as the others); a ball's group differs from the
    one-device run's, so results agree to rounding and the convergence tolerance, as for ``batch``.
    A device that finishes gets the next task at once: no device waits for the others at the end of
    an outer iteration. The order is :func:`_priority`. When every ball still running has done
    outer iteration k (or none runs), the checkpoint (each ball's latest state, whatever its own k)
    is written and the progress line of outer iteration k is reported (its time: since the previous line).
    """
    host = jax.tree.map(np.array, host)  # writable: each finished task writes its balls' rows
    balls_host = jax.device_get(stacked)
    n_b = len(names)
    fixed = [(jax.device_put(arm, d), jax.device_put(motion.t, d)) for d in devices]

    # batch 1: the ball and a finished copy, a loop of two as in the one-device program (a loop of one is
    # inlined and rounds differently); vmapped groups: one group (a finished member under vmap costs a full one)
    slots = 2 if batch == 1 else batch

    def group_args(i, group):
        rows = np.asarray(list(group) + [group[0]] * (slots - len(group)))
        st = jax.tree.map(lambda x: x[rows], host)
        st = st._replace(status=np.where(np.arange(slots) < len(group), st.status, _PAD_STATUS).astype(st.status.dtype))
        bl = jax.tree.map(lambda x: x[rows], balls_host)
        return (*fixed[i], jax.device_put(st, devices[i]), jax.device_put(bl, devices[i]))

    running = [b for b in range(n_b) if host.status[b] == RUNNING]
    first = running[:batch]
    step = _compiled_steps([group_args(i, first) for i in range(len(devices))], config, batch, labels, say,
                           list(devices))
    t_start = t_line = time.perf_counter()
    pending, in_flight = list(running), {}
    reported = int(min(host.k[b] for b in running))

    def report():
        nonlocal reported, t_line
        left = [int(host.k[b]) for b in range(n_b) if host.status[b] == RUNNING]
        k = min(left) if left else int(np.max(host.k))
        if k <= reported and left:
            return
        reported = k
        if config.progress_every > 0:
            jax.effects_barrier()  # the inner lines so far before the summary
        if path is not None:
            _save_checkpoint(path, key, host)
        now = time.perf_counter()
        if progress:
            progress(_progress_line(host, names, config, k, now - t_line, now - t_start))
        t_line = now

    while pending or in_flight:
        for i in range(len(devices)):
            if i not in in_flight and pending:
                pending.sort(key=lambda b: (_priority(host, b), b))
                group, pending = pending[:batch], pending[batch:]
                in_flight[i] = (group, step[i](*group_args(i, group)))
        finished = [i for i, (_, out) in in_flight.items() if all(x.is_ready() for x in jax.tree.leaves(out))]
        if not finished:
            time.sleep(_POLL_S)
            continue
        for i in finished:
            group, out = in_flight.pop(i)
            got = jax.device_get(out)
            for j, b in enumerate(group):
                for dst, src in zip(jax.tree.leaves(host), jax.tree.leaves(got)):
                    dst[b] = src[j]
                if host.status[b] == RUNNING:
                    pending.append(b)
        report()
    return host


def devices_used(n_balls: int, batch: int, devices: int | None) -> int:
    """How many of ``devices`` (None: one) :func:`run_sweep` runs ``n_balls`` balls on: no more than their groups
    of ``batch``, and one device for one ball (the one-device program)."""
    if devices is None or n_balls <= 1:
        return 1
    return min(devices, -(-n_balls // batch))


def _device_list(devices) -> tuple | None:
    """``run_sweep``'s ``devices`` as a tuple of this process's devices (None: one device, unsharded)."""
    if devices is None:
        return None
    local = jax.local_devices()
    if isinstance(devices, int) and not isinstance(devices, bool):
        if devices < 1:
            raise ValueError(f"devices: expected a positive integer (devices to shard the balls over), got {devices}")
        if devices > len(local):
            raise ValueError(f"devices: {devices} requested, but this process has {len(local)} "
                             f"{local[0].platform} device(s); on a CPU set the count (one device per core) before the "
                             "first computation: jax.config.update('jax_num_cpu_devices', n), or the jobs' --devices")
        return tuple(local[:devices])
    try:
        devs = tuple(devices)
    except TypeError:
        raise ValueError(f"devices: expected None, a positive integer or a list of devices, got {devices!r}") from None
    if not devs or not all(isinstance(d, jax.Device) for d in devs) or len(set(devs)) != len(devs):
        raise ValueError(f"devices: expected distinct jax devices, got {devices!r}")
    foreign = [d for d in devs if d not in local]
    if foreign:
        raise ValueError(f"devices: {foreign} are not devices of this process (jax.local_devices())")
    return devs


class _Layout:
    """Where the balls run: this process's share (contiguous), dealt round-robin to its devices; how to gather.

    n: balls; per_process: each process's share (the last ones padded with copies of the last
    ball); index: this process's rows of the stacked balls in device order: its share, padded to
    a multiple of its device count, dealt like cards (device d gets the share's balls d, d + D,
    d + 2D, ... of D devices), so that each device's block is a like mix of the sweep (neighbours
    in a sweep or a ball map are alike in cost; contiguous blocks of a mass-major map would give
    one device the light balls and the other the heavy ones); real: which rows are balls of the sweep (not padding);
    order: the share position of each row; mesh / sharding: the 1-D mesh (axis ``"balls"``) of
    this process's devices and the ball axis split over it in blocks of equal size.
    """

    def __init__(self, n: int, devices: tuple | None):
        self.processes, self.process = jax.process_count(), jax.process_index()
        if devices is None and self.processes > 1:  # this process's first device: never a global default
            devices = tuple(jax.local_devices()[:1])
        self.n, self.devices = n, devices
        self.per_process = -(-n // self.processes)
        n_dev = 1 if devices is None else len(devices)
        share = np.arange(self.process * self.per_process, (self.process + 1) * self.per_process)
        local_n = -(-len(share) // n_dev) * n_dev
        padded = np.concatenate([share, np.full(local_n - len(share), share[-1])])
        real = (padded < n) & (np.arange(local_n) < len(share))
        self.order = np.arange(local_n).reshape(-1, n_dev).T.reshape(-1)  # round-robin: row r is position order[r]
        self.real, self.index = real[self.order], np.minimum(padded, n - 1)[self.order]
        self.trivial = devices is None
        if not self.trivial:
            self.mesh = Mesh(np.asarray(devices, dtype=object), (BALL_AXIS,))
            self.sharding = NamedSharding(self.mesh, P(BALL_AXIS))

    def local_state(self, state):
        """This process's rows of the gathered state (host); padding entries finished (the loop ignores them)."""
        st = jax.tree.map(lambda x: np.asarray(x)[self.index], state)
        return st._replace(status=np.where(self.real, st.status, _PAD_STATUS).astype(st.status.dtype))

    def shard(self, tree):
        """Host arrays with this process's balls first -> arrays with the ball axis sharded over the mesh."""
        return jax.device_put(tree, self.sharding)

    def blocks(self, tree) -> list:
        """A sharded pytree as one pytree per device (its block of balls), in the mesh's order."""
        leaves, treedef = jax.tree.flatten(tree)
        by_dev = [{sh.device: sh.data for sh in x.addressable_shards} for x in leaves]
        return [jax.tree.unflatten(treedef, [m[d] for m in by_dev]) for d in self.devices]

    def assemble(self, per_device: list):
        """The inverse of :meth:`blocks`: per-device blocks -> one pytree sharded over the mesh."""
        treedef = jax.tree.structure(per_device[0])
        cols = zip(*(jax.tree.leaves(b) for b in per_device))
        return jax.tree.unflatten(treedef, [
            jax.make_array_from_single_device_arrays((sum(x.shape[0] for x in c), *c[0].shape[1:]), self.sharding,
                                                     list(c)) for c in cols])

    def gather(self, local_host):
        """The whole stacked state (host) from this process's rows: every process's share, padding dropped."""
        natural = np.argsort(self.order)  # the rows back in share order
        share = jax.tree.map(lambda x: np.asarray(x)[natural][: self.per_process], local_host)
        if self.processes > 1:
            from jax.experimental import multihost_utils

            share = multihost_utils.process_allgather(share, tiled=True)
        return jax.tree.map(lambda x: np.asarray(x)[: self.n], share)

    def broadcast(self, host):
        """Process 0's ``host`` state on every process (a resumed checkpoint is read by process 0 only)."""
        if self.processes == 1:
            return host
        from jax.experimental import multihost_utils

        return jax.tree.map(np.asarray, multihost_utils.broadcast_one_to_all(host))


def run_sweep(arm, motion: Motion, balls: dict, config: OptimizeConfig = OptimizeConfig(), *,
              out_dir=None, resume: bool = False, progress=logger.info, batch: int = 1, devices=None) -> dict:
    """Optimise ``motion`` for every ball of ``balls``; returns numpy arrays per ball.

    Args:
      arm: the model; motion: the shared initial motion; balls: dict name -> Ball.
      config: optimisation settings (``max_outer`` outer iterations at most).
      out_dir: folder for ``checkpoint.npz`` (written atomically after every
        outer iteration), or None for no checkpoint.
      resume: continue from ``out_dir/checkpoint.npz`` if it matches these inputs.
        A checkpoint that is not resumed is kept under another name
        (``checkpoint.<fingerprint>.npz``, ``checkpoint.corrupt.npz``), never overwritten.
      progress: callable taking each progress line (compilation: before and after, with its
        duration; one line per outer iteration: statuses, its time, the total and
        ``ETA <= ...``, see the module; checkpoint notes), or None for none. Default: INFO on the
        ``jaxpitch.sweep`` logger. With ``config.progress_every > 0`` the inner BFGS lines go to
        the ``jaxpitch.bfgs`` logger (not to ``progress``) as ``ball <name> outer <k>: bfgs iter
        ...``; they change no result (bitwise) but cost a host callback per evaluation (about
        1.5x the optimisation time on 2 CPU cores), and the step is compiled separately.
      batch: balls vmapped together (>= 1); groups run one after another
        (``lax.map``). Results agree to rounding and the convergence tolerance.
      devices: None (one device, as without sharding), a positive integer n (the first n of
        ``jax.local_devices()``) or a list of this process's devices: the balls' outer iterations
        are queued to them, longest first (the module's "Parallel"; each task runs the one-device
        program, so the results are the one-device run's, bitwise as measured; XLA compiles once,
        the other devices load that executable; no more devices are used than there are groups of
        ``batch`` balls to run, and a sweep of one ball runs on the default device). On a CPU the device
        count (one per core) must be set before the first computation
        (``jax.config.update("jax_num_cpu_devices", n)``; the jobs' ``--devices``). Under
        ``jax.distributed`` (``jax.process_count() > 1``) every process calls this with the same
        arguments and optimises its contiguous share of the balls on its own ``devices`` (sharded
        over a mesh with axis ``"balls"``, round-robin, padded to a multiple of their count); the
        states are gathered after every outer iteration, every process returns the whole result,
        and only process 0 reports progress and reads and writes the checkpoint (``out_dir`` need
        only exist for process 0).
    Returns:
      dict with ``names`` and, leading axis = ball, the fields of
      :class:`jaxpitch.optimize.Result`: ``q`` (B, N, 12), ``value``, ``weights``,
      ``status``, ``converged``, ``grad_norm``, ``outer_iterations``,
      ``inner_status``, ``iterations``, ``evaluations``, ``grad_norms``, ``change``
      (B, max_outer), ``history`` (B, max_outer, max_iter + 1), ``weight_history``;
      and from the terms: ``terms``, ``weighted``, ``release_index``,
      ``release_speed``, ``release_time``, ``peak_torque`` (B, 7).
    """
    if not (isinstance(batch, int) and not isinstance(batch, bool) and batch >= 1):
        raise ValueError(f"batch: expected an integer >= 1 (balls vmapped together), got {batch!r}")
    layout = _Layout(len(balls), _device_list(devices))
    main = layout.process == 0
    if not main:  # process 0 reports for all; the others' lines would repeat its own
        progress = None
    names = list(balls)
    stacked = stack_balls([balls[n] for n in names])
    key = fingerprint(arm, names, motion, config, stacked)
    path = None if out_dir is None else os.path.join(os.fspath(out_dir), CHECKPOINT)
    state = _initial_states(arm, motion, stacked, config=config)
    if main and path is not None and os.path.exists(path):
        state = _checkpoint_state(path, key, state, resume, progress) or state
    host = jax.device_get(state)
    say = progress or (lambda _line: None)
    labels = _ball_labels(names, stacked) if config.progress_every > 0 else None
    if not layout.trivial and layout.processes == 1 and len(names) > 1:  # devices of one process: a queue
        running = int(np.sum(host.status == RUNNING))
        if running:  # a device without a task needs no program
            used = layout.devices[:devices_used(running, batch, len(layout.devices))]
            host = _run_queue(arm, motion, stacked, host, used, config, batch, labels, say, progress, path, key, names)
        return _results(host, names)
    one = layout.trivial or layout.processes == 1  # one device, or one ball (nothing to share): the one-device program
    if one:  # the state stays on the device
        run_args, on = (arm, motion.t, state, stacked), [None]
    else:  # processes: the ball axis sharded over each one's mesh; each device runs the one-device program on its block
        host = layout.broadcast(host)
        state = layout.shard(layout.local_state(host))
        sharded_balls = layout.shard(stack_balls([balls[names[i]] for i in layout.index]))
        on = list(layout.devices)
        fixed = [(jax.device_put(arm, d), jax.device_put(motion.t, d), b)
                 for d, b in zip(on, layout.blocks(sharded_balls))]
    step, t_start = None, time.perf_counter()
    while np.any(host.status == RUNNING):
        per_device = ([run_args] if one else
                      [(a, t, s, b) for (a, t, b), s in zip(fixed, layout.blocks(state))])
        if step is None:  # compiled ahead of time: the first outer iteration is timed without it
            step = _compiled_steps(per_device, config, batch, labels, say, on)
        t_iter = time.perf_counter()
        outs = [f(*args) for f, args in zip(step, per_device)]  # dispatched, none waited for: the devices run at once
        if one:
            state = outs[0]
            run_args = (*run_args[:2], state, run_args[3])
            host = jax.device_get(state)
        else:
            state = layout.assemble(outs)
            host = layout.gather(jax.device_get(state))
        if config.progress_every > 0:
            jax.effects_barrier()  # the inner lines of this iteration before its summary
        spent = time.perf_counter() - t_iter
        if main and path is not None:
            _save_checkpoint(path, key, host)
        if progress:
            progress(_progress_line(host, names, config, int(np.max(host.k)), spent, time.perf_counter() - t_start))
    return _results(host, names)


def _results(host, names) -> dict:
    """run_sweep's dict of numpy arrays (leading axis = ball) from the stacked host state."""
    res = jax.vmap(result)(host)
    out = {k: np.asarray(v) for k, v in res._asdict().items() if k != "aux"}
    for k, v in res.aux._asdict().items():
        out[k] = np.asarray(v)
    out["names"] = names
    return out
