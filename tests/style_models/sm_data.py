"""Hand-made demonstration datasets for format, window and import tests (no pybullet)."""

from __future__ import annotations

import math

import numpy as np

from harness.chair import ChairProfile
from style_models.demos import Demonstrations, Episode
from style_models.paths import plan_from_path, sample


def episode(
    n: int = 80,
    *,
    label: str = "a",
    scene: str = "s0",
    split: str = "train",
    seed: int = 0,
    start=(1.0, 2.0, 0.3),
    curve: float = 0.05,
    dt: float = 0.1,
) -> Episode:
    """A chair driving an arc at 0.5 m/s; the plan of frame k is seen from pose k-1."""
    rng = np.random.default_rng(seed)
    x, y, th = start
    poses = [(x, y, th)]
    for _ in range(n - 1):
        w = curve + 0.02 * rng.standard_normal()
        th += w * dt
        x += 0.5 * math.cos(th) * dt
        y += 0.5 * math.sin(th) * dt
        poses.append((x, y, th))
    pose = np.array(poses)
    # the path: the trajectory itself extended 0.5 m past its end
    path = np.concatenate([pose[:, :2], pose[-1:, :2] + 0.5 * np.array([[math.cos(th), math.sin(th)]])])
    prev = np.concatenate([pose[:1], pose[:-1]])
    plan = np.stack([plan_from_path(path, p[:2]) for p in prev])
    preview = np.stack([sample(path, 0.25 + i * 0.0, 0.25, 8) for i, _ in enumerate(prev)])
    joy = np.concatenate([np.zeros((1, 2)), rng.uniform(-1, 1, (n - 1, 2))])
    prof = ChairProfile()
    cmd = np.stack([prof.from_joystick(a, b).as_array() for a, b in joy])
    vel = np.concatenate([np.zeros((1, 2)), np.full((n - 1, 2), [0.5, curve])])
    return Episode(
        t=dt * np.arange(n),
        pose=pose,
        plan=plan,
        preview=preview,
        joystick=joy,
        command=cmd,
        velocity=vel,
        goal=np.array([*path[-1], th]),
        label=label,
        scene=scene,
        split=split,
        user=f"synthetic:{label}",
        seed=seed,
        meta={"k": seed},
    )


def dataset(
    lengths=(80, 100, 70), labels=("a", "b", "a"), splits=("train", "train", "test")
) -> Demonstrations:
    eps = [
        episode(n, label=lab, scene=f"s{i}", split=sp, seed=i)
        for i, (n, lab, sp) in enumerate(zip(lengths, labels, splits, strict=True))
    ]
    return Demonstrations.from_episodes(eps, dt=0.1, info={"seed": 3})


def without_clearance(d: Demonstrations) -> Demonstrations:
    """``d`` without its clearance field (as recorded before it, or imported without a lidar)."""
    return Demonstrations({k: v for k, v in d.arrays.items() if k != "clearance"}, d.offsets,
                          {"goal": d.goal, "label": d.label, "scene": d.scene, "split": d.split,
                           "user": d.user, "end_reason": d.end_reason, "seed": d.seed}, d.meta, dt=d.dt,
                          info=d.info)
