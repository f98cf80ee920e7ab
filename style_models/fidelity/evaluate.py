"""The whole evaluation: record every generated user on the held-out scenes, score it, aggregate over seeds.

    from style_models.fidelity.evaluate import evaluate
    figures = evaluate(["models/lord-s0", "models/lord-s1"], "data/lord-persons", "runs/fidelity")

Steps (each MODEL directory is one training seed):

1. the synthetic recordings: the dataset (its ``train`` scenes train the
   classifiers, its held-out ``test`` scenes are what each person is
   compared with), plus *new persons* recorded for the evaluation on the
   dataset's scenes (``new_persons``, e.g. another sinusoid, a composition);
2. the *ceiling*: every synthetic person recorded again on the held-out
   scenes at other seeds, through the same figures (the generator's own
   seed-to-seed variation);
3. per model: the rows ``lord:<p>`` (each trained person), ``lord@k<K>:<u>``
   (each unseen person from K of their demonstrations, K in ``ks``, as the
   default ``lord:demos`` user: a code and its own head) and
   ``lord-opt@k<K>:<u>`` (the code alone),
   optionally ``lord-paper:<p>``, and the same for the baselines
   ``bc`` and ``cvae`` (trained here with the model's seed and driver
   capacity) drive every held-out scene for ``seeds`` seeds in pybullet;
   :func:`style_models.fidelity.figures.row_figures` scores them; the
   pre-recorded test (``prerecorded``) rolls each forward from the first
   ``prefix`` frames of recorded trajectories;
4. the spread: every scalar figure of a row as mean, standard deviation and
   the per-model values.

With ``jobs > 1`` the models to train (more LORD seeds, every baseline)
train in one pool of ``jobs`` processes while this process goes on with
what needs none of them: the new persons, the reference, the ceiling and
the LORD rows of the models given, then each baseline's rows as soon as
that baseline is trained, in the processes the training leaves (at least
this one). The rest is recorded once the pool is done. Every episode is
seeded, so the figures do not depend on the order (tested).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from harness.errors import ConfigError, DataError
from style_models.demos import MANIFEST_FILE, Demonstrations
from style_models.fidelity import figures as FG
from style_models.lord.evaluate import scenes_of

SYSTEMS = ("lord", "lord-opt", "lord-paper", "bc", "cvae")

#: New persons recorded by default: new parameter values of a built-in style, and a composition.
DEFAULT_NEW_PERSONS = (
    "slow_weaver=synthetic:sinusoid{sinusoid: {amplitude: 0.35, frequency: 0.1, random_phase: true}, "
    "variation: 0.05}",
    "shaky_weaver=synthetic:person=shaky_weaver",
)


def parse_new_person(text: str) -> tuple[str, str, dict[str, Any]]:
    """``LABEL=SPEC{yaml params}`` -> (label, spec, params).

    For example ``w2=synthetic:sinusoid{amplitude: 0.3}``.
    """
    import yaml

    label, sep, rest = text.partition("=")
    if not sep or not label or not rest:
        raise ConfigError(
            f"--new-person {text!r}: expected LABEL=SPEC or LABEL=SPEC{{key: value, ...}}",
            path="--new-person",
            value=text,
        )
    params: dict[str, Any] = {}
    if "{" in rest:
        spec, _, tail = rest.partition("{")
        try:
            params = yaml.safe_load("{" + tail) or {}
        except yaml.YAMLError as e:
            raise ConfigError(
                f"--new-person {text!r}: parameters are not YAML ({e})", path="--new-person", value=text
            ) from None
        if not isinstance(params, dict):
            raise ConfigError(f"--new-person {text!r}: parameters must be a mapping", path="--new-person")
    else:
        spec = rest
    return label.strip(), spec.strip(), params


class Scenes:
    """Scene id -> (scenario as recorded, its planner), built once each."""

    def __init__(self, demos: Demonstrations) -> None:
        self.detail = {s.id: s for split in ("train", "test") for s in scenes_of(demos, split)}
        self._cache: dict[str, tuple[Any, Any]] = {}

    def __call__(self, sid: str) -> tuple[Any, Any]:
        """The scenario and planner of scene ``sid``."""
        from harness.planner import make_planner
        from harness.scenario import load_scenario
        from style_models.recording import demo_scenario

        if sid not in self._cache:
            s = self.detail.get(sid)
            if s is None:
                raise DataError(f"scene {sid!r} is not in the dataset's manifest (scenes_detail)")
            sc = demo_scenario(load_scenario(s.scenario, check=False), s.start, s.goal, s.id, s.path_length)
            self._cache[sid] = (sc, make_planner(sc, seed=0))
        return self._cache[sid]


def _log(stream: IO[str] | None, text: str) -> None:
    if stream is not None:
        stream.write(text + "\n")
        stream.flush()


def load_demos(path: str | Path) -> Demonstrations:
    """The dataset, checked to hold held-out scenes (raises DataError naming the file)."""
    p = Path(path)
    if not p.exists():
        raise DataError(f"{p}: no such demonstrations directory")
    demos = Demonstrations.load(p)
    if not scenes_of(demos, "test"):
        raise DataError(
            f"{p / MANIFEST_FILE}: no held-out scenes in the manifest (scenes_detail with "
            "split: test); record the dataset with `sctest demos generate`"
        )
    return demos


def record(
    users: Sequence[tuple[str, dict[str, Any], str]],
    scenes: Sequence[Any],
    seeds: int,
    *,
    jobs: int = 1,
    stream: IO[str] | None = None,
    parts: Path | None = None,
) -> Demonstrations | None:
    """Record each ``(spec, params, row)`` on every scene for ``seeds`` seeds, labelled ``row``.

    Suite seeds are 1000 + s.

    The same episodes as ``style_models.lord.evaluate.record_users``; with
    ``jobs > 1`` every seed's episodes run in that many worker processes.
    ``parts``: where each user's episodes of a seed are kept as they are
    recorded (``parts/<key>/``, :func:`part_key`) and read back instead of
    driven again, so that a run that dies loses at most the seed in progress.
    """
    from style_models.recording import generate

    if not users:
        return None
    eps = []
    for seed in range(seeds):
        wheres = [parts / part_key(u, scenes, 1000 + seed) if parts is not None else None for u in users]
        got = [_read_part(w) for w in wheres]
        todo = [i for i, g in enumerate(got) if g is None]
        if todo:
            d = generate([users[i][:2] for i in todo], scenes, seed=1000 + seed, jobs=jobs)
            ds = list(d.episodes())  # generate keeps the order user x scene
            for n, i in enumerate(todo):
                got[i] = Demonstrations.from_episodes(
                    [_labelled(e, users[i][2]) for e in ds[n * len(scenes) : (n + 1) * len(scenes)]], dt=d.dt)
                if wheres[i] is not None:
                    _write_part(got[i], wheres[i])
        for i, g in enumerate(got):
            eps.extend(g.episodes())
            if stream is not None:
                again = "" if i in todo else " (recorded before)"
                stream.write(f"  in-loop {users[i][2]} seed {seed}: {g.end_reason.tolist()}{again}\n")
        if stream is not None:
            stream.flush()
    return Demonstrations.from_episodes(eps, dt=eps[0].t[1] - eps[0].t[0])


def _labelled(e: Any, label: str) -> Any:
    e.label = label
    return e


def part_key(user: tuple[str, dict[str, Any], str], scenes: Sequence[Any], seed: int) -> str:
    """What decides a user's recorded part, hashed.

    The user (spec, parameters, row), the scenes (and their scenario files' bytes), the suite seed, the
    bytes of every file a parameter names (models, demonstrations) and the code that drives them
    (``harness``, ``controllers``, ``style_models``).
    """
    import hashlib

    named = [v for v in user[1].values() if isinstance(v, str) and v and Path(v).exists()]
    files = {v: _tree_digest(Path(v)) for v in named}
    scene_list = []
    for sc in scenes:
        d = sc.to_dict() if hasattr(sc, "to_dict") else dict(sc)
        d["scenario_bytes"] = _tree_digest(Path(sc.scenario)) if Path(sc.scenario).exists() else ""
        scene_list.append(d)
    text = json.dumps({"user": list(user), "scenes": scene_list, "seed": seed, "files": files,
                       "code": _code_digest()}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _tree_digest(p: Path) -> str:
    """SHA-256 over a file's bytes, or a directory's files (names and bytes, sorted)."""
    import hashlib

    from style_models.demos import DATASET_FILE
    from style_models.lord.codecache import file_digest

    if p.is_file():
        return file_digest(p)
    if (p / MANIFEST_FILE).exists() and (p / DATASET_FILE).exists():  # a dataset: its content, not its zip's
        try:  # bytes (written anew by each run, with the time in them)
            return "demos:" + str(json.loads((p / MANIFEST_FILE).read_text())["content_hash"])
        except (OSError, ValueError, KeyError):
            pass
    h = hashlib.sha256()
    for f in sorted(x for x in p.rglob("*") if x.is_file() and not x.name.endswith(".tmp")):
        h.update(f.relative_to(p).as_posix().encode())
        h.update(file_digest(f).encode())
    return h.hexdigest()


_CODE_DIGEST: list[str] = []


def _code_digest() -> str:
    """SHA-256 of the product's Python sources, once per process.

    A recorded part is never reused across a change of the code.
    """
    import hashlib

    if not _CODE_DIGEST:
        root = Path(__file__).resolve().parents[2]
        h = hashlib.sha256()
        for pkg in ("harness", "controllers", "style_models"):
            for f in sorted((root / pkg).rglob("*.py")):
                h.update(f.relative_to(root).as_posix().encode())
                h.update(f.read_bytes())
        _CODE_DIGEST.append(h.hexdigest())
    return _CODE_DIGEST[0]


def _read_part(where: Path | None) -> Demonstrations | None:
    """The part recorded before at ``where``, if there is a readable one."""
    if where is None or not (where / MANIFEST_FILE).exists():
        return None
    try:
        return Demonstrations.load(where)
    except DataError:
        return None  # unreadable: recorded again and replaced


def _write_part(d: Demonstrations, where: Path) -> None:
    """Save a part whole: into a temporary directory, then renamed (a reader sees all of it or none)."""
    import shutil

    tmp = where.with_name(f"{where.name}.{os.getpid()}.tmp")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        d.save(tmp)
        shutil.rmtree(where, ignore_errors=True)
        os.replace(tmp, where)
    except OSError as e:  # a full disk, another run writing the same part: the run goes on without it
        shutil.rmtree(tmp, ignore_errors=True)
        import warnings

        warnings.warn(f"{where}: could not keep this recorded part ({e}); a run again records it again",
                      RuntimeWarning, stacklevel=2)


def _subset_dir(demos: Demonstrations, person: str, n: int, out: Path) -> tuple[Path, int]:
    """Save the first ``n`` train episodes of ``person`` in ``out``; returns the directory and the count."""
    m = (demos.label == person) & (demos.split == "train")
    idx = np.flatnonzero(m)[:n]
    if len(idx) == 0:
        raise DataError(f"no train demonstrations of {person!r} for its few-shot embedding")
    demos.select(np.isin(np.arange(len(demos)), idx)).save(out)
    return out, int(len(idx))


def _same_model(d: Path, config: dict[str, Any], digest: str) -> bool:
    """Whether ``d`` already holds a model trained with ``config`` on the dataset of hash ``digest``."""
    try:
        card = json.loads((d / "model.json").read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return (
        (d / "model.pt").exists()
        and card.get("config") == config
        and card.get("dataset", {}).get("content_hash") == digest
    )


def _to_json(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _to_json(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_to_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return _to_json(o.tolist())
    if isinstance(o, np.generic):
        return _to_json(o.item())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, Path):
        return str(o)
    return o


def spread(values: Sequence[float]) -> dict[str, Any]:
    """Mean, standard deviation (ddof 1 when two or more) and the values, NaNs left out of the moments."""
    v = np.array([x for x in values if x is not None], dtype=float)
    f = v[np.isfinite(v)]
    return {
        "mean": float(f.mean()) if len(f) else math.nan,
        "std": float(f.std(ddof=1)) if len(f) >= 2 else 0.0 if len(f) == 1 else math.nan,
        "values": v.tolist(),
        "n": int(len(f)),
    }


def summarise(per_model: list[dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Row -> scalar figure -> spread over the models, plus the nearest persons and dominance counts."""
    rows: dict[str, dict[str, Any]] = {}
    for figs in per_model:
        for row in figs:
            rows.setdefault(row, {})
    for row in rows:
        have = [f[row] for f in per_model if row in f]
        r: dict[str, Any] = {"imitates": have[0]["imitates"]}
        for name, path, _ in FG.SCALARS:
            r[name] = spread([FG.scalar(h, path) for h in have])
        r["nearest"] = [h["distance"]["nearest"] for h in have]
        r["dominant"] = [h["distance"]["dominant"] for h in have]
        r["majority_trajectory"] = [h["classifier_trajectory"]["majority"] for h in have]
        r["imitated_peak_hz"] = FG.scalar(have[0], ("spectrum", "imitated_peak_hz"))
        r["imitated_tremor_band_peak_hz"] = FG.scalar(have[0], ("spectrum", "imitated_tremor_band_peak_hz"))
        persons = list(have[0]["distance"]["to"])
        r["distance_to"] = {
            p: spread([h["distance"]["to"].get(p, math.nan) for h in have])["mean"] for p in persons
        }
        rows[row] = r
    return rows


def _sampled_as(card: dict[str, Any], person: str | None = None) -> dict[str, Any]:
    """How a baseline's head is drawn beside the LORD model of ``card``: as that model's.

    ``joint_hold``, and ``speed_floor``: a trained ``person``'s from the card, else that of the user's
    own demonstrations.
    """
    cfg = card["config"]
    out: dict[str, Any] = {"joint_hold": True} if cfg.get("joint_hold", False) else {}
    if cfg.get("speed_floor", False):
        from style_models.lord.user import card_floor

        out["speed_floor"] = True if person is None else card_floor(card, person, f"lord:{person}")
    return out


def _row_parts(row: str) -> tuple[str, int | None, str]:
    """``bc@k3:spastic`` -> ("bc", 3, "spastic"); ``lord:weaver`` -> ("lord", None, "weaver")."""
    head, _, person = row.partition(":")
    system, _, k = head.partition("@k")
    return system, (int(k) if k else None), person


def few_shot_table(summary: dict[str, dict[str, Any]], ks: Sequence[int]) -> dict[str, Any]:
    """System -> unseen person -> K -> the scalar means, the nearest person and whether it is right."""
    out: dict[str, Any] = {}
    for row, r in summary.items():
        system, k, person = _row_parts(row)
        if k is None:
            continue
        near = r["nearest"]
        out.setdefault(system, {}).setdefault(person, {})[str(k)] = {
            **{name: r[name]["mean"] for name, _, _ in FG.SCALARS},
            "nearest": near,
            "nearest_right": float(np.mean([n == person for n in near])) if near else math.nan,
        }
    for system in out.values():
        for by_k in system.values():
            keys = sorted(by_k, key=int)
            if len(keys) >= 2:
                a, b = by_k[keys[0]], by_k[keys[-1]]
                by_k["improves"] = {
                    "recall_trajectory": bool(b["recall_trajectory"] >= a["recall_trajectory"]),
                    "d_own": bool(b["d_own"] <= a["d_own"]),
                    "two_sample_acc": bool(abs(b["two_sample_acc"] - 0.5) <= abs(a["two_sample_acc"] - 0.5)),
                }
    return out


def targets(
    summary: dict[str, dict[str, Any]], trained: list[str], unseen: list[str], ks: Sequence[int]
) -> dict[str, Any]:
    """The issue's targets, checked on the figures (True / False per target)."""
    t: dict[str, Any] = {}
    lord = [f"lord:{p}" for p in trained if f"lord:{p}" in summary]
    t["in_loop_recall_0.9_every_trained_person"] = bool(lord) and all(
        summary[r]["recall_trajectory"]["mean"] >= 0.9 for r in lord
    )
    t["in_loop_recall_0.9_every_trained_person_among_trained"] = bool(lord) and all(
        summary[r]["recall_trajectory_trained"]["mean"] >= 0.9 for r in lord
    )
    t["in_loop_diagonal_dominance_every_trained_person"] = bool(lord) and all(
        all(d is True for d in summary[r]["dominant"]) for r in lord
    )
    k3 = [f"lord@k3:{u}" for u in unseen if f"lord@k3:{u}" in summary]
    t["few_shot_k3_nearest_right_every_unseen_person"] = bool(k3) and all(
        all(n == _row_parts(r)[2] for n in summary[r]["nearest"]) for r in k3
    )
    if len(ks) >= 2 and unseen:
        lo, hi = min(ks), max(ks)
        ok = []
        for u in unseen:
            a, b = summary.get(f"lord@k{lo}:{u}"), summary.get(f"lord@k{hi}:{u}")
            if a and b:
                ok.append(
                    b["d_own"]["mean"] <= a["d_own"]["mean"]
                    and b["recall_trajectory"]["mean"] >= a["recall_trajectory"]["mean"]
                )
        t[f"few_shot_improves_k{lo}_to_k{hi}"] = bool(ok) and all(ok)
    for base in ("bc", "cvae"):
        rows = [r for r in summary if _row_parts(r)[0] == base]
        if not rows:
            continue
        better_fs, no_worse_loop = [], []
        for r in rows:
            system, k, person = _row_parts(r)
            other = f"lord@k{k}:{person}" if k is not None else f"lord:{person}"
            if other not in summary:
                continue
            lw, bw = summary[other]["d_own"]["mean"], summary[r]["d_own"]["mean"]
            (better_fs if k is not None else no_worse_loop).append(
                lw < bw if k is not None else lw <= bw * 1.05
            )
        t[f"lord_better_than_{base}_few_shot_d_own"] = bool(better_fs) and all(better_fs)
        t[f"lord_no_worse_than_{base}_in_loop_d_own"] = bool(no_worse_loop) and all(no_worse_loop)
    return t


class _Every:
    """A worker's progress stream: its lines, named after the job, at most one every ``seconds``."""

    def __init__(self, stream: IO[str], name: str, seconds: float = 30.0) -> None:
        self.stream, self.name, self.seconds = stream, name, seconds
        self.last = -math.inf

    def write(self, text: str) -> int:
        for line in text.splitlines():
            now = time.monotonic()
            if line.strip() and now - self.last >= self.seconds:
                self.stream.write(f"  [{self.name}] {line.strip()}\n")
                self.stream.flush()
                self.last = now
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def _train_one(job: tuple[str, str, list[str], dict[str, Any], str]) -> str:
    """A worker process's share of :class:`_Training` (one thread, like the caller).

    Its progress goes to standard error, a line every 30 s, named ``<kind> <model>``.
    """
    import torch

    torch.set_num_threads(1)
    kind, demos_path, persons, cfg, out = job
    model = Path(out).name if kind == "lord" else Path(out).parent.name
    progress: Any = _Every(sys.stderr, f"{kind} {model}")
    if kind == "lord":
        from style_models.lord.config import LordConfig
        from style_models.lord.train import train

        train(load_demos(demos_path), out, LordConfig.model_validate(cfg), stream=progress, evaluate=False)
        return out
    from style_models.fidelity.baselines import train_baseline

    demos = load_demos(demos_path)
    return str(train_baseline(kind, demos, persons, cfg, out, stream=progress))  # type: ignore[arg-type]


class _Training:
    """LORD seeds and baselines training in ``jobs`` processes, started in the order given.

    The caller goes on meanwhile: :meth:`busy` says how many are still
    running, :meth:`finished` whether one is trained, :meth:`wait_one` and
    :meth:`wait` block until the next one or every one is done.

    Each is deterministic for its seed, so the models are the same as trained
    one after the other (the caller then finds and reuses them). Each finished
    model is logged to ``stream`` with its time.
    """

    def __init__(self, jobs_list: list[tuple[str, str, list[str], dict[str, Any], str]], jobs: int,
                 stream: IO[str] | None = None) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self.stream = stream
        self.t0 = time.perf_counter()
        self.pool = ProcessPoolExecutor(max_workers=max(1, min(jobs, len(jobs_list))),
                                        mp_context=mp.get_context("spawn"))
        self.futs = {self.pool.submit(_train_one, job): job for job in jobs_list}
        self.logged: set[Any] = set()

    def busy(self) -> int:
        """How many of the models are still training."""
        return sum(not f.done() for f in self.futs)

    def finished(self, out: str | Path) -> bool:
        """Whether the model bound for ``out`` is trained (False while it runs, or when it failed)."""
        return any(job[4] == str(out) and f.done() and f.exception() is None for f, job in self.futs.items())

    def log_done(self) -> None:
        """Log each model trained since the last call, with its time."""
        for f, job in self.futs.items():
            if f.done() and f not in self.logged and f.exception() is None:
                self.logged.add(f)
                _log(self.stream, f"  trained {job[0]} -> {job[4]} ({len(self.logged)}/{len(self.futs)}, "
                                  f"{time.perf_counter() - self.t0:.0f} s)")

    def wait_one(self) -> None:
        """Block until one more model is trained (or failed)."""
        from concurrent.futures import FIRST_COMPLETED, wait

        wait([f for f in self.futs if not f.done()], return_when=FIRST_COMPLETED)
        self.log_done()

    def abort(self) -> None:
        """Cancel the models not started and stop the running ones (after an error elsewhere)."""
        procs = list((getattr(self.pool, "_processes", None) or {}).values())  # no public way to stop one
        self.pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.kill()

    def wait(self) -> float:
        """Block until every model is trained (raising a worker's error); the seconds since the start."""
        from concurrent.futures import as_completed

        try:
            for fut in as_completed(self.futs):
                fut.result()
                self.log_done()
        finally:
            self.pool.shutdown(cancel_futures=True)
        return time.perf_counter() - self.t0


def _make_one(job: tuple[str, dict[str, Any]]) -> None:
    """A worker process's share of :func:`_embed_parallel`: make the user (its code lands in the cache)."""
    import torch

    from harness.registry import make_user

    torch.set_num_threads(1)
    make_user(job[0], job[1])


def _embed_parallel(specs: list[tuple[str, dict[str, Any]]], jobs: int) -> None:
    """Find the few-shot persons' codes in ``jobs`` processes before the episodes need them.

    Each lands in the code cache (``style_models.lord.codecache``), where
    the recording's own check and every worker read it instead of finding it
    again; without a cache, or with one job, there is nothing to gain.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from style_models.lord.codecache import cache_root

    if jobs <= 1 or len(specs) <= 1 or cache_root() is None:
        return
    # a person's own head is fitted under their optimised code, which it finds (and caches) first: the
    # code-alone users of the same demonstrations need no process of their own
    def who(p: dict[str, Any]) -> tuple[Any, ...]:
        return p.get("model"), p.get("demos"), p.get("k")

    adapted = {who(p) for _, p in specs if p.get("method", "adapt") == "adapt"}
    specs = [(s, p) for s, p in specs if not (p.get("method") == "optimise" and who(p) in adapted)]
    with ProcessPoolExecutor(max_workers=min(jobs, len(specs)), mp_context=mp.get_context("spawn")) as ex:
        list(ex.map(_make_one, specs))


_TASKS: list[Callable[[], Any]] = []


def _run_task(i: int) -> Any:
    import torch

    torch.set_num_threads(1)
    return _TASKS[i]()


def _side_by_side(tasks: list[Callable[[], Any]], jobs: int) -> list[Any]:
    """``[t() for t in tasks]``, in up to ``jobs`` forked processes, one thread each.

    The tasks close over this process's data (models, demonstrations, the
    reference), which a forked child shares without pickling; each runs
    single-threaded as it would here, so the numbers are the same. Where
    the platform cannot fork, or with one job, they run here in turn.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    global _TASKS
    if jobs <= 1 or len(tasks) <= 1 or "fork" not in mp.get_all_start_methods():
        return [t() for t in tasks]
    _TASKS = tasks
    try:
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=mp.get_context("fork")) as ex:
            return list(ex.map(_run_task, range(len(tasks))))
    finally:
        _TASKS = []


