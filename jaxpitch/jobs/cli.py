"""What the command-line jobs share: one-line errors and warnings, one exit status, logging.

Every command (``sweep_balls``, ``robustness``, ``import_capture``, ``reconstruct``) reports
a bad argument or a bad input file in ONE stderr line ``<name>: error: ...`` with exit
status :data:`EXIT_BAD_INPUT`, and every warning in one line ``<name>: warning: ...``.

Output goes through :mod:`logging` (the library's loggers ``jaxpitch.<module>`` and the
job's ``jaxpitch.jobs.<name>``; :mod:`jaxpitch.log`), configured here, for the run of a job
only (:func:`run_guarded`): records below WARNING go to stdout, one line each (the library's
indented under the job's), WARNING and above to stderr as ``<name>: warning: ...`` /
``<name>: error: ...``. The level is set by the options of :func:`add_logging_options`:

- default: INFO, the progress lines, results and summaries;
- ``--verbose``: DEBUG, also the debug lines and, unless ``--progress-every`` is given, the
  inner BFGS lines every :data:`VERBOSE_PROGRESS_EVERY` iterations;
- ``--quiet``: WARNING, nothing on stdout; warnings and errors on stderr as always, the
  exit status unchanged (the outputs are in the files).

Parallel runs (:func:`add_parallel_options`, :func:`setup_parallel`): ``--devices N|all`` (default
all) queues the balls to N devices of this process (on a CPU one device per core, made by JAX's
``jax_num_cpu_devices`` before the first computation; on GPUs the GPUs), and ``--processes N
--coordinator HOST:PORT --process-id K`` runs one of N cooperating processes
(:func:`jax.distributed.initialize`; ``--coordinator`` defaults to ``$JAX_COORDINATOR_ADDRESS``).
An entry point calls :func:`setup_parallel` first, before any computation, and only the process
where ``is_main`` holds writes outputs.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import sys
import warnings

#: Exit status of bad arguments and bad input files, for every command.
EXIT_BAD_INPUT = 2
#: What counts as bad input (CaptureError is a ValueError; ImportError: an optional extra is missing).
BAD_INPUT = (ValueError, ImportError, OSError, KeyError)
#: Inner BFGS progress every so many iterations with ``--verbose`` and no ``--progress-every``.
VERBOSE_PROGRESS_EVERY = 50
#: Indentation of the library's lines under the job's own (logger name prefix -> indent); longest prefix wins.
INDENT = {"jaxpitch.jobs": "", "jaxpitch.bfgs": "    ", "jaxpitch": "  "}


def _name(prog: str) -> str:
    """``python -m experiments.sweep_balls`` -> ``sweep_balls``."""
    return prog.rsplit(".", 1)[-1]


class ArgumentParser(argparse.ArgumentParser):
    """argparse that reports a bad argument in one line, no usage dump."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{_name(self.prog)}: error: {message} (see --help)\n")


def _int_at_least(text: str, low: int, expected: str, note: str = "") -> int:
    """``text`` as an integer >= ``low``, else argparse's error "<expected>, got <text>" (``note`` after a too-small value)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{expected}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{expected}{note}, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0, "expected an integer >= 0", " (0: off)")


def add_logging_options(parser: argparse.ArgumentParser, *, progress_every: bool = False) -> None:
    """``--verbose`` / ``--quiet`` (exclusive); with ``progress_every`` also ``--progress-every N``."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("-v", "--verbose", action="store_true",
                   help=(f"more output: debug lines and the inner BFGS progress (every {VERBOSE_PROGRESS_EVERY} "
                         "iterations unless --progress-every is given)") if progress_every else
                        "debug lines too (accepted by every job; this one has none beyond its default output)")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="nothing on stdout: only warnings and errors (stderr); the exit status is unchanged")
    if progress_every:
        parser.add_argument("--progress-every", type=nonnegative_int, metavar="N", default=None,
                            help="log the inner BFGS loop every N iterations (ball, outer iteration, iteration, "
                                 "E / E at the outer iteration's start, gradient); 0: off (the default, "
                                 f"{VERBOSE_PROGRESS_EVERY} with --verbose, 0 with --quiet). Results are bitwise "
                                 "the same; on, the optimiser is compiled with a host callback (its own compile, "
                                 "and about 1.5x the optimisation time)")


