"""Closed-loop driver data with the demonstrator as the expert (DAgger, Ross et al. 2011).

A driver trained on demonstrations only ever saw the states the
demonstrator visited. In the loop its own small errors take the chair
elsewhere, where it has never been taught, and the errors compound: the
shipped model's users decelerated too early near the goal and then crept
the last decimetres for seconds, a state no synthetic person is ever in.

When the demonstrator can be asked again (a synthetic person, re-creatable
from the user spec its dataset was recorded with), the remedy is to let the
LORD user drive and ask the demonstrator, at every state the LORD user
reaches, what it would have done. The driver is then trained on its own
states with the demonstrator's answers next to the original demonstrations.

The demonstrator runs as a *shadow*: it sees every observation the LORD
user sees and keeps its own internal state (its hand's smoothing, a laggy
person's held value, a tremor's phase), but its commands are never
executed. Its answer becomes the driver's target, in the head's terms:

* the demonstrator held its previous deflection exactly -> the LORD user's
  previous deflection (the *hold* class);
* it released the stick (exactly 0) -> 0 (the *release* class);
* otherwise -> its deflection.

Two things keep the answers consistent with what the driver sees (both
measured on the shipped data, docs/style-model-experiments.md, "Closed-loop data and the sigma floor"):

* *the hand is synced*: before each step the demonstrator's smoothed hand
  is put where the LORD user's stick is, less the demonstrator's own last
  style offset (``SyntheticUser.sync_hand``), so its answer starts from the
  stick the history shows. Unsynced, its hand, its speed for the episode and its
  weave's phase are its own, the answers are not a function of the driver's
  inputs, and the driver learns a spread that, sampled at every step, is
  jitter (recall fell to 0.00-0.26 for four of six persons);
* the trainer keeps only the samples near the goal (``dagger_near``) and
  teaches only the speed axis from them (``dagger_axes: jx``), which is
  where the creep is.

This needs a demonstrator that can be re-run, so it is only for persons
recorded from a user spec (``synthetic:...``); a real patient's recordings
give no expert, and :func:`expert_specs` says so.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from harness.errors import ConfigError
from harness.scenario import Scenario
from harness.types import Command, Observation

#: After the demonstrator has let go for this many steps, the rest of the episode teaches nothing new.
REST_STEPS = 20


def expert_specs(labels: dict[str, list[str]], persons: Sequence[str]) -> dict[str, str]:
    """The user spec each person's demonstrations were recorded with (``labels``: the model card's).

    Raises:
        ConfigError: a person recorded with no re-runnable user spec (real recordings), or with several.
    """
    out = {}
    for p in persons:
        specs = labels.get(p, [])
        ok = [s for s in specs if s.startswith("synthetic:")]
        if len(ok) != 1 or len(specs) != 1:
            raise ConfigError(
                f"person {p!r} was recorded as {specs or 'no user spec'}; closed-loop training "
                "(dagger_rounds) "
                "needs one re-runnable synthetic user spec per person to ask as the expert; "
                "set dagger_rounds=0 for recorded patients", path="dagger_rounds", value=specs)
        out[p] = ok[0]
    return out


class ShadowedUser:
    """A LORD user that drives, with the demonstrator asked at each step (see the module docstring).

    Attributes:
        rows: per step ``(x, prev, target)``: the driver input (width,), the
            LORD user's previous deflection (2,) and the demonstrator's answer as a target (2,).
    """

    def __init__(self, lord: Any, expert: Any) -> None:
        self.lord = lord
        self.expert = expert
        self.rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._eprev = np.zeros(2)

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Both users start; the demonstrator's draws come from a stream of its own."""
        self.rows = []
        self._eprev = np.zeros(2)
        expert_rng = rng.spawn(1)[0]  # does not advance the LORD user's stream
        self.lord.reset(scenario, rng)
        self.expert.reset(scenario, expert_rng)

    def act(self, obs: Observation) -> Command:
        """The LORD user's command; the demonstrator's answer is kept in :attr:`rows`."""
        prev = self.lord._hist.last_joy.copy()
        cmd, x = self.lord.step(obs)
        sync = getattr(self.expert, "sync_hand", None)
        if sync is not None:
            sync(prev)  # its hand starts from the LORD user's stick
        e = self.expert.act(obs)
        info = e.info or {}
        ej = np.array([float(info.get("jx", 0.0)), float(info.get("jy", 0.0))])
        target = np.where(ej == self._eprev, prev, ej)  # held exactly -> hold LORD's own deflection
        target = np.where(ej == 0.0, 0.0, target)
        self._eprev = ej
        if x is not None and np.all(np.isfinite(x)) and np.all(np.isfinite(target)):
            self.rows.append((x[0].copy(), prev, target))
        return cmd


@dataclass
class Rollout:
    """One closed-loop episode to run (picklable, for worker processes)."""

    model: str
    person: str
    expert: str
    scene: Any
    seed: int