def evaluate(
    models: Sequence[str | Path],
    demos_path: str | Path,
    out: str | Path,
    *,
    scenes: int | None = 4,
    seeds: int = 2,
    unseen: Sequence[str] | None = None,
    jobs: int = 1,
    ks: Sequence[int] = (1, 3, 10),
    baselines: Sequence[str] = ("bc", "cvae"),
    new_persons: Sequence[str] = DEFAULT_NEW_PERSONS,
    paper: bool = False,
    window: int = 64,
    prefix: int = 64,
    horizon: int = 150,
    per_person: int = 4,
    train_seeds: int = 0,
    baseline_epochs: int | None = None,
    ceiling_seeds: int | None = None,
    plots: bool = True,
    stream: IO[str] | None = sys.stderr,
) -> dict[str, Any]:
    """Run the evaluation (see the module docstring).

    Writes ``figures.json``, ``fidelity.md`` and the plots in ``out``.

    Raises:
        DataError: a missing or malformed model or dataset, naming the file.
        ConfigError: bad options.
    """
    from style_models.lord.checkpoint import load_model
    from style_models.lord.evaluate import teacher_forced

    t_start = time.perf_counter()
    out = Path(out)
    if not models:
        raise ConfigError("give at least one MODEL directory", path="MODEL")
    for b in baselines:
        if b not in ("bc", "cvae"):
            raise ConfigError(f"unknown baseline {b!r}", path="--baselines", value=b, expected="bc, cvae")
    if seeds < 1:
        raise ConfigError("need at least one seed", path="--seeds", value=seeds, expected=">= 1")
    ks = sorted({int(k) for k in ks})
    if any(k < 1 for k in ks):
        raise ConfigError("K must be >= 1", path="--k", value=ks)
    parsed_new = [parse_new_person(t) for t in new_persons]
    # check every input before any long step
    loaded = []
    for m in models:
        model, card = load_model(m)
        loaded.append((Path(m), model, card))
    demos = load_demos(demos_path)
    trained_all = list(loaded[0][2]["persons"])
    # a training population fills the style space: trained on (baselines too), not driven, not compared with
    population = list(loaded[0][2]["config"].get("population") or [])
    trained = [p for p in trained_all if p not in population]
    for d, _, card in loaded:
        if list(card["persons"]) != trained_all:
            raise ConfigError(
                f"{d}: persons {card['persons']} differ from {loaded[0][0]}'s {trained_all}; the "
                "models of one evaluation are training seeds of one configuration",
                path="MODEL",
            )
        missing = [p for p in card["persons"] if p not in demos.labels]
        if missing:
            raise DataError(
                f"{d / 'model.json'}: persons {missing} are not in {Path(demos_path)} "
                f"(labels: {', '.join(demos.labels)})"
            )
    for label, spec, params in parsed_new:
        from harness.registry import make_user

        if label in demos.labels:
            raise ConfigError(
                f"--new-person {label!r} is already a label of the dataset", path="--new-person", value=label
            )
        make_user(spec, params, where=f"--new-person {label}")
    candidates = [p for p in [*demos.labels, *(lab for lab, _, _ in parsed_new)] if p not in trained_all]
    wanted = list(unseen) if unseen is not None else None
    bad = [u for u in wanted or [] if u not in candidates]
    if bad:
        raise ConfigError(
            f"--unseen {', '.join(bad)}: not an unseen person of this evaluation (unseen: "
            f"{', '.join(candidates) or 'none'}; trained: {', '.join(trained)})",
            path="--unseen",
            value=bad,
        )
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    # ---- more training seeds, and (with jobs > 1) every model's baselines beside them
    from style_models.fidelity.baselines import baseline_config
    from style_models.lord.config import LordConfig

    digest = demos.content_hash()
    extra: dict[str, Any] = {"epochs": baseline_epochs} if baseline_epochs else {}
    with_lidar = any(c["config"].get("clearance") for _, _, c in loaded)
    if baselines and with_lidar and "clearance" not in demos.arrays:
        # a LORD model with clearance_dropout fits codes from such data; a baseline would need the field
        extra["clearance"] = False
        _log(stream, "the demonstrations have no 'clearance' field: the baselines are trained without the "
                     "lidar input (the LORD models see it in the loop)")
    pending: list[tuple[Path, dict[str, Any]]] = []  # LORD seeds to train: (dir, config)
    if train_seeds > len(loaded):
        base_cfg = dict(loaded[0][2]["config"])
        used = {int(c["config"].get("seed", 0)) for _, _, c in loaded}
        s = int(base_cfg.get("seed", 0))
        while len(loaded) + len(pending) < train_seeds:
            s += 1
            if s in used:
                continue
            d = out / "models" / f"seed{s}"
            cfg = LordConfig.model_validate({**base_cfg, "seed": s})
            pending.append((d, cfg.model_dump()))
    configs = [dict(c["config"]) for _, _, c in loaded] + [c for _, c in pending]
    training: _Training | None = None
    pre_ready: set[str] = set()  # baselines trained before: their rows go beside the training too
    if jobs > 1 and (len(pending) + len(baselines) * len(configs)) > 1:
        # one pool for all the training, longest first (a LORD model, then a CVAE, then a BC)
        todo = [("lord", str(demos_path), list(trained_all), c, str(d)) for d, c in pending
                if not _same_model(d, c, digest)]
        from style_models.fidelity.baselines import ready as baseline_ready

        todo += [(b, str(demos_path), list(trained_all), baseline_config(c, **extra),
                  str(out / "baselines" / f"model{mi}" / b))
                 for b in sorted(baselines, key=("cvae", "bc").index) for mi, c in enumerate(configs)]
        # those trained before (in this --out, the cache or the shipped ones): taken here, not by a worker
        # loading the data
        where = {t[4]: baseline_ready(t[0], digest, t[2], t[3], t[4]) for t in todo if t[0] != "lord"}
        cached = [t for t in todo if where.get(t[4])]
        if cached:
            src = {"out": str(out / "baselines"), "cache": "the cache", "shipped": "the shipped baselines"}
            _log(stream, f"{len(cached)} baselines trained before: "
                         f"{', '.join(f'{t[0]} from {src[where[t[4]]]}' for t in cached)}")
            todo = [t for t in todo if t not in cached]
            pre_ready.update(t[4] for t in cached)
        if todo:
            _log(stream, f"training {len(todo)} models ({', '.join(t[0] for t in todo)}), "
                         f"{min(jobs, len(todo))} at a time, beside the recordings that need none of them")
            training = _Training(todo, jobs, stream)

    try:
        def free() -> int:
            """Worker processes for recordings now: the jobs the training leaves (at least this process)."""
            return max(1, jobs - training.busy()) if training is not None else jobs

        held_out = scenes_of(demos, "test")[:scenes] if scenes else scenes_of(demos, "test")
        train_scenes = scenes_of(demos, "train")
        # ---- new persons: recorded on up to max(ks) train scenes and on the held-out scenes
        new_demos = None
        if parsed_new:
            from style_models.recording import generate

            t0 = time.perf_counter()
            eps = []
            for label, spec, params in parsed_new:
                new_scenes, new_seed = train_scenes[: max(ks)] + held_out, int(demos.info.get("seed", 0))
                where = out / "recordings" / "parts" / part_key((spec, params, label), new_scenes, new_seed)
                d = _read_part(where)  # recorded by a run before this one (into the same --out)
                again = " (recorded before)" if d is not None else ""
                if d is None:
                    d = generate([(spec, params)], new_scenes, seed=new_seed, jobs=free())
                    d = Demonstrations.from_episodes([_labelled(e, label) for e in d.episodes()], dt=d.dt)
                    _write_part(d, where)
                eps.extend(d.episodes())
                _log(stream, f"recorded new person {label} ({spec}): {len(d)} episodes{again}")
            new_demos = Demonstrations.from_episodes(eps, dt=demos.dt, info=demos.info)
            new_demos.save(out / "new_persons")
            timings["record_new_persons_s"] = time.perf_counter() - t0
        synthetic = demos if new_demos is None else Demonstrations.concat([demos, new_demos])
        held_ids = {s.id for s in held_out}
        # the reference: train scenes plus the evaluated held-out scenes
        keep = (synthetic.split == "train") | np.isin(synthetic.scene, list(held_ids))
        keep &= ~np.isin(synthetic.label, population)
        synthetic = synthetic.select(keep)
        t0 = time.perf_counter()
        ref = FG.Reference(synthetic, length=window, among=trained)
        timings["reference_s"] = time.perf_counter() - t0
        unseen = [p for p in ref.persons if p not in trained and (wanted is None or p in wanted)]
        specs = {u["label"]: (u["spec"], u.get("params", {})) for u in demos.info.get("users", [])}
        specs.update({lab: (spec, params) for lab, spec, params in parsed_new})
        _log(
            stream,
            f"evaluate-style: {len(loaded) + len(pending)} model(s), trained {trained}, unseen {unseen}, "
            f"{len(held_out)} held-out scenes x {seeds} seeds, K = {ks}, baselines {list(baselines)}",
        )

        # ---- the ceiling: the synthetic persons again, other seeds
        t0 = time.perf_counter()
        ceiling_users = [(specs[p][0], specs[p][1], f"synthetic:{p}") for p in ref.persons if p in specs]
        ceiling = record(ceiling_users, held_out, ceiling_seeds or seeds, jobs=free(), stream=stream,
                         parts=out / "recordings" / "parts")
        ceiling_rows = (FG.row_figures(ref, ceiling, {f"synthetic:{p}": p for p in ref.persons})
                        if ceiling else {})
        if ceiling is not None:
            ceiling.save(out / "recordings" / "ceiling")
        timings["ceiling_s"] = time.perf_counter() - t0

        # ---- demonstrations the few-shot users and the CVAE read
        fs_dirs: dict[tuple[str, int], tuple[Path, int]] = {}
        for u in unseen:
            for k in ks:
                fs_dirs[(u, k)] = _subset_dir(synthetic, u, k, out / "few_shot" / u / f"k{k}")
        person_dirs = {p: _subset_dir(synthetic, p, 10**6, out / "persons" / p) for p in trained}

        from style_models.fidelity.baselines import FEW_SHOT_TARGET, TARGET, train_baseline

        def rows_of(mp: dict[str, Any], card: dict[str, Any],
                    bdirs: dict[str, Path]) -> list[tuple[str, dict[str, Any], str]]:
            """A model's rows, ``(spec, params, row)``: LORD's and those of the baselines in ``bdirs``."""
            users: list[tuple[str, dict[str, Any], str]] = []
            sampled = _sampled_as(card)  # the baselines' head is drawn as the LORD model's
            for p in trained:
                users.append((f"lord:{p}", mp, f"lord:{p}"))
                if paper:
                    users.append((f"lord-paper:{p}", mp, f"lord-paper:{p}"))
                if "bc" in bdirs:
                    users.append((TARGET, {"model": str(bdirs["bc"]), "person": p, **_sampled_as(card, p)},
                                  f"bc:{p}"))
                if "cvae" in bdirs:
                    pd, n = person_dirs[p]
                    cvae = {"model": str(bdirs["cvae"]), "demos": str(pd), "k": n, **sampled}
                    users.append((TARGET, cvae, f"cvae:{p}"))
            for u in unseen:
                for k in ks:
                    d, n = fs_dirs[(u, k)]
                    users.append((FEW_SHOT_TARGET, {**mp, "demos": str(d), "k": n}, f"lord@k{k}:{u}"))
                    if not card["config"].get("hand_rows"):  # the default is the code alone there
                        users.append((FEW_SHOT_TARGET, {**mp, "demos": str(d), "k": n, "method": "optimise"},
                                      f"lord-opt@k{k}:{u}"))
                    for b, bd in bdirs.items():
                        users.append((TARGET, {"model": str(bd), "demos": str(d), "k": n, **sampled},
                                      f"{b}@k{k}:{u}"))
            return users

        def drive(users: list[tuple[str, dict[str, Any], str]], jobs_now: int) -> Demonstrations | None:
            # the few-shot codes first, largest K first, in parallel: the cache hands them to every process
            few = sorted((u for u in users if u[0] == FEW_SHOT_TARGET), key=lambda u: -int(u[1]["k"]))
            _embed_parallel([(spec, params) for spec, params, _ in few], jobs_now)
            return record(users, held_out, seeds, jobs=jobs_now, stream=stream,
                          parts=out / "recordings" / "parts")

        # ---- while the baselines train: the rows that need none of them (LORD's, of the models given), then
        # each baseline's rows as soon as it is trained, in the processes the training leaves
        early: dict[int, list[Demonstrations]] = {}
        driven: dict[int, set[str]] = {mi: set() for mi in range(len(loaded))}
        if training is not None:
            t0 = time.perf_counter()
            while True:
                training.log_done()
                batch = None
                for mi, (mdir, _, mcard) in enumerate(loaded):  # the models given (pending ones loaded later)
                    ready = {b: out / "baselines" / f"model{mi}" / b for b in baselines}
                    ready = {b: d for b, d in ready.items() if training.finished(d) or str(d) in pre_ready}
                    users = [u for u in rows_of({"model": str(mdir)}, mcard, ready) if u[2] not in driven[mi]]
                    if users:
                        batch = (mi, mdir, users)
                        break
                if batch is None:
                    if not training.busy():
                        break
                    training.wait_one()
                    continue
                mi, mdir, users = batch
                _log(stream, f"model{mi} ({mdir}): {len(users)} users x {len(held_out)} scenes x {seeds} "
                             "seeds, beside the training")
                g = drive(users, free())
                driven[mi].update(row for _, _, row in users)
                if g is not None:
                    early.setdefault(mi, []).append(g)
            timings["in_loop_beside_training_s"] = time.perf_counter() - t0
            timings["train_parallel_s"] = training.wait()
    except BaseException:  # a failure here: stop the training too rather than wait for it at exit
        if training is not None:
            training.abort()
        raise
    for d, c in pending:
        if not _same_model(d, c, digest):
            from style_models.lord.train import train

            _log(stream, f"training LORD seed {c['seed']} -> {d}")
            t0 = time.perf_counter()
            train(demos, d, LordConfig.model_validate(c), stream=None, evaluate=False)
            timings[f"train_lord_seed{c['seed']}_s"] = time.perf_counter() - t0
        model, card = load_model(d)
        loaded.append((d, model, card))

    per_model: list[dict[str, Any]] = []
    offline_tasks: list[Callable[[], tuple[dict[str, Any], dict[str, float]]]] = []
    gens: list[Demonstrations | None] = []
    scene_cache = Scenes(demos)
    for mi, (mdir, model, card) in enumerate(loaded):
        tag = f"model{mi}"
        mres: dict[str, Any] = {"dir": str(mdir), "seed": int(card["config"].get("seed", 0))}
        # baselines of the same capacity and seed
        bdirs: dict[str, Path] = {}
        for b in baselines:
            t0 = time.perf_counter()
            cfg = baseline_config(card["config"], **extra)
            bdirs[b] = train_baseline(b, demos, trained_all, cfg, out / "baselines" / tag / b, stream=None)
            timings[f"{tag}_train_{b}_s"] = time.perf_counter() - t0
        mp = {"model": str(mdir)}
        users = rows_of(mp, card, bdirs)
        rest = [u for u in users if u[2] not in driven.get(mi, set())]
        _log(stream, f"{tag} ({mdir}): {len(rest)} users x {len(held_out)} scenes x {seeds} seeds")
        t0 = time.perf_counter()
        gen = drive(rest, jobs)
        parts = early.get(mi, []) + ([gen] if gen is not None else [])
        if parts:
            gen = Demonstrations.from_episodes([e for g in parts for e in g.episodes()], dt=parts[0].dt)
        timings[f"{tag}_in_loop_s"] = time.perf_counter() - t0
        rows = {row: _row_parts(row)[2] for _, _, row in users}
        mres["rows"] = FG.row_figures(ref, gen, rows) if gen is not None else {}
        if gen is not None:
            gen.save(out / "recordings" / tag)
        gens.append(gen)
        # style codes: trained persons and few-shot persons (LORD), for the projection
        from harness.registry import make_user
        from style_models.lord.user import person_code

        codes = {f"lord:{p}": person_code(model, card, p, "codes").tolist() for p in trained}
        for u in unseen:
            for k in ks:
                d, n = fs_dirs[(u, k)]
                codes[f"lord@k{k}:{u}"] = np.asarray(  # the code alone: the same code, no head to fit
                    make_user(f"lord:demos={d}", {**mp, "k": n, "method": "optimise"}).code
                ).tolist()
        mres["codes"] = codes
        # teacher-forced on the held-out windows (one-step error, style-swap effect) and the pre-recorded
        # test: single-threaded, so every model's run side by side once the loop is done (_side_by_side)

        def offline(
            model: Any = model, card: dict[str, Any] = card, mp: dict[str, Any] = mp,
            bdirs: dict[str, Path] = bdirs, keep: bool = mi == 0,
        ) -> tuple[dict[str, Any], dict[str, float]]:
            res: dict[str, Any] = {}
            took: dict[str, float] = {}
            t0 = time.perf_counter()
            res["teacher_forced"] = teacher_forced(model, card, demos)
            took["teacher_forced_s"] = time.perf_counter() - t0
            if prefix > 0:
                t0 = time.perf_counter()
                res["prerecorded"] = _prerecorded(mp, card, bdirs, person_dirs, trained, demos,
                                                  scene_cache, ref,
                                                  prefix=prefix, horizon=horizon, per_person=per_person,
                                                  paper=paper, keep_examples=keep)
                took["prerecorded_s"] = time.perf_counter() - t0
            return res, took

        offline_tasks.append(offline)
        per_model.append(mres)

    t0 = time.perf_counter()
    for mi, (mres, (res, took)) in enumerate(zip(per_model, _side_by_side(offline_tasks, jobs), strict=True)):
        mres.update(res)
        timings.update({f"model{mi}_{k}": v for k, v in took.items()})
    timings["offline_s"] = time.perf_counter() - t0

    summary = summarise([m["rows"] for m in per_model])
    ceiling_summary = summarise([ceiling_rows]) if ceiling_rows else {}
    pre_summary = _prerecorded_summary(per_model)
    examples = per_model[0].get("prerecorded", {}).pop("examples", {}) if per_model else {}
    for m in per_model:
        m.get("prerecorded", {}).pop("examples", None)
    result: dict[str, Any] = {
        "schema": "sctest.fidelity/1",
        "command": {
            "jobs": jobs,
            "models": [str(d) for d, _, _ in loaded],
            "demos": str(demos_path),
            "scenes": len(held_out),
            "seeds": seeds,
            "ceiling_seeds": ceiling_seeds or seeds,
            "ks": ks,
            "baselines": list(baselines),
            "new_persons": list(new_persons),
            "paper": paper,
            "window": window,
            "prefix": prefix,
            "horizon": horizon,
            "per_person": per_person,
        },
        "dataset": {
            "path": str(demos_path),
            "content_hash": digest,
            "episodes": len(demos),
            "labels": demos.labels,
        },
        "persons": {"trained": trained, "population": population, "unseen": unseen,
                    "classifier_classes": ref.persons},
        "held_out_scenes": [s.id for s in held_out],
        "few_shot_k_used": {f"{u}@k{k}": n for (u, k), (_, n) in fs_dirs.items()},
        "ceiling": {
            "classifier_on_dataset_held_out": FG.ceiling_figures(ref),
            "rows": ceiling_rows,
            "summary": ceiling_summary,
        },
        "models": per_model,
        "summary": summary,
        "few_shot": few_shot_table(summary, ks),
        "prerecorded": pre_summary,
        "targets": targets(summary, trained, unseen, ks),
    }
    timings["total_s"] = time.perf_counter() - t_start
    result["timings"] = timings
    from style_models.fidelity.report import markdown

    (out / "figures.json").write_text(json.dumps(_to_json(result), indent=2, allow_nan=False) + "\n")
    (out / "fidelity.md").write_text(markdown(result))
    if plots:
        from style_models.fidelity.plots import draw_all

        t0 = time.perf_counter()
        result["plots"] = draw_all(
            result, ref, synthetic, gens[0] if gens else None, ceiling, examples, scene_cache, out
        )
        result["timings"]["plots_s"] = time.perf_counter() - t0
        (out / "figures.json").write_text(json.dumps(_to_json(result), indent=2, allow_nan=False) + "\n")
        (out / "fidelity.md").write_text(markdown(result))
    _log(
        stream,
        f"evaluate-style: wrote {out / 'figures.json'}, {out / 'fidelity.md'}"
        + (f" and {len(result.get('plots', []))} plots" if plots else "")
        + f" in {result['timings']['total_s']:.0f} s",
    )
    return result


