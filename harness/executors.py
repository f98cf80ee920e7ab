"""Where a batch's episodes run: in this process, in a local process pool, or on Ray.

Every executor takes :class:`harness.suite.EpisodeSpec` objects and yields
``(spec, record, log)`` as episodes finish, in any order; the batch runner
(:mod:`harness.batch`), the only writer of ``results.jsonl``, records them.
An episode runs through :func:`execute`, which never raises: a component
that cannot be built, an episode function that raises, a worker that dies or
an episode that passes its wall-clock limit all become an error record with
a traceback, and the rest of the batch goes on.

- :class:`SerialExecutor`: one after the other in this process; the limit is
  a ``SIGALRM`` (it interrupts Python code, not a call stuck inside C).
- :class:`ProcessExecutor`: one worker process per core, each fed one
  episode at a time over a pipe; a worker past its episode's limit is killed
  (its stack is dumped first by :mod:`faulthandler`) and replaced.
- :class:`RayExecutor`: one Ray task per episode on a local instance or an
  existing cluster (``address``); a task past its limit is cancelled with
  ``force=True``, which kills its worker.

The same spec gives the same numbers on each: an episode's random streams
derive from its seed and names only (:func:`harness.seeding.episode_rngs`).
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import wait as mp_wait
from pathlib import Path
from typing import Any

from harness.errors import HarnessError
from harness.suite import EpisodeSpec

#: ``(spec, record, log)``: what every executor yields per finished episode.
Outcome = tuple[EpisodeSpec, dict[str, Any], Any]
#: Gives the wall-clock limit of an episode [s] (``None``: no limit).
TimeoutFor = Callable[[EpisodeSpec], "float | None"]

EXECUTORS = ("serial", "process", "ray")


class EpisodeTimeout(BaseException):  # noqa: N818 - reads as what happened
    """An episode ran past its wall-clock limit (a BaseException so components cannot swallow it)."""


# ---------------------------------------------------------------------------
# One episode, never raising


def _resolve_fn(episode_fn: Any) -> Callable[..., Any]:
    if episode_fn is None:
        from harness.episode import run_episode

        return run_episode
    if isinstance(episode_fn, str):
        from harness.registry import import_string

        return import_string(episode_fn, kind="episode function")
    return episode_fn


def check_episode_fn(episode_fn: Any, *, where: str = "episode_fn") -> None:
    """Resolve ``episode_fn`` (an import string, a callable or ``None``) now, before any episode.

    Raises:
        ConfigError: naming ``where``, when it cannot be imported or is not callable
            (otherwise every episode of the batch would error with it).
    """
    from harness.errors import ConfigError, UnknownComponentError

    try:
        fn = _resolve_fn(episode_fn)
    except UnknownComponentError as e:
        raise ConfigError(str(e), path=where, value=episode_fn) from None
    if not callable(fn):
        raise ConfigError(
            f"{episode_fn!r} is a {type(fn).__name__}, not a function",
            path=where,
            value=episode_fn,
            expected="'package.module:function' with run_episode's signature",
        )


_SCENARIOS: dict[str, Any] = {}


def _scenario(spec: EpisodeSpec) -> Any:
    key = json.dumps([spec.scenario.name, spec.scenario.data], sort_keys=True, default=str)
    sc = _SCENARIOS.get(key)
    if sc is None:
        if len(_SCENARIOS) > 64:
            _SCENARIOS.clear()
        sc = _SCENARIOS[key] = spec.scenario.build()
    return sc


def error_record(
    spec: EpisodeSpec, exc_type: str, message: str, tb: str = "", *, phase: str = "", wall_s: float = 0.0
) -> dict[str, Any]:
    """A result record (schema ``sctest.episode/1``) for an episode that could not produce its own."""
    from harness.episode import RESULT_SCHEMA

    return {
        "schema": RESULT_SCHEMA,
        "episode_id": spec.episode_id,
        "scenario": spec.scenario.name,
        "scenario_file": spec.scenario.file,
        "user": spec.user.label,
        "user_params": dict(spec.user.params),
        "arbiter": spec.arbiter.label,
        "arbiter_params": dict(spec.arbiter.params),
        "seed": spec.seed,
        "repetition": spec.repetition,
        "status": "error",
        "error": {"type": exc_type, "message": message, "phase": phase, "step": None, "traceback": tb},
        "end_reason": "error",
        "verdict": "error",
        "criteria": [],
        "metrics": {},
        "timings": {"wall_s": wall_s, "steps": 0, "sim_s": 0.0, "realtime_factor": None},
        "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def finalize(spec: EpisodeSpec, record: dict[str, Any]) -> dict[str, Any]:
    """Stamp the batch's identity on a record (id, labels, config hash, suite)."""
    record["episode_id"] = spec.episode_id
    record["config_hash"] = spec.config_hash
    record["suite"] = spec.suite
    record.setdefault("user", spec.user.label)
    record.setdefault("arbiter", spec.arbiter.label)
    return record


