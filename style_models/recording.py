"""Recording demonstrations: scenes, users and the pass-through arbiter in the pybullet loop.

A *scene* is a scenario file with one start/goal pair: the scenario's own
(``nominal``) or one drawn at random in its free space from a seed. Scenes,
not episodes, are split into train and test, so a held-out window never
comes from a room-and-route a model was trained on. Every user drives every
scene once; the episode seeds come from ``harness.seeding`` (suite seed,
scene id, user spec), so a dataset is reproducible from its seed.

The recorder is :func:`harness.episode.run_episode` itself (pybullet, the
pass-through arbiter), with a thin wrapper around the user that keeps what
the user saw at each step (the plan, the preview) and the stick deflection.
Demonstrations end the way people end them: the scene's termination is set
so that reaching the goal does not cut the episode short; the user slows,
lets go of the stick and the chair rests; the recording keeps ``rest_tail``
seconds of rest and drops the rest of the wait.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from harness.errors import ConfigError, DataError
from harness.scenario import Scenario, load_scenario
from harness.seeding import stable_hash
from harness.types import Command, Observation, wrap_angle
from style_models.base import clearance as seen_clearance
from style_models.demos import Demonstrations, Episode

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = ROOT / "scenarios"

#: Scenarios scenes are drawn from by default: rooms with space to show a style.
DEFAULT_SCENARIOS = ("open_room", "cluttered_room", "office")

#: Planning margin [m] of demonstration scenes (0.05 in the starter scenarios): routes
#: keep clear of gaps a person would not squeeze through with a soft hand.
DEMO_MARGIN = 0.2

#: Seconds of rest at the goal kept at the end of each demonstration.
REST_TAIL = 1.0
#: Speeds below which the chair counts as at rest [m/s], [rad/s].
REST_V, REST_W = 0.02, 0.05


@dataclass(frozen=True)
class Scene:
    """A scenario with one start/goal pair.

    Attributes:
        id: ``<scenario>@<index>``, unique in a dataset (``open_room@3``).
        scenario: path of the scenario file.
        start, goal: poses ``[x, y, theta]``.
        split: ``train`` or ``test``.
        kind: ``nominal`` (the scenario's own pair) or ``random``.
        path_length: planned path length from start to goal [m].
    """

    id: str
    scenario: str
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    split: str = "train"
    kind: str = "random"
    path_length: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON form for the manifest (the scenario path relative to the project, where it lies in it)."""
        d = asdict(self)
        try:
            d["scenario"] = str(Path(self.scenario).resolve().relative_to(ROOT))
        except ValueError:
            pass
        return d


def resolve_scenario(name: str) -> Path:
    """A scenario file from a path or a name in ``scenarios/`` (``open_room``)."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    q = SCENARIO_DIR / f"{name}.yaml"
    if q.exists():
        return q
    known = sorted(f.stem for f in SCENARIO_DIR.glob("*.yaml"))
    raise ConfigError(
        f"no scenario {name!r}",
        path="scenarios",
        value=name,
        expected=f"a YAML file or one of {', '.join(known)}",
    )


def demo_scenario(
    sc: Scenario, start: Sequence[float], goal: Sequence[float], name: str, path_length: float = math.nan
) -> Scenario:
    """``sc`` with this start/goal, no randomisation, and a termination that lets the chair rest.

    The planner keeps at least :data:`DEMO_MARGIN` from obstacles, so that
    routes avoid gaps only a stiff controller threads.

    Reaching the goal does not end the episode; it ends when the path
    length remaining has changed by less than 5 cm over 8 s (the chair has
    rested at the goal, or is stuck), or at a time limit generous enough for
    the slowest built-in style.
    """
    data = sc.model_dump()
    data["name"] = name
    data["start"] = {"x": float(start[0]), "y": float(start[1]), "theta": float(start[2])}
    data["goal"].update(x=float(goal[0]), y=float(goal[1]), theta=float(goal[2]))
    data["randomize"] = {}
    data["planner"]["margin"] = max(float(data["planner"].get("margin", 0.0)), DEMO_MARGIN)
    data["termination"] = {
        "stop_at_goal": False,
        "stuck_time": 8.0,
        "stuck_distance": 0.05,
        "stop_on_collision": False,
    }
    length = path_length if math.isfinite(path_length) else 1.5 * math.dist(start[:2], goal[:2])
    data["time_limit"] = float(min(240.0, 30.0 + length / 0.12))
    out = Scenario.model_validate(data)
    out._source = sc.source
    return out


# --------------------------------------------------------------------------- scenes


def _clearance(sc: Scenario, xy: np.ndarray) -> float:
    """Distance [m] from ``xy`` to the nearest static obstacle or room bound."""
    b = sc.map.bounds
    d = min(xy[0] - b.xmin, b.xmax - xy[0], xy[1] - b.ymin, b.ymax - xy[1])
    for _, box in sc.static_boxes():
        cx, cy, hx, hy, yaw = box
        c, s = math.cos(yaw), math.sin(yaw)
        px, py = xy[0] - cx, xy[1] - cy
        lx, ly = abs(c * px + s * py) - hx, abs(-s * px + c * py) - hy
        d = min(d, math.hypot(max(lx, 0.0), max(ly, 0.0)) + min(max(lx, ly), 0.0))
    for _, cyl in sc.static_circles():
        d = min(d, math.hypot(xy[0] - cyl[0], xy[1] - cyl[1]) - cyl[2])
    for m in sc.map.moving:
        pts = np.asarray(m.path, dtype=float)
        for a, bb in zip(pts[:-1], pts[1:], strict=True):
            seg = bb - a
            u = float(np.clip(np.dot(xy - a, seg) / max(1e-12, np.dot(seg, seg)), 0, 1))
            d = min(d, float(np.linalg.norm(xy - (a + u * seg))) - m.radius)
    return d


def _path_info(sc: Scenario) -> tuple[float, float]:
    """Planned path length [m] and initial direction [rad] from the scenario's start (raises if none)."""
    from harness.feasibility import check_feasible
    from harness.planner import make_planner

    check_feasible(sc)
    planner = make_planner(sc, seed=0)
    x, y = sc.start.x, sc.start.y
    length = float(planner.remaining_length(x, y))
    pv = planner.preview(x, y)
    d = pv[min(2, len(pv) - 1)] - np.array([x, y])
    heading = math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-6 else sc.start.theta
    return length, heading


def draw_scenes(
    scenarios: Sequence[str | Path],
    n: int,
    *,
    seed: int = 0,
    test_fraction: float = 0.2,
    n_test: int | None = None,
    nominal: bool = True,
    distance: tuple[float, float] = (4.0, 10.0),
    clearance: float = 0.7,
    heading_jitter: float = 0.6,
) -> list[Scene]:
    """Draw ``n`` scenes from ``scenarios``, cycling through them.

    Args:
        scenarios: scenario files or names in ``scenarios/``.
        n: number of scenes.
        seed: scenes depend only on (seed, index, scenario name).
        test_fraction: share of scenes held out (at least one when n >= 2).
        n_test: exact number of held-out scenes (overrides ``test_fraction``).
        nominal: the first scene of each scenario uses its own start/goal.
        distance: range of straight-line start-goal distances for random pairs [m].
        clearance: minimum distance of start and goal from obstacles [m].
        heading_jitter: start heading is the path's initial direction plus
            a uniform draw in +-this [rad].

    Raises:
        ConfigError: when a scenario gives no feasible pair in 300 tries.
    """
    if n < 1:
        raise ConfigError("need at least one scene", path="scenes", value=n, expected=">= 1")
    files = [resolve_scenario(str(s)) for s in scenarios]
    if not files:
        raise ConfigError("no scenario to draw scenes from", path="scenarios", value=list(scenarios))
    loaded = [load_scenario(f, check=False) for f in files]
    from harness.errors import InfeasibleScenarioError, PlanningError

    out: list[Scene] = []
    for i in range(n):
        j = i % len(files)
        sc, f = loaded[j], files[j]
        sid = f"{f.stem}@{i}"
        rng = np.random.default_rng(
            np.random.SeedSequence([int(seed) & 0xFFFFFFFF, stable_hash("scene", f.stem, i)])
        )
        if nominal and i < len(files):
            start, goal = sc.start.as_array(), sc.goal.as_array()
            length, _ = _path_info(demo_scenario(sc, start, goal, sid))
            out.append(
                Scene(
                    sid,
                    str(f),
                    tuple(start.tolist()),
                    tuple(goal.tolist()),
                    kind="nominal",
                    path_length=length,
                )
            )
            continue
        b = sc.map.bounds
        for _ in range(300):
            p = rng.uniform([b.xmin, b.ymin], [b.xmax, b.ymax], size=(2, 2))
            gth = float(rng.uniform(-math.pi, math.pi))
            jit = float(rng.uniform(-heading_jitter, heading_jitter))
            dist = float(np.hypot(*(p[1] - p[0])))
            if not distance[0] <= dist <= distance[1]:
                continue
            if _clearance(sc, p[0]) < clearance or _clearance(sc, p[1]) < clearance:
                continue
            start = np.array([p[0, 0], p[0, 1], 0.0])
            goal = np.array([p[1, 0], p[1, 1], gth])
            try:
                length, heading = _path_info(demo_scenario(sc, start, goal, sid))
            except (InfeasibleScenarioError, PlanningError):
                continue
            start[2] = wrap_angle(heading + jit)
            try:
                _path_info(demo_scenario(sc, start, goal, sid))
            except (InfeasibleScenarioError, PlanningError):
                continue
            out.append(Scene(sid, str(f), tuple(start.tolist()), tuple(goal.tolist()), path_length=length))
            break
        else:
            raise ConfigError(
                f"no feasible start/goal pair {distance[0]}-{distance[1]} m apart with {clearance} m "
                f"clearance in 300 tries",
                file=str(f),
                path="scenes",
                value=sid,
                expected="a larger room, a shorter distance range or a smaller clearance",
            )
    k = n_test if n_test is not None else (max(1, int(round(test_fraction * n))) if n >= 2 else 0)
    if not 0 <= k < n or (n >= 2 and k == 0 and test_fraction > 0):
        raise ConfigError(f"cannot hold out {k} of {n} scenes", path="test_fraction", value=test_fraction)
    test_idx = set(_held_out(n, k))
    return [Scene(**{**asdict(s), "split": "test" if i in test_idx else "train"}) for i, s in enumerate(out)]


def _held_out(n: int, k: int) -> list[int]:
    """The last ``k`` of ``n`` scenes: consecutive, so they cycle through every scenario."""
    return list(range(n - k, n)) if k > 0 else []


# --------------------------------------------------------------------------- recording


class RecordingUser:
    """Wraps a user; keeps, per step, what it saw (plan, preview, clearance) and its deflection."""

    def __init__(self, user: Any) -> None:
        self.user = user
        self.rows: list[tuple[np.ndarray, np.ndarray, float, float, np.ndarray]] = []

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Forward, and start a new record."""
        self.rows = []
        self.user.reset(scenario, rng)

    def act(self, obs: Observation) -> Command:
        """Forward, and keep the plan, preview, clearance and deflection of this step."""
        cmd = self.user.act(obs)
        info = cmd.info or {}
        prof = obs.profile
        jx = info.get("jx")
        jy = info.get("jy")
        if jx is None or jy is None:  # a user without a stick: express the command as one
            jx, jy = command_to_joystick(cmd.v, cmd.omega, prof.v_max, prof.v_min, prof.omega_max)
        self.rows.append(
            (np.array(obs.plan, dtype=float), np.array(obs.preview, dtype=float), float(jx), float(jy),
             seen_clearance(obs))
        )
        return cmd


def command_to_joystick(
    v: float, omega: float, v_max: float, v_min: float, omega_max: float
) -> tuple[float, float]:
    """The deflection that :meth:`ChairProfile.from_joystick` maps to ``(v, omega)`` (clamped)."""
    jx = v / v_max if v >= 0 else (v / -v_min if v_min < 0 else 0.0)
    return float(np.clip(jx, -1, 1)), float(np.clip(omega / omega_max, -1, 1))


def episode_from_log(
    log: Any,
    rows: Sequence[tuple[np.ndarray, np.ndarray, float, float, np.ndarray]],
    *,
    goal: np.ndarray,
    tolerance: float,
    label: str,
    scene: str,
    split: str,
    user: str,
    seed: int,
    end_reason: str,
    meta: dict[str, Any] | None = None,
    rest_tail: float = REST_TAIL,
) -> Episode:
    """Frames from a step log and the recorded rows (see ``style_models.demos`` for the layout)."""
    n = min(len(log), len(rows))
    if n < 1:
        raise DataError(f"scene {scene}, user {user}: the episode recorded no step ({end_reason})")
    dt = float(log.dt)
    pose = np.concatenate([log.pose[:n], np.asarray(log.final_pose, dtype=float)[None]])
    if n < len(log):
        pose = log.pose[: n + 1].astype(float)
    pose[:, 2] = np.unwrap(pose[:, 2])
    plans = np.stack([r[0] for r in rows[:n]])
    previews = np.stack([r[1] for r in rows[:n]])
    clear = np.stack([r[4] for r in rows[:n]])
    joy = np.array([(r[2], r[3]) for r in rows[:n]])
    cmd = np.asarray(log.user_cmd[:n], dtype=float)
    vel = np.asarray(log.velocity[:n], dtype=float)
    last = pose[-1] - pose[-2]
    v_end = (last[0] * math.cos(pose[-2, 2]) + last[1] * math.sin(pose[-2, 2])) / dt
    vel = np.concatenate([vel, [[v_end, last[2] / dt]]])
    F = n + 1
    ep = Episode(
        t=dt * np.arange(F),
        pose=pose,
        plan=np.concatenate([plans[:1], plans]),
        preview=np.concatenate([previews[:1], previews]),
        clearance=np.concatenate([clear[:1], clear]),
        joystick=np.concatenate([np.zeros((1, 2)), joy]),
        command=np.concatenate([np.zeros((1, 2)), cmd]),
        velocity=vel,
        goal=np.asarray(goal, dtype=float),
        label=label,
        scene=scene,
        split=split,
        user=user,
        seed=int(seed),
        end_reason=end_reason,
        meta=dict(meta or {}),
    )
    return trim_rest(ep, tolerance=tolerance, rest_tail=rest_tail, dt=dt)


def trim_rest(ep: Episode, *, tolerance: float, rest_tail: float, dt: float) -> Episode:
    """Cut the wait at the end: keep ``rest_tail`` [s] after the chair last came to rest.

    The chair is at rest when its speeds are below ``REST_V``/``REST_W`` and
    the stick is released. An episode whose chair rests within the goal
    tolerance ends as ``goal``, whatever ended the run (the scene's
    termination waits for the chair to stay put).
    """
    d = np.hypot(ep.pose[:, 0] - ep.goal[0], ep.pose[:, 1] - ep.goal[1])
    rest = (
        (np.abs(ep.velocity[:, 0]) < REST_V)
        & (np.abs(ep.velocity[:, 1]) < REST_W)
        & np.all(ep.joystick == 0.0, axis=1)
    )
    rest[0] = False
    moving = np.flatnonzero(~rest)
    last = int(moving[-1]) + 1 if moving.size else 1  # first frame of the final rest
    if last < len(ep):
        k = min(len(ep) - 1, last + int(round(rest_tail / dt)))
        for name in ep.frame_fields():
            setattr(ep, name, getattr(ep, name)[: k + 1])
        if d[last] <= tolerance:
            ep.end_reason = "goal"
    elif ep.end_reason in ("stuck", "time_limit") and d[-1] <= tolerance:
        ep.end_reason = "goal"
    return ep


@dataclass
class Job:
    """One episode to record (picklable, for worker processes)."""

    scene: Scene
    user: str
    params: dict[str, Any]
    label: str
    seed: int
    rest_tail: float = REST_TAIL
    extra: dict[str, Any] = field(default_factory=dict)
    gui: bool = False


def record(job: Job) -> Episode:
    """Run one demonstration in pybullet and turn it into an :class:`Episode`.

    Raises:
        DataError: when the episode failed before its first step.
    """
    from controllers.passthrough import PassThrough
    from harness.episode import run_episode
    from harness.registry import make_user

    s = job.scene
    base = load_scenario(s.scenario, check=False)
    sc = demo_scenario(base, s.start, s.goal, s.id, s.path_length)
    user = make_user(job.user, job.params, where=job.user)
    rec = RecordingUser(user)
    res = run_episode(
        sc,
        rec,
        PassThrough(),
        seed=job.seed,
        user_name=job.user,
        arbiter_name="passthrough",
        user_params=job.params,
        gui=job.gui,
        realtime=job.gui,  # a person at the stick drives at the clock's pace
    )
    r = res.record
    if res.log is None or len(res.log) == 0:
        err = (r.get("error") or {}).get("message", r.get("end_reason"))
        raise DataError(f"scene {s.id}, user {job.user}: the episode failed before its first step: {err}")
    meta = {
        "effective": dict(getattr(user, "effective", {}) or {}),
        "params": job.params,
        "scenario": Path(s.scenario).stem,
        "contact_steps": int(np.sum(res.log.contact)),
        "episode_status": r["status"],
        "episode_end_reason": r["end_reason"],
        **job.extra,
    }
    if r["status"] == "error":
        meta["error"] = (r.get("error") or {}).get("message")
    return episode_from_log(
        res.log,
        rec.rows,
        goal=np.asarray(s.goal, dtype=float),
        tolerance=sc.goal.tolerance,
        label=job.label,
        scene=s.id,
        split=s.split,
        user=job.user,
        seed=job.seed,
        end_reason="error" if r["status"] == "error" else str(r["end_reason"]),
        meta=meta,
        rest_tail=job.rest_tail,
    )


class Progress:
    """A one-line progress bar on stderr (a line per update when not a terminal)."""

    def __init__(self, total: int, stream: IO[str] | None = None, label: str = "episodes") -> None:
        self.total = total
        self.done = 0
        self.t0 = time.perf_counter()
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def update(self, note: str = "") -> None:
        """One more done."""
        self.done += 1
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done)
        width = 28
        fill = int(width * self.done / max(1, self.total))
        line = (
            f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} {self.label}"
            f"  {el:.0f}s elapsed, ~{eta:.0f}s left  {note}"
        )
        if self.tty:
            self.stream.write("\r" + line[:120].ljust(120))
            if self.done == self.total:
                self.stream.write("\n")
        elif self.done == self.total or self.done % max(1, self.total // 20) == 0:
            self.stream.write(line + "\n")  # a log: about twenty lines, not one per episode
        self.stream.flush()


def label_for(spec: str) -> str:
    """The dataset label of a user spec: the person's name, else the spec without ``synthetic:``."""
    rest = spec.removeprefix("synthetic:")
    return rest.removeprefix("person=")


def generate(
    users: Sequence[str | tuple[str, dict[str, Any]]],
    scenes: Sequence[Scene],
    *,
    seed: int = 0,
    jobs: int = 1,
    progress: Callable[[str], None] | None = None,
    rest_tail: float = REST_TAIL,
    gui: bool = False,
    label: str | None = None,
) -> Demonstrations:
    """Record every user on every scene.

    Args:
        users: user specs (``synthetic:person=weaver``), or ``(spec, params)`` pairs.
        scenes: from :func:`draw_scenes`.
        seed: the suite seed episode seeds derive from.
        jobs: worker processes (1: in this process).
        progress: called with a note after each episode.
        rest_tail: seconds of rest kept at the goal.
        gui: drive in the pybullet window at the clock's pace (a person at ``joystick:<device>``); one
            episode at a time, in this process. A scene that fails or is interrupted (Ctrl-C) after the
            first ends the session: the episodes recorded so far are returned, ``info["stopped"]``
            saying why.
        label: the dataset label of the one user (default :func:`label_for` of its spec).

    Raises:
        ConfigError: a user spec that does not resolve (checked before any run).
    """
    from harness.registry import interactive, make_user

    entries = [(u, {}) if isinstance(u, str) else (u[0], dict(u[1])) for u in users]
    if jobs > 1 and (gui or any(interactive(spec) for spec, _ in entries)):
        raise ConfigError(
            "a person drives one episode at a time, in this process (--gui or a joystick: user)",
            path="--jobs", value=jobs, expected="1 (the default)",
        )
    for spec, params in entries:
        make_user(spec, params, where=spec)  # fail fast on a bad spec
    if label is not None and len(entries) != 1:
        raise ConfigError(f"a label names one user, got {len(entries)}", path="--label", value=label)
    if gui:
        from harness.world import gui_unavailable

        if why := gui_unavailable():
            raise ConfigError(why, path="--gui")
    labels = {spec: label or label_for(spec) for spec, _ in entries}
    todo = [
        Job(sc, spec, params, labels[spec], seed, rest_tail, gui=gui)
        for spec, params in entries
        for sc in scenes
    ]
    episodes: list[Episode | None] = [None] * len(todo)
    stopped = ""
    if jobs <= 1:
        for i, job in enumerate(todo):
            try:
                episodes[i] = record(job)
            except (Exception, KeyboardInterrupt) as e:
                if not gui or i == 0:
                    raise
                # a person's session: keep what they drove (the caller saves it) instead of losing it all
                stopped = (f"stopped at scene {job.scene.id} ({i} of {len(todo)} recorded): "
                           f"{type(e).__name__}: {e}")
                break
            if progress:
                progress(f"{job.label} @ {job.scene.id}: {episodes[i].end_reason}")  # type: ignore[union-attr]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(record, job): i for i, job in enumerate(todo)}
            from concurrent.futures import as_completed

            for fut in as_completed(futs):
                i = futs[fut]
                episodes[i] = fut.result()
                if progress:
                    progress(f"{todo[i].label} @ {todo[i].scene.id}: {episodes[i].end_reason}")  # type: ignore[union-attr]
    dt = float(episodes[0].t[1] - episodes[0].t[0]) if len(episodes[0]) > 1 else 0.1  # type: ignore[union-attr]
    info = {
        "generator": "sctest demos generate",
        "seed": int(seed),
        "users": [{"spec": s, "params": p, "label": labels[s]} for s, p in entries],
        "scenes_detail": [s.to_dict() for s in scenes],
    }
    if stopped:
        done = {e.scene for e in episodes if e is not None}
        info["scenes_detail"] = [s.to_dict() for s in scenes if s.id in done]
        info["stopped"] = stopped
    return Demonstrations.from_episodes([e for e in episodes if e is not None], dt=dt, info=info)