def _prerecorded(
    mp: dict[str, Any],
    card: dict[str, Any],
    bdirs: dict[str, Path],
    person_dirs: dict[str, tuple[Path, int]],
    trained: list[str],
    demos: Demonstrations,
    scene_cache: Scenes,
    ref: FG.Reference,
    *,
    prefix: int,
    horizon: int,
    per_person: int,
    paper: bool,
    keep_examples: bool,
) -> dict[str, Any]:
    from harness.registry import make_user
    from style_models.fidelity.baselines import BaselineConfig, BaselineUser
    from style_models.fidelity.prerecorded import ConstantVelocity, prerecorded_test

    sampled = _sampled_as(card)  # the baselines' head is drawn as the LORD model's
    users: dict[str, Any] = {}
    for p in trained:
        users[f"lord:{p}"] = (lambda p=p: make_user(f"lord:{p}", mp), p)
        if paper:
            users[f"lord-paper:{p}"] = (lambda p=p: make_user(f"lord-paper:{p}", mp), p)
        if "bc" in bdirs:
            users[f"bc:{p}"] = (
                lambda p=p: BaselineUser(BaselineConfig(model=str(bdirs["bc"]), person=p,
                                                        **_sampled_as(card, p))), p)
        if "cvae" in bdirs:
            pd, n = person_dirs[p]
            users[f"cvae:{p}"] = (
                lambda pd=pd, n=n: BaselineUser(
                    BaselineConfig(model=str(bdirs["cvae"]), demos=str(pd), k=n, **sampled)),
                p,
            )
        users[f"const-velocity:{p}"] = (ConstantVelocity, p)
    res = prerecorded_test(users, demos, scene_cache, prefix=prefix, horizon=horizon, per_person=per_person)
    rolled = res.pop("rolled")
    style = {}
    if rolled is not None:
        rows = {r: users[r][1] for r in users if np.any(rolled.label == r)}
        figs = FG.row_figures(ref, rolled, rows)
        for r, f in figs.items():
            style[r] = {
                "recall_trajectory": f["classifier_trajectory"]["recall"],
                "recall_command": f["classifier_command"]["recall"],
                "peak_hz": f["spectrum"]["peak_hz"],
                "imitated_peak_hz": f["spectrum"]["imitated_peak_hz"],
                "windows": f["windows"],
            }
    res["style_over_horizon"] = style
    if not keep_examples:
        res.pop("examples", None)
    return res


def _prerecorded_summary(per_model: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    have = [m["prerecorded"] for m in per_model if "prerecorded" in m]
    if not have:
        return out
    for row in have[0]["rows"]:
        r: dict[str, Any] = {"imitates": have[0]["rows"][row]["imitates"]}
        for split in ("train", "test"):
            for fig in ("ade", "fde"):
                r[f"{split}_{fig}"] = spread(
                    [h["rows"].get(row, {}).get(split, {}).get(fig, math.nan) for h in have]
                )
        for fig in ("recall_trajectory", "recall_command", "peak_hz"):
            r[f"horizon_{fig}"] = spread(
                [h["style_over_horizon"].get(row, {}).get(fig, math.nan) for h in have]
            )
        out[row] = r
    return out