Row = tuple[np.ndarray, np.ndarray, np.ndarray]


def _trim(rows: list[Row]) -> list[Row]:
    """Rows up to :data:`REST_STEPS` after the demonstrator's final release began."""
    zero = [bool(np.all(r[2] == 0.0)) for r in rows]
    run = 0
    for i, z in enumerate(zero):
        run = run + 1 if z else 0
        if run >= 2 * REST_STEPS:
            return rows[: i - REST_STEPS + 1]
    return rows


def closed_loop_draws(cfg: Any, card: dict[str, Any], person: str) -> dict[str, Any]:
    """How a closed-loop round's LORD user draws (``LordUser``'s ``joint_hold`` and ``speed_floor``).

    ``dagger_draws: per_axis``: each axis on its own and unclamped, whatever the model's users do (every
    shipped recipe so far: the shipped weights came from such rounds); ``as_users``: as the users will.
    """
    if cfg.dagger_draws == "as_users":
        from style_models.lord.user import card_floor

        return {"joint_hold": cfg.joint_hold,
                "speed_floor": card_floor(card, person, person) if cfg.speed_floor else None}
    return {"joint_hold": False, "speed_floor": None}


def run_rollout(job: Rollout) -> tuple[str, np.ndarray, np.ndarray, np.ndarray, str]:
    """Drive one scene with the LORD user, the demonstrator in its shadow.

    Returns:
        ``(person, x, prev, target, end_reason)``; the arrays have one row per kept step.
    """
    from controllers.passthrough import PassThrough
    from harness.episode import run_episode
    from harness.registry import make_user
    from style_models.lord.user import LordUser, load_cached, person_code
    from style_models.recording import demo_scenario, load_scenario

    model, card = load_cached(job.model)
    code = person_code(model, card, job.person, job.person)
    lord = LordUser(model, card, code, label=job.person, **closed_loop_draws(model.cfg, card, job.person))
    user = ShadowedUser(lord, make_user(job.expert, {}, where=job.expert))
    s = job.scene
    sc = demo_scenario(load_scenario(s.scenario, check=False), s.start, s.goal, s.id, s.path_length)
    res = run_episode(sc, user, PassThrough(), seed=job.seed, user_name=f"lord:{job.person}",
                      arbiter_name="passthrough")
    rows = _trim(user.rows)
    end = str(res.record.get("end_reason"))
    if res.log is not None and len(res.log):
        p = res.log.pose[-1]
        if math.hypot(p[0] - s.goal[0], p[1] - s.goal[1]) <= sc.goal.tolerance:
            end = "goal"  # at rest within the tolerance, as the recorder counts it
    if not rows:
        w = model.drv_mu.shape[0]
        empty = np.zeros((0, 2), np.float32)
        return job.person, np.zeros((0, w), np.float32), empty, empty.copy(), end
    x, prev, target = (np.stack([r[i] for r in rows]).astype(np.float32) for i in range(3))
    return job.person, x, prev, target, end


def collect(model_dir: str | Path, experts: dict[str, str], scenes: Sequence[Any], *,
            seed: int, jobs: int = 1, stream: IO[str] | None = sys.stderr
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, list[str]]]:
    """Closed-loop samples of every person on every scene, labelled by the demonstrators.

    Args:
        model_dir: the model the LORD users load (saved).
        experts: each trained person's demonstrator (:func:`expert_specs`), in code order.
        scenes: scenes to drive (``style_models.recording.Scene``; the training scenes).
        seed: episode seeds derive from it.
        jobs: worker processes.
        stream: where each person's count of goals reached goes (``None``: nowhere).

    Returns:
        ``x`` (n, width), ``prev`` (n, 2), ``target`` (n, 2), ``person`` (n,) code
        index, and each person's end reasons.
    """
    persons = list(experts)
    todo = [Rollout(str(model_dir), p, experts[p], sc, seed) for p in persons for sc in scenes]
    results: list[Any] = []
    if jobs <= 1:
        results = [run_rollout(j) for j in todo]
    else:
        import multiprocessing as mp

        from harness.executors import default_start_method

        ctx = mp.get_context(default_start_method())
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            results = list(pool.map(run_rollout, todo, chunksize=1))
    ends: dict[str, list[str]] = {p: [] for p in persons}
    xs, ps, ts, ys = [], [], [], []
    for person, x, prev, target, end in results:
        ends[person].append(end)
        xs.append(x)
        ps.append(prev)
        ts.append(target)
        ys.append(np.full(len(x), persons.index(person), np.int64))
    if stream is not None:
        for p in persons:
            goal = sum(e == "goal" for e in ends[p])
            stream.write(f"  closed loop {p}: {goal}/{len(ends[p])} reached the goal\n")
        stream.flush()
    return np.concatenate(xs), np.concatenate(ps), np.concatenate(ts), np.concatenate(ys), ends

