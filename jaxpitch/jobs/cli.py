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
where ``is_main`` holds writes outputs. Joining the processes waits at most ``--coordinator-timeout``
seconds (default :data:`COORDINATOR_TIMEOUT_S`), then fails in one line (exit 2); so does a platform
JAX cannot start (``JAX_PLATFORMS``).

Interrupts (:func:`run_guarded`): SIGINT (Ctrl-C) and SIGTERM end a job within
:data:`INTERRUPT_DEADLINE_S` seconds with ONE stderr line ``<name>: interrupted by SIGINT: ...``
saying what is saved and the command that resumes (a job registers its checkpoints with
:func:`set_resume_hint` before its long phase), and exit status 128 + the signal's number (130,
143). A second signal ends the process at once.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import errno
import glob
import logging
import math
import os
import select
import shlex
import signal
import socket
import sys
import threading
import time
import warnings

#: Exit status of bad arguments and bad input files, for every command.
EXIT_BAD_INPUT = 2
#: What counts as bad input (CaptureError is a ValueError; ImportError: an optional extra is missing).
BAD_INPUT = (ValueError, ImportError, OSError, KeyError)
#: Inner BFGS progress every so many iterations with ``--verbose`` and no ``--progress-every``.
VERBOSE_PROGRESS_EVERY = 50
#: Indentation of the library's lines under the job's own (logger name prefix -> indent); longest prefix wins.
INDENT = {"jaxpitch.jobs": "", "jaxpitch.bfgs": "    ", "jaxpitch": "  "}
#: The indent of a study's lines (robustness, ablation, ball map): its sweeps' lines nest one level deeper.
STUDY_INDENT = {"jaxpitch.jobs": "", "jaxpitch.bfgs": "        ", "jaxpitch": "      "}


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


# ------------------------------------------------------------------------------ interrupts
#: The signals that end a job with its one line: Ctrl-C and the polite kill (a batch system's, ``kill PID``).
INTERRUPT_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Seconds from a SIGINT / SIGTERM to the end of the process at most: the main thread handles the signal
#: when a compiled call returns to Python; one that runs longer is cut short, its state is not saved
#: (the checkpoint on disk, written atomically, is the last finished outer iteration).
INTERRUPT_DEADLINE_S = 1.5


def exit_status_of(signum: int) -> int:
    """The shell's exit status of a process ended by signal ``signum``: 128 + its number (130, 143)."""
    return 128 + int(signum)


#: JAX's loggers that report an exception raised inside a host callback (with its traceback).
_CALLBACK_LOGGERS = ("jax._src.debugging", "jax._src.callback")


class _NoInterruptTracebacks(logging.Filter):
    """Drop JAX's 'callback failed' records whose exception is an interrupt (run_guarded reports it in one line)."""

    def filter(self, record):
        return not (record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt))


class JobInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM during a job; a KeyboardInterrupt, so no ``except Exception`` swallows it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


@dataclasses.dataclass(frozen=True)
class ResumeHint:
    """What an interrupted run of a job leaves (:func:`set_resume_hint`).

    checkpoints: a path or glob pattern of the job's checkpoints; flag: the option that resumes, added
    to the job's command line unless given there (None: the same command resumes).
    """

    checkpoints: str
    flag: str | None = "--resume"


#: The hint of the job running now (run_guarded starts each job without one).
_resume_hint: ResumeHint | None = None
#: The name of the job running now, for the lines written outside run_guarded's frame.
_job_name = "jaxpitch"
#: This process's number in a run of several processes (:func:`setup_parallel`), else 0.
_this_process = 0
#: What the job running now holds until it ends (its output folder's lock: :func:`hold_output`).
_held: contextlib.ExitStack | None = None


