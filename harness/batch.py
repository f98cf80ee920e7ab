"""Batch runs: every episode of a suite, on an executor, with nothing lost.

::

    sctest batch scenarios/suites/default.yaml --out runs/nightly            # all cores
    sctest batch SUITE.yaml --out DIR --executor ray --address auto          # a Ray cluster
    sctest batch SUITE.yaml --out DIR --resume                               # after a crash

From Python::

    from harness.batch import run_suite
    summary = run_suite("scenarios/suites/default.yaml", "runs/nightly", executor="process")
    print(summary.passed, summary.failed, summary.errors)

The runner is the only process that appends to ``DIR/results.jsonl``: each
line is written, flushed and fsynced as its episode ends (after its step log
is in place), so a batch killed at any moment, even with SIGKILL, loses only
the episodes that were running. ``--resume`` reruns exactly the planned
episodes whose ``episode_id`` has no line yet (a torn last line is cut off
first), and refuses lines recorded under another configuration (a changed
scenario file or parameter) rather than mix them. ``DIR/suite.json`` holds
the resolved suite for reports.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from harness.errors import ConfigError, HarnessError, StaleResultsError
from harness.executors import EXECUTORS, check_episode_fn, make_executor
from harness.results import EPISODES_DIR, RESULTS_FILE, ResultsWriter, iter_results
from harness.stats import Cell, cells_from_records
from harness.suite import EpisodeSpec, Suite, load_suite

SUITE_FILE = "suite.json"


# ---------------------------------------------------------------------------
# Progress


def _fmt_duration(s: float) -> str:
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class Progress:
    """A one-line progress bar on a terminal: episodes done, failures so far, ETA.

    Silent when ``stream`` is not a terminal (or ``enabled=False``).
    """

    def __init__(
        self,
        total: int,
        *,
        done: int = 0,
        stream: IO[str] | None = None,
        enabled: bool | None = None,
        width: int = 24,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", lambda: False)()
        self.enabled = isatty if enabled is None else enabled
        self.total = total
        self.done = done
        self.start_done = done
        self.failed = 0
        self.errors = 0
        self.width = width
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, record: dict[str, Any]) -> None:
        """Count a finished episode and redraw (at most 10 times a second)."""
        self.done += 1
        if record.get("verdict") == "fail":
            self.failed += 1
        elif record.get("status") == "error":
            self.errors += 1
        now = time.monotonic()
        if now - self._last >= 0.1 or self.done == self.total:
            self._last = now
            self.draw()

    def line(self) -> str:
        """The current progress line."""
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "-" * (self.width - fill)
        elapsed = time.monotonic() - self.t0
        ran = self.done - self.start_done
        if ran and self.done < self.total:
            eta = f"ETA {_fmt_duration(elapsed / ran * (self.total - self.done))}"
        elif self.done >= self.total:
            eta = f"done in {_fmt_duration(elapsed)}"
        else:
            eta = "ETA --"
        return f"[{bar}] {self.done}/{self.total} episodes  {self.failed} failed  {self.errors} errors  {eta}"

    def draw(self) -> None:
        """Redraw the line in place."""
        if self.enabled:
            self.stream.write("\r" + self.line() + "\x1b[K")
            self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.draw()
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------------------
# Resume


def repair_results(path: Path) -> bool:
    """Cut a torn last line (a run killed while writing it) off a results file; True if it cut."""
    if not path.exists() or path.stat().st_size == 0:
        return False
    with open(path, "rb+") as fh:
        fh.seek(-1, os.SEEK_END)
        if fh.read(1) == b"\n":
            return False
        fh.seek(0)
        keep = fh.read().rfind(b"\n") + 1
        fh.truncate(keep)
    warnings.warn(f"{path}: cut off a torn last line (its episode will run again)", stacklevel=2)
    return True


def _recorded(out: Path) -> dict[str, dict[str, Any]]:
    """``episode_id -> record`` of what is already in ``out`` (first line of an id wins)."""
    done: dict[str, dict[str, Any]] = {}
    if not (out / RESULTS_FILE).exists():
        return done
    for r in iter_results(out):
        done.setdefault(str(r.get("episode_id")), r)
    return done


def _write_suite_json(out: Path, suite: Suite) -> None:
    data = suite.to_json()
    path = out / SUITE_FILE
    if path.exists():  # keep scenarios of earlier runs into the same directory
        try:
            old = json.loads(path.read_text())
            for k, v in (old.get("scenarios") or {}).items():
                data["scenarios"].setdefault(k, v)
        except (OSError, json.JSONDecodeError):
            pass
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    tmp.replace(path)


# ---------------------------------------------------------------------------
# The runner


@dataclass
class BatchSummary:
    """What a batch did.

    Attributes:
        out: the output directory.
        planned: episodes in the suite's plan.
        skipped: planned episodes already recorded (``resume``).
        ran: episodes run now.
        passed, failed, errors: verdicts over every planned episode.
        cells: the per-cell statistics and verdicts (:class:`harness.stats.Cell`).
        wall_s: wall time of this run [s].
        executor: the executor's name; workers: its parallelism.
    """

    out: Path
    suite: str
    planned: int
    skipped: int
    ran: int
    passed: int
    failed: int
    errors: int
    wall_s: float
    executor: str
    workers: int
    cells: list[Cell] = field(default_factory=list, repr=False)

    @property
    def results(self) -> Path:
        """``DIR/results.jsonl``."""
        return self.out / RESULTS_FILE

    @property
    def throughput(self) -> float:
        """Episodes run per second of wall time."""
        return self.ran / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def exit_code(self) -> int:
        """0 every cell passed, 1 a cell failed, 3 an episode errored (as ``sctest run``)."""
        if self.errors:
            return 3
        return 0 if all(c.verdict == "pass" for c in self.cells) else 1


def _prepare_out(out: Path, specs: Sequence[EpisodeSpec], resume: bool, overwrite: bool) -> set[str]:
    """Make ``out`` ready; return the ids already recorded there (``resume``)."""
    results = out / RESULTS_FILE
    has = results.exists() and results.stat().st_size > 0
    if has and overwrite:
        results.unlink()
        shutil.rmtree(out / EPISODES_DIR, ignore_errors=True)
        (out / SUITE_FILE).unlink(missing_ok=True)
        has = False
    if has and not resume:
        raise HarnessError(
            f"{out} already holds results ({results}); pass --resume to complete that batch, "
            "--overwrite to start over, or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    if not has:
        return set()
    repair_results(results)
    done = _recorded(out)
    planned = {s.episode_id: s for s in specs}
    for eid, rec in done.items():
        spec = planned.get(eid)
        if spec is not None and rec.get("config_hash") not in (None, spec.config_hash):
            raise StaleResultsError(
                f"{results}: episode {eid!r} was recorded under another configuration (a scenario, "
                "user or arbiter changed since); resume with the suite as it was, or use a fresh --out"
            )
    return {eid for eid in done if eid in planned}


def plan(
    suite: Suite | str | Path, *, check: bool = True, shard: tuple[int, int] | None = None
) -> tuple[Suite, list[EpisodeSpec]]:
    """The suite (loaded if a path) and its episodes (only shard ``(i, n)``'s, 1 <= i <= n, if given)."""
    if not isinstance(suite, Suite):
        suite = load_suite(suite, check=check)
    specs = suite.episodes()
    if shard is not None:
        i, n = shard
        if not 1 <= i <= n:
            raise ConfigError(
                f"a shard is I/N with 1 <= I <= N, got {i}/{n}", path="--shard", value=f"{i}/{n}"
            )
        specs = [s for s in specs if s.index % n == i - 1]
    return suite, specs


def parse_shard(text: str) -> tuple[int, int]:
    """``"2/4"`` -> ``(2, 4)``."""
    a, sep, b = text.partition("/")
    try:
        shard = (int(a), int(b))
    except ValueError:
        shard = (0, 0)
    if not sep or not 1 <= shard[0] <= shard[1]:
        raise ConfigError(
            f"expected I/N with 1 <= I <= N, e.g. 2/4, got {text!r}", path="--shard", value=text
        )
    return shard


def run_suite(
    suite: Suite | str | Path,
    out: str | Path,
    *,
    executor: Any = "process",
    workers: int | None = None,
    address: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    timeout: float | None = None,
    progress: bool | None = None,
    episode_fn: Callable[..., Any] | str | None = None,
    check: bool = True,
    shard: tuple[int, int] | None = None,
) -> BatchSummary:
    """Run every episode of a suite and append the results to ``out``.

    Args:
        suite: a :class:`harness.suite.Suite` or the path of a suite file.
        out: the output directory (``results.jsonl``, ``episodes/``, ``suite.json``).
        executor: ``serial``, ``process`` (default) or ``ray``, or an executor object
            (:mod:`harness.executors`), e.g. a configured ``RayExecutor``.
        workers: processes (``process``) or local CPUs (``ray``); default: all cores.
        address: the Ray cluster to join (``ray`` only); default: start a local instance.
        resume: complete a batch in ``out``: run only the planned episodes with no result yet.
        overwrite: delete the results already in ``out`` first.
        timeout: per-episode wall-clock limit [s], overriding the suite's.
        progress: draw a progress bar on stderr (default: when stderr is a terminal).
        episode_fn: replaces :func:`harness.episode.run_episode` (same signature), for
            custom loops and tests; a callable or an import string.
        check: validate the suite's scenarios and components before starting.
        shard: ``(i, n)``: run only every n-th episode of the plan, starting
            with the i-th (1-based), e.g. to split a suite over n CI jobs.

    Returns:
        A :class:`BatchSummary` over every planned episode (earlier ones included).

    Raises:
        ConfigError: the suite is invalid.
        HarnessError: ``out`` holds results and neither ``resume`` nor
            ``overwrite`` was given, or they were recorded under another configuration.
    """
    suite, specs = plan(suite, check=check, shard=shard)
    check_episode_fn(episode_fn)
    out = Path(out)
    if timeout is not None and timeout <= 0:
        raise ConfigError(f"timeout must be > 0 seconds, got {timeout}", path="--timeout")
    if address and executor != "ray":
        raise ConfigError("--address is for --executor ray", path="--address", value=address)
    from harness.registry import interactive

    sticks = sorted({u.name for u in suite.users if interactive(u.name)})
    if sticks and not (executor == "serial" or (executor == "process" and workers == 1)):
        raise ConfigError(
            f"{sticks[0]}: a person at a joystick drives one episode at a time, in this process",
            path="--executor",
            value=executor if executor != "process" else f"process with {workers or 'all'} workers",
            expected="--executor serial (or --workers 1)",
        )
    done = _prepare_out(out, specs, resume, overwrite)
    _write_suite_json(out, suite)
    todo = [s for s in specs if s.episode_id not in done]
    ex = make_executor(executor, workers=workers, address=address, episode_fn=episode_fn)
    writer = ResultsWriter(out)
    bar = Progress(len(specs), done=len(done), enabled=progress)

    def limit(spec: EpisodeSpec) -> float | None:
        return float(timeout) if timeout is not None else suite.timeout_for(spec.scenario)

    t0 = time.perf_counter()
    ran = 0
    bar.draw()
    try:
        for _spec, record, log in ex.run(todo, limit):
            writer.write(record, log)
            ran += 1
            bar.update(record)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    return summarize_dir(
        out,
        suite=suite,
        specs=specs,
        skipped=len(done),
        ran=ran,
        wall_s=wall,
        executor=ex.name,
        workers=int(ex.workers or 1),
    )


def summarize_dir(
    out: str | Path,
    *,
    suite: Suite,
    specs: Sequence[EpisodeSpec] | None = None,
    skipped: int = 0,
    ran: int = 0,
    wall_s: float = 0.0,
    executor: str = "",
    workers: int = 1,
) -> BatchSummary:
    """A :class:`BatchSummary` of the planned episodes recorded in ``out``."""
    out = Path(out)
    specs = list(specs) if specs is not None else suite.episodes()
    ids = {s.episode_id for s in specs}
    records = [r for r in _recorded(out).values() if r.get("episode_id") in ids]
    verdicts = [r.get("verdict") for r in records]
    cells = cells_from_records(records, suite.criteria, suite.spec.confidence)
    return BatchSummary(
        out=out,
        suite=suite.name,
        planned=len(specs),
        skipped=skipped,
        ran=ran,
        passed=verdicts.count("pass"),
        failed=verdicts.count("fail"),
        errors=sum(r.get("status") == "error" for r in records),
        wall_s=wall_s,
        executor=executor,
        workers=workers,
        cells=cells,
    )


# ---------------------------------------------------------------------------
# Command line


def print_summary(s: BatchSummary, file: IO[str] | None = None) -> None:
    """Print a batch's counts, its failing cells with the reasons, and where the results are."""
    file = file or sys.stdout
    print(
        f"{s.suite}: {s.planned} episodes ({s.skipped} already recorded, {s.ran} run in "
        f"{_fmt_duration(s.wall_s)} on {s.executor} x{s.workers}): {s.passed} passed, "
        f"{s.failed} failed, {s.errors} errors",
        file=file,
    )
    bad = [c for c in s.cells if c.verdict != "pass"]
    flaky = sum(c.flaky for c in s.cells)
    print(f"cells: {len(s.cells) - len(bad)}/{len(s.cells)} pass, {flaky} flaky", file=file)
    for c in bad[:20]:
        why = "; ".join(o.reason for o in c.criteria if not o.passed)
        if c.verdict == "error":
            why = f"{c.n_error}/{c.n} episodes errored" + (f"; {why}" if why else "")
        print(f"  {c.verdict.upper():5s} {c.scenario} / {c.user} / {c.arbiter}: {why}", file=file)
    if len(bad) > 20:
        print(f"  ... and {len(bad) - 20} more", file=file)
    print(f"results: {s.results}", file=file)


def cmd_batch(args: argparse.Namespace) -> int:
    """Run a suite (``sctest batch``)."""
    shard = parse_shard(args.shard) if args.shard else None
    suite, specs = plan(args.suite, check=not args.no_check, shard=shard)
    if args.dry_run:
        cells = suite.cells()
        print(
            f"{suite.name}: {len(cells)} cells x {len(suite.spec.seeds)} seeds x "
            f"{suite.spec.repetitions} repetitions = {len(specs)} episodes"
        )
        for sc, u, a in cells:
            print(f"  {sc.name} / {u.label} / {a.label}")
        return 0
    if not args.out:
        raise ConfigError("sctest batch needs --out DIR (or --dry-run)", path="--out")
    check_episode_fn(args.episode_fn, where="--episode-fn")
    show = False if args.quiet else None
    s = run_suite(
        suite,
        args.out,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        resume=args.resume,
        overwrite=args.overwrite,
        timeout=args.timeout,
        progress=show,
        episode_fn=args.episode_fn,
        check=False,
        shard=shard,
    )
    if not args.quiet:
        print_summary(s, sys.stdout)
    if args.report:
        from harness.registry import import_string

        render = import_string("reports.render:render_report", kind="report renderer")
        paths = render(args.out)
        if not args.quiet:
            print(f"report: {paths.html}")
    return s.exit_code


def add_command(sub: Any) -> None:
    """Add ``sctest batch`` to the CLI's subparsers."""
    b = sub.add_parser(
        "batch",
        help="run a suite: scenarios x users x arbiters x seeds",
        description="Run every episode of a suite and append the results to --out "
        "(exit 0: every cell passed, 1: a cell failed, 2: bad input, 3: an episode errored).",
    )
    b.add_argument("suite", help="suite YAML file")
    b.add_argument("--out", help="output directory (results.jsonl, episodes/, suite.json)")
    b.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="process",
        help="serial, process (local pool, default) or ray",
    )
    b.add_argument("--workers", type=int, help="worker processes / local Ray CPUs (default: all cores)")
    b.add_argument(
        "--address", help="Ray cluster to join, e.g. auto or ray://head:10001 (with --executor ray)"
    )
    b.add_argument("--resume", action="store_true", help="complete the batch in --out: run what is missing")
    b.add_argument("--overwrite", action="store_true", help="delete the results in --out first")
    b.add_argument("--timeout", type=float, help="per-episode wall-clock limit [s] (default: the suite's)")
    b.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    b.add_argument("--report", action="store_true", help="render DIR/report.html at the end")
    b.add_argument("--shard", metavar="I/N", help="run only the I-th of N interleaved parts of the plan")
    b.add_argument(
        "--no-check",
        action="store_true",
        help="skip the scenarios' feasibility check and the trial build of every component",
    )
    b.add_argument(
        "--dry-run", action="store_true", help="list the cells and count the episodes, run nothing"
    )
    b.add_argument(
        "--episode-fn",
        metavar="MODULE:FUNC",
        help="replace harness.episode:run_episode (same signature), for custom loops",
    )
    b.set_defaults(func=cmd_batch)


__all__ = [
    "BatchSummary",
    "Progress",
    "add_command",
    "parse_shard",
    "plan",
    "print_summary",
    "repair_results",
    "run_suite",
    "summarize_dir",
]