def progress_every_of(args) -> int:
    """The inner BFGS progress interval the options ask for (0: off; always 0 with --quiet, which would hide it)."""
    if getattr(args, "quiet", False):
        return 0
    n = getattr(args, "progress_every", None)
    if n is not None:
        return n
    return VERBOSE_PROGRESS_EVERY if getattr(args, "verbose", False) else 0


def level_of(args) -> int:
    """The logging level the options ask for: DEBUG (--verbose), WARNING (--quiet) or INFO."""
    if getattr(args, "verbose", False):
        return logging.DEBUG
    return logging.WARNING if getattr(args, "quiet", False) else logging.INFO


class _Console(logging.Handler):
    """stdout below WARNING (indented by logger), stderr from WARNING up as '<job>: <level>: ...' in one line.

    The streams are looked up at each record, so a caller that swaps sys.stdout (pytest) gets the lines.
    """

    def __init__(self, job: str, indent: dict):
        super().__init__()
        self.job = job
        self.indent = sorted(indent.items(), key=lambda kv: -len(kv[0]))

    def _indent_of(self, name: str) -> str:
        for prefix, ind in self.indent:
            if name == prefix or name.startswith(prefix + "."):
                return ind
        return ""

    def emit(self, record):
        try:
            msg = record.getMessage()
            if record.levelno >= logging.WARNING:
                stream, text = sys.stderr, f"{self.job}: {record.levelname.lower()}: {' '.join(msg.split())}"
            else:
                stream, text = sys.stdout, self._indent_of(record.name) + msg
            stream.write(text + "\n")
            stream.flush()
        except Exception:  # noqa: BLE001 - logging's convention: report, never raise
            self.handleError(record)


@contextlib.contextmanager
def job_logging(job: str, level: int = logging.INFO, indent: dict | None = None):
    """The ``jaxpitch`` loggers write to the console at ``level`` while the block runs (then as before)."""
    root = logging.getLogger("jaxpitch")
    handler = _Console(job, INDENT if indent is None else indent)
    saved = root.level, root.propagate
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False  # the job owns the console: no second copy through the root logger
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(saved[0])
        root.propagate = saved[1]


def job_logger(job: str) -> logging.Logger:
    """The logger of a job's own lines: ``jaxpitch.jobs.<job>``."""
    return logging.getLogger(f"jaxpitch.jobs.{job}")


def one_line_warnings(name: str) -> None:
    """Print warnings as '<name>: warning: message' lines on stderr."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{name}: warning: {' '.join(str(message).split())}", file=sys.stderr)
    warnings.showwarning = show


def run_guarded(name: str, run, args, *, indent: dict | None = None) -> int:
    """``run(args)`` with the job's logging (:func:`level_of` ``args``) and one-line warnings.

    Bad input becomes one error line and EXIT_BAD_INPUT.
    """
    one_line_warnings(name)
    with job_logging(name, level_of(args), indent):
        try:
            return run(args)
        except BAD_INPUT as e:
            print(f"{name}: error: {' '.join(str(e).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT


# ------------------------------------------------------------------------------ parallel runs
#: ``--devices all``: every device of the process (on a CPU one per core).
ALL_DEVICES = "all"


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1, "expected a positive integer")


def device_count_arg(text: str):
    """argparse type of ``--devices``: an integer >= 1 or ``all``."""
    if text.strip().lower() == ALL_DEVICES:
        return ALL_DEVICES
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer or {ALL_DEVICES!r}, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or {ALL_DEVICES!r}, got {value}")
    return value


def cpu_cores() -> int:
    """The CPU cores this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def add_parallel_options(parser: argparse.ArgumentParser) -> None:
    """``--devices N|all``, ``--processes N``, ``--coordinator HOST:PORT``, ``--process-id K``."""
    g = parser.add_argument_group("parallel runs (the balls sharded over devices and processes)")
    g.add_argument("--devices", type=device_count_arg, default=ALL_DEVICES, metavar="N|all",
                   help="devices the balls are queued to (default all: every GPU, or on a CPU one device per "
                        f"core, {cpu_cores()} here; at most one per ball); each runs the one-device program, so the "
                        "results are the one-device run's, bitwise; XLA compiles it once (1: one device)")
    g.add_argument("--processes", type=positive_int, default=None, metavar="N",
                   help="run as one of N cooperating processes (jax.distributed; start all N with the same arguments "
                        "and their own --process-id): each optimises its share of the balls on its --devices, "
                        "process 0 gathers the results and alone writes the outputs")
    g.add_argument("--coordinator", metavar="HOST:PORT", default=None,
                   help="with --processes: process 0's address, a free port on its host (default "
                        "$JAX_COORDINATOR_ADDRESS)")
    g.add_argument("--process-id", type=nonnegative_int, default=None, metavar="K",
                   help="with --processes N: this process's number, 0 .. N-1 (0 writes the outputs)")