def hold_output(folder, option: str = "--out") -> None:
    """Take ``folder``'s lock (:func:`jaxpitch.files.output_lock`) until the job ends; only process 0 takes it.

    A second job on the same folder is refused at once (one line naming the folder and the holder,
    exit 2, under :func:`run_guarded`). Outside run_guarded (a library caller) the lock is held until
    the process ends.
    """
    from jaxpitch.files import output_lock

    if _this_process:  # the other processes of a run never write the folder
        return
    lock = output_lock(folder, f"{_job_name} {option} {os.fspath(folder)}", option=option)
    if _held is not None:
        _held.enter_context(lock)
    else:
        lock.__enter__()


def check_out_folder(path, option: str = "--out") -> None:
    """Raise ValueError naming ``option`` when ``path`` cannot be (or become) a writable folder.

    Checked before any work, so a file in the way or a read-only place fails in one line at once
    instead of after the computation. Used by the jobs that write a folder (and, for a file's
    folder, by ``reconstruct``).
    """
    here = os.path.abspath(path)
    while not os.path.exists(here) and os.path.dirname(here) != here:
        here = os.path.dirname(here)
    if not os.path.isdir(here):
        where = "" if here == os.path.abspath(path) else f"{here} "
        raise ValueError(f"{option} {path}: {where}is a file, not a folder")
    if not os.access(here, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: {here} is not writable")


def set_resume_hint(checkpoints, flag: str | None = "--resume") -> None:
    """Register where this job keeps its checkpoints, so an interrupt's line names them and the command to resume.

    Call it before the long phase. ``checkpoints``: a file or a glob pattern (several runs' checkpoints);
    ``flag``: the option that resumes (None: rerunning the same command resumes).
    """
    global _resume_hint
    _resume_hint = ResumeHint(os.fspath(checkpoints), flag)


def command_line(extra: str | None = None) -> str:
    """The command that started this process, as typed (``sys.orig_argv``), with ``extra`` appended unless given."""
    argv = list(sys.argv[1:])
    orig = list(getattr(sys, "orig_argv", []) or [])
    if orig and len(orig) > len(argv) and orig[len(orig) - len(argv):] == argv:
        head = orig[:len(orig) - len(argv)]
    else:
        head = [os.path.basename(sys.executable), *sys.argv[:1]]
    if extra and extra not in argv:
        argv.append(extra)
    return shlex.join(head + argv)


def interrupt_line(name: str, signum: int) -> str:
    """The one line an interrupted job writes: what is saved and the command that resumes (or reruns) it."""
    head = f"{name}: interrupted by {signal.Signals(signum).name}"
    hint = _resume_hint
    if hint is None:
        return f"{head}: nothing to resume (no checkpoint is kept); run it again with: {command_line()}"
    found = sorted(glob.glob(hint.checkpoints)) if glob.has_magic(hint.checkpoints) else (
        [hint.checkpoints] if os.path.exists(hint.checkpoints) else [])
    if _this_process:
        saved = f"process {_this_process} keeps no checkpoint (process 0 keeps the run's)"
    elif not found:
        saved = f"no outer iteration had finished, nothing is saved yet ({hint.checkpoints})"
    elif len(found) == 1:
        saved = f"the last finished outer iteration is saved in {found[0]}"
    else:
        saved = (f"the last finished outer iteration of each run is saved in {len(found)} checkpoints "
                 f"({hint.checkpoints})")
    return f"{head}: {saved}; resume with: {command_line(hint.flag)}"


def _flush_std_streams(timeout: float = 0.2) -> None:
    """Flush stdout and stderr, waiting at most ``timeout`` (a writer blocked on a full pipe holds their lock)."""
    def flush():
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
    t = threading.Thread(target=flush, daemon=True)
    t.start()
    t.join(timeout)


class _InterruptGuard:
    """While a job runs: SIGINT / SIGTERM raise :class:`JobInterrupted` in the main thread, and end the process in time.

    A Python signal handler runs only when the main thread is back in Python; a compiled JAX call
    (C++) may hold it longer. So the C-level handler also wakes a watcher thread (``signal.set_wakeup_fd``)
    which, :data:`INTERRUPT_DEADLINE_S` after the signal, writes the line itself and ends the process if
    the main thread has not (or if the interpreter's exit is held up, e.g. by device work in flight or
    the other processes of a run); it does nothing when control went back to a live caller (a library
    or a test calling run_guarded). A second signal ends the process at once: the first one restores
    the default handlers, and before the main thread has taken it the watcher ends the process. Off
    the main thread (where Python allows no handlers) the guard does nothing.
    """

    def __init__(self, name: str):
        self.name = name
        self.active = threading.current_thread() is threading.main_thread()
        self.lock = threading.Lock()
        self.written = False
        #: The signal the handler took, if any: it may have been raised inside a host callback of a
        #: compiled call (the inner BFGS progress lines), where JAX turns it into its own runtime error.
        self.received = None

    def __enter__(self):
        if not self.active:
            return self
        self.old = {s: signal.getsignal(s) for s in INTERRUPT_SIGNALS}
        self.read_fd, self.write_fd = os.pipe()
        os.set_blocking(self.write_fd, False)
        try:
            self.old_fd = signal.set_wakeup_fd(self.write_fd, warn_on_full_buffer=False)
            for s in INTERRUPT_SIGNALS:
                signal.signal(s, self._handler)
        except (ValueError, OSError):  # an embedding without signal support: plain KeyboardInterrupt handling
            self._close()
            self.active = False
            return self
        threading.Thread(target=self._watch, name="jaxpitch-interrupts", daemon=True).start()
        return self

    def __exit__(self, *exc):
        if self.active:
            for s, h in self.old.items():
                signal.signal(s, h if h is not None else signal.SIG_DFL)
            signal.set_wakeup_fd(self.old_fd)
            self._close()
        return False

    def _close(self):
        """Close the wakeup pipe's write end: the watcher reads end of file and stops."""
        if getattr(self, "write_fd", None) is not None:
            with contextlib.suppress(OSError):
                os.close(self.write_fd)
        self.write_fd = None

    def _handler(self, signum, frame):
        for s in INTERRUPT_SIGNALS:  # a second signal: the default action, the process ends at once
            signal.signal(s, signal.SIG_DFL)
        self.received = signum
        raise JobInterrupted(signum)

    def report(self, signum: int, *, direct: bool = False) -> int:
        """Write the interrupt's line once (whoever comes first: the main thread or the watcher); the exit status."""
        with self.lock:
            if not self.written:
                self.written = True
                text = interrupt_line(self.name, signum) + "\n"
                if direct:  # the watcher: past Python's buffers, which the stuck main thread may hold
                    with contextlib.suppress(OSError):
                        os.write(2, text.encode())
                else:
                    sys.stderr.write(text)
                    sys.stderr.flush()
        return exit_status_of(signum)

    def _watch(self):
        try:
            signum = self._next_signal(None)
            if signum == _CLOSED:  # the job ended without an interrupt
                return
            # until the deadline, a second signal that the stuck main thread cannot take ends the process at once
            again = self._next_signal(INTERRUPT_DEADLINE_S)
            if again == _CLOSED:  # the guard is done: the main thread took the signal and went on
                return
            with self.lock:
                force = again is not None or not self.written or not threading.main_thread().is_alive()
            if force:  # the main thread is stuck in a compiled call, or the interpreter's exit is held up
                status = self.report(signum, direct=True)
                _flush_std_streams()
                os._exit(status)
        finally:
            with contextlib.suppress(OSError):
                os.close(self.read_fd)

    def _next_signal(self, timeout):
        """The next SIGINT / SIGTERM the wakeup pipe reports within ``timeout`` s (None: no limit).

        None when the time is up first, :data:`_CLOSED` when the pipe is closed (the guard has exited).
        """
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            ready, _, _ = select.select([self.read_fd], [], [], left)
            if not ready:
                return None
            data = os.read(self.read_fd, 1)
            if not data:
                return _CLOSED
            if data[0] in INTERRUPT_SIGNALS:
                return data[0]


#: What :meth:`_InterruptGuard._next_signal` returns once the wakeup pipe is closed.
_CLOSED = -1


def run_guarded(name: str, run, args, *, indent: dict | None = None) -> int:
    """``run(args)`` with the job's logging (:func:`level_of` ``args``) and one-line warnings.

    Bad input becomes one error line and EXIT_BAD_INPUT; a platform JAX cannot start, one line naming
    ``JAX_PLATFORMS`` and EXIT_BAD_INPUT; SIGINT / SIGTERM, one line saying what is saved and how to
    resume (:func:`set_resume_hint`) and 128 + the signal's number (:class:`_InterruptGuard`).
    """
    global _resume_hint, _job_name, _this_process, _held
    _resume_hint, _job_name, _this_process = None, name, 0
    one_line_warnings(name)
    with job_logging(name, level_of(args), indent), _InterruptGuard(name) as guard, contextlib.ExitStack() as held:
        _held = held
        quiet = _NoInterruptTracebacks()
        for logger_name in _CALLBACK_LOGGERS:
            held.callback(logging.getLogger(logger_name).removeFilter, quiet)
            logging.getLogger(logger_name).addFilter(quiet)
        try:
            try:
                return run(args)
            except Exception as e:  # noqa: BLE001 - re-raised unless it is an interrupt in disguise
                if guard.received is None:
                    raise
                raise JobInterrupted(guard.received) from e
        except KeyboardInterrupt as e:  # JobInterrupted, or raised without the guard's handler (off the main thread)
            status = guard.report(getattr(e, "signum", signal.SIGINT))
            if _ends_the_process(sys._getframe(1)):
                # the interpreter's exit would wait for the compiled calls still running on the other devices
                # (JAX's exit handlers hold the GIL meanwhile, so no thread can cut it short): end now
                _flush_std_streams()
                os._exit(status)
            return status
        except BAD_INPUT as e:
            print(f"{name}: error: {' '.join(str(e).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except (RuntimeError, AssertionError):
            problem = backend_problem()
            if problem is None:
                raise
            print(f"{name}: error: {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT
        finally:
            _held = None


def _ends_the_process(frame) -> bool:
    """Whether ``frame`` (the job's ``main``) or its caller is the top level of ``__main__``: ``sys.exit(main())``.

    Then the status returned is the process's, and nothing runs after it but the interpreter's exit;
    a library or a test calling the job gets the status back instead.
    """
    for f in (frame, getattr(frame, "f_back", None)):
        if f is not None and f.f_code.co_name == "<module>" and f.f_globals.get("__name__") == "__main__":
            return True
    return False


def backend_problem() -> str | None:
    """Why JAX cannot start its platform (one line naming ``JAX_PLATFORMS``), or None when it can.

    Starts JAX's backend if it has not started: call it where the first computation would.
    """
    jax = sys.modules.get("jax")
    if jax is None:
        return None
    try:
        jax.local_devices()
        return None
    except Exception as e:  # noqa: BLE001 - any failure to start a backend: RuntimeError, or JAX's bare assertion
        why = " ".join(str(e).split()) or f"{type(e).__name__}, no backend could start"
    try:
        from jax._src import xla_bridge  # the platforms this JAX has backends for (not public API)

        known = ", ".join(sorted(xla_bridge._backend_factories)) or "none"
    except Exception:  # noqa: BLE001 - only for the message
        known = "unknown"
    setting = os.environ.get("JAX_PLATFORMS")
    where = (f"JAX_PLATFORMS={setting!r}: JAX cannot start that platform here" if setting is not None
             else "JAX cannot start a platform here")
    return (f"{where} ({why[:300]}); platforms this JAX knows: {known} (cpu always runs); "
            "unset JAX_PLATFORMS or set it to one that this machine has, e.g. JAX_PLATFORMS=cpu")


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


#: Seconds a process of a multi-process run waits for the others to join (``--coordinator-timeout``).
COORDINATOR_TIMEOUT_S = 60.0
#: Seconds between two tries to reach process 0's port while it may still be starting.
COORDINATOR_RETRY_S = 0.25
#: Seconds the join itself may take at least, when process 0's port answered just before the deadline.
JOIN_MIN_S = 5.0


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text}")
    return value


def add_parallel_options(parser: argparse.ArgumentParser) -> None:
    """The options of a run over devices and processes: ``--devices``, ``--processes``, ``--coordinator``, ...

    ``--devices N|all``, ``--processes N``, ``--coordinator HOST:PORT``, ``--process-id K``,
    ``--coordinator-timeout SECONDS``.
    """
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
    g.add_argument("--coordinator-timeout", type=positive_seconds, default=COORDINATOR_TIMEOUT_S, metavar="SECONDS",
                   help="with --processes: how long a process waits for the others to join (process 0 to answer, "
                        f"every process to register) before it fails with one line and exit {EXIT_BAD_INPUT} "
                        f"(default {COORDINATOR_TIMEOUT_S:g})")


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


def _host_port(coordinator: str) -> tuple[str, int]:
    host, _, port = coordinator.rpartition(":")
    return host.strip("[]"), int(port)


def _check_coordinator_port(coordinator: str, process_id: int, deadline: float, timeout: float) -> None:
    """Fail in one line (ValueError) where JAX would abort: XLA ends a join that times out with a fatal error.

    Process 0 must be able to listen on the port (JAX's service binds every address, ``[::]:PORT``);
    another process must reach it, tried again until ``deadline`` (``time.monotonic``; process 0 may
    start later).
    """
    host, port = _host_port(coordinator)
    if process_id == 0:
        for family, address in ((socket.AF_INET6, "::"), (socket.AF_INET, "0.0.0.0")):
            try:
                with socket.socket(family, socket.SOCK_STREAM) as s:
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as gRPC's own listener
                    s.bind((address, port))
                return
            except OSError as e:
                if family == socket.AF_INET6 and e.errno in (errno.EAFNOSUPPORT, errno.EADDRNOTAVAIL):
                    continue  # no IPv6 here: JAX's service then listens on IPv4
                raise ValueError(f"--coordinator {coordinator}: process 0 cannot listen on port {port} "
                                 f"({e.strerror or e}; another program or run uses it?); give a free port") from None
        return
    while True:
        try:
            with socket.create_connection((host, port), timeout=max(0.05, min(1.0, deadline - time.monotonic()))):
                return
        except OSError as e:
            why = e.strerror or type(e).__name__
        left = deadline - time.monotonic()
        if left <= 0:
            raise ValueError(f"--coordinator {coordinator}: no answer from process 0 within {timeout:g} s ({why}); "
                             "start process 0 with the same --processes and --coordinator, check the host and "
                             "port, or raise --coordinator-timeout")
        time.sleep(min(COORDINATOR_RETRY_S, left))


@contextlib.contextmanager
def _bounded_join(coordinator: str, n_proc: int, process_id: int, wait: float, timeout: float):
    """End the process with one line and EXIT_BAD_INPUT if the block (joining, first device query) outlasts ``wait`` s.

    JAX's own limit (``initialization_timeout``, set past this one) ends in an XLA fatal error and a
    stack dump; past the port check the wait is in C++, where no Python exception reaches, so a
    timer thread writes the line and exits.
    """
    done = threading.Event()

    def expire():
        if done.wait(wait):
            return
        who = ("the other processes did not all join" if process_id == 0
               else "process 0 answers but the run did not form")
        with contextlib.suppress(OSError):
            os.write(2, (f"{_job_name}: error: --coordinator {coordinator}: {who} within {timeout:g} s (process "
                         f"{process_id} of {n_proc}); start all {n_proc} with the same --processes and --coordinator "
                         "and their own --process-id, or raise --coordinator-timeout\n").encode())
        _flush_std_streams()
        os._exit(EXIT_BAD_INPUT)

    threading.Thread(target=expire, name="jaxpitch-join-timeout", daemon=True).start()
    try:
        yield
    finally:
        done.set()


def _require_backend() -> list:
    """JAX's local devices, starting its backend; ValueError naming ``JAX_PLATFORMS`` when it cannot start."""
    problem = backend_problem()
    if problem is not None:
        raise ValueError(problem)
    import jax

    return jax.local_devices()


def setup_parallel(args) -> Parallel:
    """Set up the devices and processes ``args`` ask for; call it before any computation.

    Reads ``args.devices`` (int or ``"all"``), ``args.processes``, ``args.coordinator``,
    ``args.process_id``, ``args.coordinator_timeout`` (:func:`add_parallel_options`; a missing
    attribute: one device, one process, :data:`COORDINATOR_TIMEOUT_S`). With one device and one
    process it only starts JAX's backend (a platform it cannot start is a ValueError naming
    ``JAX_PLATFORMS``). Otherwise, on a CPU, it sets JAX's device count (``jax_num_cpu_devices``: the
    requested count, at most one per core), then joins the processes (:func:`jax.distributed.initialize`;
    on a CPU JAX's gloo collectives carry the gathering): process 0's port must be free and the
    others must reach it, and the whole join takes at most ``coordinator_timeout`` seconds, else one
    line and exit 2 (past the port check the wait is in C++: the process ends from a timer thread).
    Then it checks the count against the devices JAX has. Raises ValueError naming the option (one
    line and exit 2 under :func:`run_guarded`).
    """
    global _this_process
    devices = getattr(args, "devices", 1)
    processes = getattr(args, "processes", None)
    coordinator = getattr(args, "coordinator", None)
    process_id = getattr(args, "process_id", None)
    timeout = getattr(args, "coordinator_timeout", COORDINATOR_TIMEOUT_S)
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
        _require_backend()
        return Parallel()
    import jax

    cores = cpu_cores()
    want = cores if devices == ALL_DEVICES else devices
    try:  # the CPU backend's device count; no effect on GPUs
        jax.config.update("jax_num_cpu_devices", min(want, cores))
    except RuntimeError:  # JAX already started in this process (a library caller): its devices are checked below
        pass
    if n_proc > 1:
        _this_process = process_id  # an interrupt's line: process 0 keeps the checkpoint
        deadline = time.monotonic() + timeout
        _check_coordinator_port(coordinator, process_id, deadline, timeout)
        # the preemption service's notifier takes SIGTERM in C++, away from the job's one-line interrupt
        jax.config.update("jax_enable_preemption_service", False)
        # one deadline for the whole wait; a port that answered just before it leaves the join a few seconds
        wait = max(deadline - time.monotonic(), min(timeout, JOIN_MIN_S))
        with _bounded_join(coordinator, n_proc, process_id, wait, timeout):
            try:
                jax.distributed.initialize(coordinator, n_proc, process_id,
                                           initialization_timeout=math.ceil(timeout) + 30)
            except Exception as e:  # noqa: BLE001 - any failure to join is reported by option, in one line
                raise ValueError(f"--coordinator {coordinator}: could not join the {n_proc} processes as process "
                                 f"{process_id} ({type(e).__name__}: {' '.join(str(e).split())[:300]})") from None
            local = _require_backend()
    else:
        local = _require_backend()
    n = len(local) if devices == ALL_DEVICES else devices
    if n > len(local):
        platform = local[0].platform
        where = (f"one per CPU core, {cores} core(s)" if platform == "cpu" and len(local) >= min(want, cores)
                 else "JAX started before --devices could set the count" if platform == "cpu" else "")
        raise ValueError(f"--devices {devices}: only {len(local)} {platform} device(s) available"
                         + (f" ({where})" if where else ""))
    return Parallel(devices=None if n == 1 and n_proc == 1 else n, process=jax.process_index(),
                    processes=jax.process_count())