@contextlib.contextmanager
def _alarm(seconds: float | None) -> Iterator[None]:
    """Raise :class:`EpisodeTimeout` after ``seconds`` (main thread on POSIX only)."""
    usable = (
        seconds is not None
        and hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
    )
    if not usable:
        yield
        return

    def fire(signum: int, frame: Any) -> None:
        raise EpisodeTimeout(f"the episode ran past its wall-clock limit of {seconds:g} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))  # type: ignore[arg-type]
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def execute(spec: EpisodeSpec, episode_fn: Any = None, *, alarm: float | None = None) -> tuple[dict, Any]:
    """Build the spec's user and arbiter, run the episode, return ``(record, log)``; never raises.

    Args:
        spec: the episode.
        episode_fn: a function with :func:`harness.episode.run_episode`'s
            signature returning an object with ``record`` and ``log``, or its
            import string; default ``run_episode``.
        alarm: in-process wall-clock limit [s] (``SIGALRM``), for the serial executor.
    """
    t0 = time.perf_counter()
    phase = "setup"
    try:
        with _alarm(alarm):
            fn = _resolve_fn(episode_fn)
            from harness.registry import make_arbiter, make_user

            scenario = _scenario(spec)
            phase = "user"
            user = make_user(spec.user.name, spec.user.params, where=f"user {spec.user.label}")
            phase = "arbiter"
            arbiter = make_arbiter(
                spec.arbiter.name, spec.arbiter.params, where=f"arbiter {spec.arbiter.label}"
            )
            phase = "episode"
            res = fn(
                scenario,
                user,
                arbiter,
                seed=spec.seed,
                repetition=spec.repetition,
                user_name=spec.user.label,
                arbiter_name=spec.arbiter.label,
                user_params=dict(spec.user.params),
                arbiter_params=dict(spec.arbiter.params),
                episode_id=spec.episode_id,
            )
            record, log = dict(res.record), res.log
    except EpisodeTimeout as e:
        rec = error_record(
            spec,
            "EpisodeTimeout",
            str(e),
            traceback.format_exc(),
            phase=phase,
            wall_s=time.perf_counter() - t0,
        )
        return finalize(spec, rec), None
    except Exception as e:
        what = {
            "setup": "setting up",
            "user": "building the user",
            "arbiter": "building the arbiter",
            "episode": "the episode function",
        }[phase]
        msg = f"{what} raised {type(e).__name__}: {e}"
        rec = error_record(
            spec, type(e).__name__, msg, traceback.format_exc(), phase=phase, wall_s=time.perf_counter() - t0
        )
        return finalize(spec, rec), None
    return finalize(spec, record), log


# ---------------------------------------------------------------------------
# Executors


class SerialExecutor:
    """Runs the episodes one after the other in this process (debuggable; the baseline)."""

    name = "serial"

    def __init__(self, episode_fn: Any = None) -> None:
        self.episode_fn = episode_fn
        self.workers = 1

    def run(self, specs: Sequence[EpisodeSpec], timeout_for: TimeoutFor) -> Iterator[Outcome]:
        """Yield each episode's outcome in order."""
        for spec in specs:
            record, log = execute(spec, self.episode_fn, alarm=timeout_for(spec))
            yield spec, record, log


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when its parent exits (a killed batch leaves no hung worker).

    A forkserver's worker holds the server's "runner alive" pipe, which keeps
    the server running while any worker lives: the worker closes it, so the
    server exits with the runner and the kernel then kills the worker, even
    one stuck inside C code.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        from multiprocessing import forkserver

        fd = getattr(forkserver._forkserver, "_forkserver_alive_fd", None)
        if fd is not None:  # set in a forkserver's child only
            forkserver._forkserver._forkserver_alive_fd = None
            os.close(fd)
    except (AttributeError, OSError):
        pass
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


#: Thread-pool sizes a worker inherits as 1 unless the user set them.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_main(conn: Any, episode_fn: Any, trace_path: str) -> None:
    """A process-pool worker: receive ``(spec, timeout)``, send ``(index, (record, log))``, until ``None``."""
    import faulthandler

    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # what components print (pybullet's banner) would garble the progress bar
    os.close(devnull)
    trace = open(trace_path, "w+")  # noqa: SIM115 - lives as long as the worker
    faulthandler.enable(trace)  # a crash dumps the stacks here
    try:
        conn.send(("ready", os.getpid()))
    except (BrokenPipeError, EOFError, OSError):
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            break  # the parent is gone
        if msg is None:
            break
        spec, timeout = msg
        trace.seek(0)
        trace.truncate()
        if timeout:
            faulthandler.dump_traceback_later(timeout, file=trace)
        out = execute(spec, episode_fn)
        faulthandler.cancel_dump_traceback_later()
        try:
            conn.send((spec.index, out))
        except (BrokenPipeError, EOFError, OSError):
            break
        except Exception as e:  # the result did not pickle
            rec = error_record(
                spec,
                type(e).__name__,
                f"the episode's result could not be sent: {e}",
                traceback.format_exc(),
                phase="result",
            )
            try:
                conn.send((spec.index, (finalize(spec, rec), None)))
            except Exception:
                break


@dataclass
class _Slot:
    proc: Any
    conn: Any
    trace: str
    spec: EpisodeSpec | None = None
    deadline: float | None = None
    limit: float | None = None
    started: float = 0.0


#: Modules a forkserver loads for its workers when the runner itself has imported them.
PRELOAD = (
    "numpy",
    "pybullet",
    "torch",
    "casadi",
    "osqp",
    "scipy.sparse",
    "harness.episode",
    "harness.world",
    "style_models.lord.user",
)


def default_start_method() -> str:
    """``forkserver`` where the platform has it (Linux), else ``spawn``."""
    return "forkserver" if sys.platform.startswith("linux") else "spawn"


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


_SIGNAL_NAMES = {-s.value: s.name for s in signal.Signals}


class ProcessExecutor:
    """A pool of worker processes on this machine, one episode per worker at a time.

    Args:
        workers: number of worker processes (default: every core this process may use).
        episode_fn: see :func:`execute`.
        start_method: multiprocessing start method. Default on Linux
            ``forkserver``: a server process imports the heavy modules the
            runner has loaded (pybullet, torch, casadi, ...) once, and every
            worker is forked from it, so a worker (a replacement after a
            timeout included) starts in milliseconds instead of re-importing
            them for seconds; like ``spawn`` (the default elsewhere) it is
            safe when the runner has threads (Ray's, a GUI's). Either way a
            worker dies with the runner, even mid-episode (Linux
            ``PR_SET_PDEATHSIG`` on its parent; a forkserver exits with the
            runner).
        grace: extra seconds past an episode's limit before its worker is killed.
    """

    name = "process"

    def __init__(
        self,
        workers: int | None = None,
        episode_fn: Any = None,
        start_method: str | None = None,
        grace: float = 1.0,
    ) -> None:
        self.workers = int(workers) if workers else default_workers()
        if self.workers < 1:
            raise HarnessError(f"workers must be >= 1, got {workers}")
        self.episode_fn = episode_fn
        self.start_method = start_method or default_start_method()
        self.grace = grace

    def _context(self) -> Any:
        ctx = mp.get_context(self.start_method)
        if self.start_method == "forkserver":
            # no effect once this process's forkserver runs (it keeps what it loaded first)
            ctx.set_forkserver_preload([__name__] + [m for m in PRELOAD if m in sys.modules])
        return ctx

    def _start(self, ctx: Any, tmp: str, n: int) -> _Slot:
        parent, child = ctx.Pipe(duplex=True)
        trace = os.path.join(tmp, f"worker-{n}.trace")
        proc = ctx.Process(
            target=_worker_main, args=(child, self.episode_fn, trace), name=f"sctest-worker-{n}"
        )
        # One worker per core: keep each one's BLAS/OpenMP pools to one thread, or
        # two workers on two cores oversubscribe them (set before the child imports numpy).
        saved = {k: os.environ.get(k) for k in _THREAD_VARS}
        for k in _THREAD_VARS:
            os.environ.setdefault(k, "1")
        try:
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child.close()
        return _Slot(proc, parent, trace)

    @staticmethod
    def _ready(slots: Sequence[_Slot], timeout: float = 120.0) -> None:
        """Wait for each new worker's hello; a worker that dies while starting is a usage error."""
        deadline = time.monotonic() + timeout
        for s in slots:
            try:
                ok = s.conn.poll(max(0.0, deadline - time.monotonic())) and s.conn.recv()[0] == "ready"
            except (EOFError, OSError):
                ok = False
            if not ok:
                s.proc.join(timeout=5)
                raise HarnessError(
                    f"a worker process failed to start (exit code {s.proc.exitcode}; its error is printed "
                    "above). Workers re-import the main script (start methods 'forkserver' and 'spawn'): "
                    'run it from a file (not stdin) and guard it with `if __name__ == "__main__":`'
                )

    @staticmethod
    def _stop(slot: _Slot, *, kill: bool) -> None:
        if kill and slot.proc.is_alive():
            slot.proc.kill()
        slot.proc.join(timeout=5)
        if slot.proc.is_alive():  # pragma: no cover - a worker that ignores SIGKILL
            slot.proc.kill()
            slot.proc.join()
        slot.conn.close()

    @staticmethod
    def _trace(slot: _Slot) -> str:
        try:
            return Path(slot.trace).read_text(errors="replace").strip()
        except OSError:
            return ""

    def run(self, specs: Sequence[EpisodeSpec], timeout_for: TimeoutFor) -> Iterator[Outcome]:
        """Yield each episode's outcome as it finishes."""
        if not specs:
            return
        ctx = self._context()
        pending = deque(specs)
        tmp = tempfile.mkdtemp(prefix="sctest-workers-")
        started = 0
        slots: list[_Slot] = []
        try:
            for _ in range(min(self.workers, len(specs))):
                slots.append(self._start(ctx, tmp, started))
                started += 1
            self._ready(slots)

            def dispatch(i: int) -> None:
                """Give slot ``i`` the next pending episode if it is idle."""
                nonlocal started
                s = slots[i]
                while s.spec is None and pending:
                    spec = pending.popleft()
                    limit = timeout_for(spec)
                    try:
                        s.conn.send((spec, limit))
                    except (BrokenPipeError, OSError):  # died while idle: replace, retry
                        self._stop(s, kill=True)
                        s = slots[i] = self._start(ctx, tmp, started)
                        started += 1
                        self._ready([s])
                        pending.appendleft(spec)
                        continue
                    s.spec, s.limit, s.started = spec, limit, time.monotonic()
                    s.deadline = s.started + limit + self.grace if limit else None

            while True:
                for i in range(len(slots)):
                    dispatch(i)
                busy = [s for s in slots if s.spec is not None]
                if not busy:
                    break
                deadlines = [s.deadline for s in busy if s.deadline is not None]
                wait_s = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
                mp_wait([s.conn for s in busy] + [s.proc.sentinel for s in busy], timeout=wait_s)
                now = time.monotonic()
                for s in busy:
                    spec = s.spec
                    if spec is None:  # pragma: no cover - busy slots hold a spec
                        continue
                    outcome: tuple[dict, Any] | None = None
                    dead = False
                    if s.conn.poll():
                        try:
                            _, outcome = s.conn.recv()
                        except (EOFError, OSError):
                            dead = True
                    elif not s.proc.is_alive():
                        dead = True
                    if outcome is not None:
                        s.spec = None
                        # the worker starts its next episode while the caller records this one
                        # (writing the step log and fsyncing the results line take milliseconds)
                        dispatch(slots.index(s))
                        yield spec, outcome[0], outcome[1]
                        continue
                    if dead:
                        s.proc.join(timeout=5)
                        code = s.proc.exitcode
                        what = _SIGNAL_NAMES.get(code, f"exit code {code}") if code is not None else "unknown"
                        msg = f"the worker process died during the episode ({what})"
                        rec = error_record(
                            spec, "WorkerDied", msg, self._trace(s), phase="episode", wall_s=now - s.started
                        )
                    elif s.deadline is not None and now >= s.deadline:
                        self._stop(s, kill=True)
                        msg = (
                            f"the episode ran past its wall-clock limit of {s.limit:g} s; "
                            "its worker was killed and replaced"
                        )
                        tb = self._trace(s) or "(no stack dump: the worker did not reach Python code)"
                        rec = error_record(
                            spec, "EpisodeTimeout", msg, tb, phase="episode", wall_s=now - s.started
                        )
                    else:
                        continue
                    if s.proc.is_alive() or not s.conn.closed:
                        self._stop(s, kill=True)
                    fresh = slots[slots.index(s)] = self._start(ctx, tmp, started)
                    started += 1
                    self._ready([fresh])
                    yield spec, finalize(spec, rec), None
        finally:
            for s in slots:
                if s.spec is None:
                    with contextlib.suppress(OSError, BrokenPipeError):
                        s.conn.send(None)
                self._stop(s, kill=s.spec is not None)
            for f in Path(tmp).glob("*"):
                f.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                os.rmdir(tmp)


def _ray_execute(spec: EpisodeSpec, episode_fn: Any, limit: float | None) -> tuple[dict, Any]:
    import faulthandler

    if limit:  # a hung task's stack lands in the Ray worker's log before it is cancelled
        faulthandler.dump_traceback_later(limit, exit=False)
    try:
        return execute(spec, episode_fn)
    finally:
        faulthandler.cancel_dump_traceback_later()


class RayExecutor:
    """Ray tasks, one per episode: a local instance, or the cluster at ``address``.

    Args:
        address: ``None`` starts a local instance (stopped at the end);
            ``"auto"`` or ``"ray://host:10001"`` / ``"host:6379"`` joins an existing cluster.
        workers: CPUs of the local instance (default: every core); with an
            address, the cluster's CPUs are used.
        episode_fn: see :func:`execute` (must be importable on the cluster's nodes).
        grace: extra seconds past an episode's limit before its task is cancelled.

    On a local instance, the driver's ``sys.path`` is given to the workers, so
    an arbiter importable here (``my_lab.arbiters:X``) is importable there.
    On a cluster, the nodes need sctest and the components installed.
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        episode_fn: Any = None,
        grace: float = 1.0,
    ) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise HarnessError(
                "the ray executor needs Ray: pip install 'ray>=2.9' (or use --executor process)"
            ) from None
        self.address = address
        self.workers = int(workers) if workers else (None if address else default_workers())
        self.episode_fn = episode_fn
        self.grace = grace

    def start(self) -> bool:
        """Start (or join) Ray unless it is running; True if this call started it.

        :meth:`run` calls it, and shuts Ray down at its end only if it started it.
        """
        import logging

        import ray

        if ray.is_initialized():
            return False
        kw: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False}
        if self.address:
            ray.init(address=self.address, **kw)
        else:
            paths = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
            ray.init(
                num_cpus=self.workers,
                include_dashboard=False,
                runtime_env={"env_vars": {"PYTHONPATH": paths}},
                **kw,
            )
        return True

    def run(self, specs: Sequence[EpisodeSpec], timeout_for: TimeoutFor) -> Iterator[Outcome]:
        """Yield each episode's outcome as it finishes."""
        if not specs:
            return
        import ray
        from ray.exceptions import RayError

        own = self.start()
        inflight: dict[Any, tuple[EpisodeSpec, float, float | None]] = {}
        try:
            capacity = max(1, int(ray.cluster_resources().get("CPU", self.workers or 1)))
            self.workers = capacity
            task = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)
            pending = deque(specs)
            while pending or inflight:
                while pending and len(inflight) < capacity:
                    spec = pending.popleft()
                    limit = timeout_for(spec)
                    ref = task.remote(spec, self.episode_fn, limit)
                    inflight[ref] = (spec, time.monotonic(), limit)
                deadlines = [t0 + lim + self.grace for (_, t0, lim) in inflight.values() if lim]
                wait_s = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=wait_s)
                for ref in ready:
                    spec, t0, _lim = inflight.pop(ref)
                    try:
                        record, log = ray.get(ref)
                    except RayError as e:
                        msg = f"the Ray task failed: {type(e).__name__}: {e}"
                        record, log = (
                            finalize(
                                spec,
                                error_record(
                                    spec,
                                    type(e).__name__,
                                    msg,
                                    str(e),
                                    phase="episode",
                                    wall_s=time.monotonic() - t0,
                                ),
                            ),
                            None,
                        )
                    yield spec, record, log
                now = time.monotonic()
                for ref, (spec, t0, lim) in list(inflight.items()):
                    if lim and now >= t0 + lim + self.grace:
                        ray.cancel(ref, force=True)
                        del inflight[ref]
                        msg = (
                            f"the episode ran past its wall-clock limit of {lim:g} s; "
                            "its Ray task was cancelled (stack dump in the worker's log)"
                        )
                        yield (
                            spec,
                            finalize(
                                spec,
                                error_record(
                                    spec, "EpisodeTimeout", msg, "", phase="episode", wall_s=now - t0
                                ),
                            ),
                            None,
                        )
        finally:
            for ref in list(inflight):  # abandoned (Ctrl-C, an error in the consumer)
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            if own:
                ray.shutdown()


def make_executor(
    name: Any, *, workers: int | None = None, address: str | None = None, episode_fn: Any = None
) -> SerialExecutor | ProcessExecutor | RayExecutor:
    """An executor by name: ``serial``, ``process`` or ``ray`` (an executor object is returned as it is)."""
    if not isinstance(name, str):
        if not callable(getattr(name, "run", None)):
            raise HarnessError(f"an executor needs a run(specs, timeout_for) method, got {name!r}")
        if episode_fn is not None:
            name.episode_fn = episode_fn
        return name
    if name == "serial":
        return SerialExecutor(episode_fn)
    if name == "process":
        return ProcessExecutor(workers, episode_fn)
    if name == "ray":
        return RayExecutor(address, workers, episode_fn)
    raise HarnessError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")


__all__ = [
    "EXECUTORS",
    "EpisodeTimeout",
    "ProcessExecutor",
    "RayExecutor",
    "SerialExecutor",
    "default_workers",
    "check_episode_fn",
    "error_record",
    "execute",
    "make_executor",
]
