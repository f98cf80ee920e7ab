"""The pre-recorded test (the paper's Fig. 5): roll a user forward from the first frames of a recording.

For a recorded trajectory (a demonstration of a person, train or held-out
scene) the user is shown the recording's first ``prefix`` frames (64, the
paper's window) step by step: each observation (pose, executed speeds, the
plan and preview the person saw, the goal) goes through ``user.act`` and
the command is discarded, so the user's history holds the recorded poses
and plans (its own deflections stand in for the recorded stick, as in the
loop). From frame ``prefix - 1`` on, the user's commands drive the chair.

The chair is a *kinematic unicycle with the chair profile's limits*, not
pybullet: pybullet starts a scene at rest, and a recording at frame 64 is
moving; the unicycle starts at the recorded pose and executed speeds, and
ramps ``v`` and ``omega`` toward each command within ``a_max`` and
``alpha_max`` (24 substeps per control period, like the world's physics
rate), clamped to ``v_min .. v_max`` and ``+-omega_max``. Plans and
previews come from the scene's own planner (the grid navigation field with
the demonstrations' margin) at each new pose. The lidar is not simulated
(every ray at full range): the LORD driver and the baselines do not read it.

Per trajectory: the average displacement error (ADE, mean distance between
the rolled and the recorded position over the horizon) and the final one
(FDE), over ``horizon`` steps or to the end of the recording. The rolled
trajectories are returned as a dataset too, so the style figures
(classifier, spectrum) can be applied to them over the horizon.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from harness.chair import ChairProfile
from harness.types import Command, Observation, Obstacles
from style_models.demos import Demonstrations, Episode

_SCAN_N = 36


class ConstantVelocity:
    """Reference user: repeats the last observed executed ``(v, omega)`` (no style, no plan)."""

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        """Nothing to forget."""

    def act(self, obs: Observation) -> Command:
        """The executed speeds, as a command."""
        prof = obs.profile
        v, w = float(obs.velocity[0]), float(obs.velocity[1])
        jx = v / prof.v_max if v >= 0 else -v / prof.v_min if prof.v_min < 0 else 0.0
        return prof.clamp(
            Command(v, w, {"jx": float(np.clip(jx, -1, 1)), "jy": float(np.clip(w / prof.omega_max, -1, 1))})
        )


def _observation(
    pose: np.ndarray,
    vel: np.ndarray,
    plan: np.ndarray,
    preview: np.ndarray,
    goal: np.ndarray,
    tol: float,
    step: int,
    dt: float,
    prof: ChairProfile,
) -> Observation:
    ang = np.linspace(-math.pi, math.pi, _SCAN_N, endpoint=False)
    arrs = [
        np.array(pose, float),
        np.array(vel, float),
        np.array(plan, float),
        np.array(preview, float),
        np.array(goal, float),
        np.full(_SCAN_N, 8.0),
        ang,
        np.array([0.25, 0.0]),
    ]
    for a in arrs:
        a.setflags(write=False)
    return Observation(
        t=step * dt,
        step=step,
        pose=arrs[0],
        velocity=arrs[1],
        plan=arrs[2],
        preview=arrs[3],
        goal=arrs[4],
        goal_tolerance=tol,
        scan=arrs[5],
        scan_angles=arrs[6],
        scan_origin=arrs[7],
        scan_range=8.0,
        obstacles=Obstacles(np.zeros((0, 3)), np.zeros((0, 5))),
        dt=dt,
        profile=prof,
    )


def rollout(
    user: Any,
    ep: Episode,
    scenario: Any,
    planner: Any,
    *,
    prefix: int = 64,
    horizon: int = 150,
    seed: int = 0,
    dt: float = 0.1,
    prof: ChairProfile | None = None,
) -> dict[str, Any] | None:
    """Roll ``user`` forward from frame ``prefix - 1`` of ``ep`` (see the module docstring).

    Returns ``None`` when the episode is shorter than ``prefix + 1`` frames; else
    ``ade``, ``fde`` [m], ``steps`` and the rolled :class:`Episode` (``episode``,
    frames ``prefix - 1 ..``).
    """
    prof = prof or ChairProfile()
    F = len(ep)
    if F < prefix + 1:
        return None
    n = min(horizon, F - prefix)
    tol = float(scenario.goal.tolerance)
    user.reset(scenario, np.random.default_rng(seed))
    for k in range(prefix - 1):  # frames 0 .. prefix-2: the recording, commands discarded
        user.act(
            _observation(
                ep.pose[k], ep.velocity[k], ep.plan[k + 1], ep.preview[k + 1], ep.goal, tol, k, dt, prof
            )
        )
    x, y, th = (float(v) for v in ep.pose[prefix - 1])
    v, w = (float(a) for a in ep.velocity[prefix - 1])
    plan, preview = ep.plan[prefix], ep.preview[prefix]  # what was on screen at frame prefix-1
    poses, vels, plans, previews, joys, cmds = (
        [(x, y, th)],
        [(v, w)],
        [ep.plan[prefix - 1]],
        [ep.preview[prefix - 1]],
        [ep.joystick[prefix - 1]],
        [ep.command[prefix - 1]],
    )
    sub = 24
    h = dt / sub
    for i in range(n):
        c = user.act(_observation((x, y, th), (v, w), plan, preview, ep.goal, tol, prefix - 1 + i, dt, prof))
        c = prof.clamp(c)
        info = c.info or {}
        plans.append(plan)
        previews.append(preview)
        joys.append((float(info.get("jx", 0.0)), float(info.get("jy", 0.0))))
        cmds.append((c.v, c.omega))
        for _ in range(sub):
            v = min(max(c.v, v - prof.a_max * h), v + prof.a_max * h)
            w = min(max(c.omega, w - prof.alpha_max * h), w + prof.alpha_max * h)
            x += v * math.cos(th) * h
            y += v * math.sin(th) * h
            th += w * h
        poses.append((x, y, th))
        vels.append((v, w))
        plan, preview = planner.plan(x, y), planner.preview(x, y)
    pred = np.array(poses)
    true = ep.pose[prefix - 1 : prefix + n]
    err = np.hypot(pred[1:, 0] - true[1:, 0], pred[1:, 1] - true[1:, 1])
    rolled = Episode(
        t=dt * np.arange(n + 1),
        pose=pred,
        plan=np.stack(plans),
        preview=np.stack(previews),
        joystick=np.array(joys, float),
        command=np.array(cmds, float),
        velocity=np.array(vels, float),
        goal=np.asarray(ep.goal, float),
        label=ep.label,
        scene=ep.scene,
        split=ep.split,
        user="rollout",
        seed=seed,
        end_reason="rollout",
        meta={"prefix": prefix},
    )
    return {
        "ade": float(err.mean()),
        "fde": float(err[-1]),
        "steps": int(n),
        "episode": rolled,
        "recorded": true,
    }


def prerecorded_test(
    users: dict[str, tuple[Callable[[], Any], str]],
    demos: Demonstrations,
    scene_of: Callable[[str], tuple[Any, Any]],
    *,
    prefix: int = 64,
    horizon: int = 150,
    per_person: int = 4,
    splits: Sequence[str] = ("train", "test"),
) -> dict[str, Any]:
    """ADE/FDE of every user on the first ``per_person`` recordings of its person in each split.

    Args:
        users: row -> (a factory of the user, the person it imitates).
        demos: the recordings.
        scene_of: scene id -> (scenario, planner).
        prefix: frames shown before the roll-forward.
        horizon: most steps rolled forward.
        per_person: recordings per person and split.
        splits: the splits whose recordings are used.

    Returns:
        ``rows``: row -> split -> {ade, fde (means), ade_each, fde_each, episodes};
        ``rolled``: the rolled trajectories as a dataset (label = row, split kept), or None;
        ``examples``: row -> (recorded poses from frame 0, rolled poses, scene, split, prefix) of its
        first trajectory, for the plot.
    """
    rows: dict[str, Any] = {}
    rolled: list[Episode] = []
    examples: dict[str, Any] = {}
    for row, (factory, person) in users.items():
        user = factory()
        rows[row] = {"imitates": person}
        for split in splits:
            idx = np.flatnonzero((demos.label == person) & (demos.split == split))
            ades, fdes = [], []
            for i in idx:
                ep = demos.episode(int(i))
                if len(ep) < prefix + 1:
                    continue
                sc, planner = scene_of(ep.scene)
                r = rollout(user, ep, sc, planner, prefix=prefix, horizon=horizon, seed=int(i), dt=demos.dt)
                if r is None:
                    continue
                ades.append(r["ade"])
                fdes.append(r["fde"])
                e = r["episode"]
                e.label = row
                rolled.append(e)
                examples.setdefault(row, (ep.pose[: prefix + r["steps"]], e.pose, ep.scene, split, prefix))
                if len(ades) >= per_person:
                    break
            rows[row][split] = {
                "ade": float(np.mean(ades)) if ades else math.nan,
                "fde": float(np.mean(fdes)) if fdes else math.nan,
                "ade_each": ades,
                "fde_each": fdes,
                "episodes": len(ades),
            }
    data = Demonstrations.from_episodes(rolled, dt=demos.dt) if rolled else None
    return {"rows": rows, "rolled": data, "examples": examples, "prefix": prefix, "horizon": horizon}