@dataclasses.dataclass(frozen=True)
class Parallel:
    """What :func:`setup_parallel` set up.

    devices: for the library's ``devices=`` argument (``jaxpitch.sweep.run_sweep``): None for one
    device (the unsharded program), else the device count; process / processes: this process's
    number and the count (0 / 1 without ``--processes``); is_main: whether this process writes.
    """

    devices: int | None = None
    process: int = 0
    processes: int = 1

    @property
    def is_main(self) -> bool:
        return self.process == 0

    def describe(self) -> str:
        """One line for the job's log, e.g. ``2 devices (cpu) per process, process 0 of 2``."""
        import jax

        n = self.devices or 1
        text = f"{n} device{'s' if n > 1 else ''} ({jax.local_devices()[0].platform})"
        if self.processes > 1:
            text += f" per process, process {self.process} of {self.processes}"
        return text


def _coordinator_of(text: str) -> str:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--coordinator: expected HOST:PORT (process 0's host and a free port), got {text!r}")
    return text


def setup_parallel(args) -> Parallel:
    """Set up the devices and processes ``args`` ask for; call it before any computation.

    Reads ``args.devices`` (int or ``"all"``), ``args.processes``, ``args.coordinator``,
    ``args.process_id`` (:func:`add_parallel_options`; a missing attribute: one device, one process).
    With one device and one process it changes nothing. Otherwise, on a CPU, it sets
    JAX's device count (``jax_num_cpu_devices``: the requested count, at most one per core), then
    joins the processes (:func:`jax.distributed.initialize`; on a CPU JAX's gloo collectives carry
    the gathering), and checks the count against the devices JAX then has. Raises ValueError naming
    the option (one line and exit 2 under :func:`run_guarded`).
    """
    devices = getattr(args, "devices", 1)
    processes = getattr(args, "processes", None)
    coordinator = getattr(args, "coordinator", None)
    process_id = getattr(args, "process_id", None)
    n_proc = 1 if processes is None else processes
    if n_proc == 1:
        if coordinator is not None or process_id is not None:
            given = "--coordinator" if coordinator is not None else "--process-id"
            raise ValueError(f"{given}: only applies to a run of several processes; give --processes N (N > 1)")
    else:
        coordinator = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
        if not coordinator:
            raise ValueError(f"--processes {n_proc}: needs --coordinator HOST:PORT (process 0's host and a free port; "
                             "or $JAX_COORDINATOR_ADDRESS)")
        _coordinator_of(coordinator)
        if process_id is None:
            raise ValueError(f"--processes {n_proc}: needs --process-id K (0 .. {n_proc - 1}; 0 writes the outputs)")
        if process_id >= n_proc:
            raise ValueError(f"--process-id: expected 0 .. {n_proc - 1} (--processes {n_proc}), got {process_id}")
    if devices == 1 and n_proc == 1:
        return Parallel()
    import jax

    cores = cpu_cores()
    want = cores if devices == ALL_DEVICES else devices
    try:  # the CPU backend's device count; no effect on GPUs
        jax.config.update("jax_num_cpu_devices", min(want, cores))
    except RuntimeError:  # JAX already started in this process (a library caller): its devices are checked below
        pass
    if n_proc > 1:
        try:
            jax.distributed.initialize(coordinator, n_proc, process_id)
        except Exception as e:  # noqa: BLE001 - any failure to join is reported by option, in one line
            raise ValueError(f"--coordinator {coordinator}: could not join the {n_proc} processes as process "
                             f"{process_id} ({type(e).__name__}: {' '.join(str(e).split())[:300]})") from None
    local = jax.local_devices()
    n = len(local) if devices == ALL_DEVICES else devices
    if n > len(local):
        platform = local[0].platform
        where = (f"one per CPU core, {cores} core(s)" if platform == "cpu" and len(local) >= min(want, cores)
                 else "JAX started before --devices could set the count" if platform == "cpu" else "")
        raise ValueError(f"--devices {devices}: only {len(local)} {platform} device(s) available"
                         + (f" ({where})" if where else ""))
    return Parallel(devices=None if n == 1 and n_proc == 1 else n, process=jax.process_index(),
                    processes=jax.process_count())
