"""Demonstration datasets: one ``demos.npz`` of frames plus a ``manifest.json``.

A dataset is a list of *episodes* (one demonstration: one person driving
one scene). An episode of ``n`` control steps has ``n + 1`` *frames*:
frame ``k`` is the chair at time ``t_k = k dt`` together with what led to
it, so that no window ever shows where the chair is about to be:

========== ============ =====================================================
field      shape        frame ``k``
========== ============ =====================================================
t          (F,)         ``k * dt`` [s]
pose       (F, 3)       ``x, y, theta`` at ``t_k`` [m, m, rad] (world frame)
plan       (F, 10, 2)   the 10 plan waypoints (2 cm apart) the user saw when
                        choosing the command that led to ``pose_k``, i.e.
                        the plan of ``pose_{k-1}``; frame 0: the plan of ``pose_0``
preview    (F, 8, 2)    the longer path ahead (0.25 m apart), same timing as plan
joystick   (F, 2)       the deflection ``(forward, left)`` in [-1, 1] chosen at
                        step ``k-1``; frame 0: ``(0, 0)``
command    (F, 2)       that deflection as ``v`` [m/s], ``omega`` [rad/s]
velocity   (F, 2)       executed ``v, omega`` measured at ``t_k``
clearance  (F, 2)       optional: what the lidar showed with the plan, same
                        timing as plan: the free distance ahead in the
                        chair's corridor and the nearest hit in any
                        direction [m], both clipped at 3 m
                        (``style_models.base.clearance``); absent in
                        datasets recorded before it and in imports
                        without a lidar (``style_models.importers``)
========== ============ =====================================================

Per episode: the goal pose (3,), the label (the person or style), the scene
id, the split (``train``/``test``), the user spec and its drawn parameters,
the seed and how the episode ended. Frames of all episodes are stored
concatenated, with ``offsets`` (E + 1,) marking where each begins, so a
dataset loads as a handful of arrays (a paper-sized dataset in milliseconds)
and windows are index arithmetic over them (``style_models.windows``).

The content hash is a SHA-256 over every array's name, dtype, shape and bytes
(not over the zip file, whose timestamps vary), so two runs with the same
seed give the same hash.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.errors import DataError

SCHEMA = "sctest.demos/1"
DATASET_FILE = "demos.npz"
MANIFEST_FILE = "manifest.json"
PLAN_POINTS = 10
PLAN_SPACING = 0.02
PREVIEW_POINTS = 8
PREVIEW_SPACING = 0.25
SPLITS = ("train", "test")

#: Per-frame arrays and their trailing shapes.
FRAME_FIELDS: dict[str, tuple[int, ...]] = {
    "t": (),
    "pose": (3,),
    "plan": (PLAN_POINTS, 2),
    "preview": (PREVIEW_POINTS, 2),
    "joystick": (2,),
    "command": (2,),
    "velocity": (2,),
}
#: Per-frame arrays a dataset may hold (all its episodes, or none of them).
OPTIONAL_FIELDS: dict[str, tuple[int, ...]] = {"clearance": (2,)}


def frame_fields_of(arrays: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """The frame fields (and their trailing shapes) present in ``arrays``."""
    return {**FRAME_FIELDS, **{k: v for k, v in OPTIONAL_FIELDS.items() if k in arrays}}


@dataclass
class Episode:
    """One demonstration (see the module docstring for the frame layout).

    Attributes:
        t, pose, plan, preview, joystick, command, velocity: frame arrays, F rows.
        goal: goal pose, shape (3,).
        label: the person or style that drove it.
        scene: scene id (scenario and start/goal pair).
        split: ``train`` or ``test``.
        user: the user spec (``synthetic:person=weaver``) or ``import``.
        seed: the seed the episode was run with.
        end_reason: ``goal`` (came to rest at the goal), or the episode's end
            reason (``collision``, ``stuck``, ``time_limit``, ``error``).
        meta: anything else worth keeping (drawn parameters, source file).
        clearance: optional (F, 2) frame array (see the module docstring), or ``None``.
    """

    t: np.ndarray
    pose: np.ndarray
    plan: np.ndarray
    preview: np.ndarray
    joystick: np.ndarray
    command: np.ndarray
    velocity: np.ndarray
    goal: np.ndarray
    label: str
    scene: str
    split: str = "train"
    user: str = ""
    seed: int = 0
    end_reason: str = "goal"
    meta: dict[str, Any] = field(default_factory=dict)
    clearance: np.ndarray | None = None

    def frame_fields(self) -> dict[str, tuple[int, ...]]:
        """The frame fields this episode holds, with their trailing shapes."""
        return {**FRAME_FIELDS, **{k: v for k, v in OPTIONAL_FIELDS.items() if getattr(self, k) is not None}}

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def check(self, where: str = "episode") -> None:
        """Raise :class:`DataError` unless every frame array has the right shape and is finite."""
        n = len(self)
        if n < 1:
            raise DataError(f"{where}: an episode needs at least one frame, got 0")
        for name, tail in self.frame_fields().items():
            a = np.asarray(getattr(self, name))
            if a.shape != (n, *tail):
                raise DataError(
                    f"{where}: field {name!r} has shape {a.shape}, expected {(n, *tail)} (F = {n} frames)"
                )
            if not np.all(np.isfinite(a)):
                bad = int(np.argwhere(~np.isfinite(a.reshape(n, -1)))[0, 0])
                raise DataError(f"{where}: field {name!r} is not finite at frame {bad}")
        if np.any(np.diff(self.t) <= 0):
            k = int(np.argmax(np.diff(self.t) <= 0)) + 1
            raise DataError(
                f"{where}: field 't' is not increasing at frame {k} ({self.t[k - 1]} -> {self.t[k]})"
            )
        if self.split not in SPLITS:
            raise DataError(f"{where}: split {self.split!r} is not one of {', '.join(SPLITS)}")
        if np.asarray(self.goal).shape != (3,):
            raise DataError(f"{where}: goal has shape {np.asarray(self.goal).shape}, expected (3,)")


def _hash_arrays(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype.str).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


class Demonstrations:
    """A dataset of episodes, stored as concatenated frame arrays.

    Attributes:
        arrays: ``FRAME_FIELDS`` arrays of every frame, concatenated (N rows).
        offsets: (E + 1,) int: episode ``i`` is rows ``offsets[i]:offsets[i+1]``.
        goal: (E, 3) goal poses.
        label, scene, split, user, end_reason: (E,) str arrays.
        seed: (E,) int.
        meta: list of E dicts (drawn parameters, source files).
        dt: control period [s].
        info: dataset-level metadata (how it was made), kept in the manifest.
    """

    def __init__(
        self,
        arrays: dict[str, np.ndarray],
        offsets: np.ndarray,
        episode: dict[str, np.ndarray],
        meta: list[dict[str, Any]],
        *,
        dt: float,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.arrays = arrays
        self.offsets = np.asarray(offsets, dtype=np.int64)
        self.goal = np.asarray(episode["goal"], dtype=float).reshape(-1, 3)
        self.label = np.asarray(episode["label"]).astype(str)
        self.scene = np.asarray(episode["scene"]).astype(str)
        self.split = np.asarray(episode["split"]).astype(str)
        self.user = np.asarray(episode["user"]).astype(str)
        self.end_reason = np.asarray(episode["end_reason"]).astype(str)
        self.seed = np.asarray(episode["seed"], dtype=np.int64)
        self.meta = meta
        self.dt = float(dt)
        self.info = dict(info or {})

    # ------------------------------------------------------------------ building

    @classmethod
    def from_episodes(
        cls, episodes: Sequence[Episode], *, dt: float, info: dict[str, Any] | None = None
    ) -> Demonstrations:
        """Concatenate episodes (each is checked first)."""
        if not episodes:
            raise DataError("a dataset needs at least one episode, got none")
        for i, e in enumerate(episodes):
            e.check(f"episode {i} ({e.label}, {e.scene})")
        # an optional field is kept when every episode has it
        names = [*FRAME_FIELDS,
                 *(k for k in OPTIONAL_FIELDS if all(getattr(e, k) is not None for e in episodes))]
        arrays = {
            name: np.concatenate([np.asarray(getattr(e, name), dtype=float) for e in episodes])
            for name in names
        }
        offsets = np.concatenate([[0], np.cumsum([len(e) for e in episodes])])
        ep = {
            "goal": np.stack([np.asarray(e.goal, dtype=float) for e in episodes]),
            "label": np.array([e.label for e in episodes]),
            "scene": np.array([e.scene for e in episodes]),
            "split": np.array([e.split for e in episodes]),
            "user": np.array([e.user for e in episodes]),
            "end_reason": np.array([e.end_reason for e in episodes]),
            "seed": np.array([int(e.seed) for e in episodes], dtype=np.int64),
        }
        return cls(arrays, offsets, ep, [dict(e.meta) for e in episodes], dt=dt, info=info)

    @classmethod
    def concat(cls, parts: Sequence[Demonstrations], *, where: Sequence[str] = ()) -> Demonstrations:
        """One dataset of several (a population recorded apart, a patient's recordings beside it).

        ``where`` names the parts in errors (their directories). The first
        part's ``info`` is kept, with the union of the parts' scenes
        (``scenes_detail``, by id) and ``merged_from``.
        An optional frame field (``clearance``) is kept only when every part
        holds it.

        Raises:
            DataError: parts at different control periods, sharing a label,
                or defining one scene id two ways.
        """
        if not parts:
            raise DataError("nothing to concatenate: no dataset given")
        names = list(where) + [f"dataset {i}" for i in range(len(where), len(parts))]
        first, seen, scenes = parts[0], {}, {}
        for name, d in zip(names, parts, strict=True):
            if d.dt != first.dt:
                raise DataError(f"{name}: control period dt={d.dt} s, but {names[0]} has dt={first.dt} s; "
                                "import it again with --dt")
            for lab in d.labels:
                if lab in seen:
                    raise DataError(f"label {lab!r} is in both {seen[lab]} and {name}; "
                                    "labels must be distinct")
                seen[lab] = name
            for sc in d.info.get("scenes_detail", []):
                old = scenes.setdefault(sc.get("id"), (name, sc))
                if old[1] != sc:
                    raise DataError(f"scene {sc.get('id')!r} differs between {old[0]} and {name} (manifest "
                                    "scenes_detail): record them with the same --seed and --per-user")
        info = {**first.info, "merged_from": names}
        users = [u for d in parts for u in d.info.get("users", [])]
        if users:
            info["users"] = users
        if scenes:
            info["scenes_detail"] = [sc for _, sc in scenes.values()]
        return cls.from_episodes([e for d in parts for e in d.episodes()], dt=first.dt, info=info)

    # ------------------------------------------------------------------ access

    def __len__(self) -> int:
        """Number of episodes."""
        return int(self.offsets.shape[0] - 1)

    @property
    def n_frames(self) -> int:
        """Number of frames over all episodes."""
        return int(self.offsets[-1])

    @property
    def labels(self) -> list[str]:
        """The distinct labels, in order of first appearance."""
        return list(dict.fromkeys(self.label.tolist()))

    def lengths(self) -> np.ndarray:
        """Frames per episode, shape (E,)."""
        return np.diff(self.offsets)

    def episode(self, i: int) -> Episode:
        """Episode ``i`` (its arrays are views into the dataset's)."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"episode {i} out of range (0..{len(self) - 1})")
        i %= len(self)
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        return Episode(
            **{name: self.arrays[name][a:b] for name in frame_fields_of(self.arrays)},
            goal=self.goal[i],
            label=str(self.label[i]),
            scene=str(self.scene[i]),
            split=str(self.split[i]),
            user=str(self.user[i]),
            seed=int(self.seed[i]),
            end_reason=str(self.end_reason[i]),
            meta=self.meta[i],
        )

    def episodes(self) -> Iterable[Episode]:
        """Every episode in order."""
        for i in range(len(self)):
            yield self.episode(i)

    def select(self, mask: np.ndarray | Sequence[bool]) -> Demonstrations:
        """A new dataset of the episodes where ``mask`` (E,) is true."""
        idx = np.flatnonzero(np.asarray(mask, dtype=bool))
        if idx.size == 0:
            raise DataError("the selection holds no episode")
        return Demonstrations.from_episodes([self.episode(int(i)) for i in idx], dt=self.dt, info=self.info)

    def windows(self, length: int = 64, stride: int = 1, **kw: Any) -> Any:
        """Sliding windows over this dataset (see :class:`style_models.windows.Windows`)."""
        from style_models.windows import Windows

        return Windows(self, length=length, stride=stride, **kw)

    # ------------------------------------------------------------------ files

    def _npz_arrays(self) -> dict[str, np.ndarray]:
        out = {f"frame_{k}": v for k, v in self.arrays.items()}
        out.update(
            offsets=self.offsets,
            episode_goal=self.goal,
            episode_label=self.label.astype(np.str_),
            episode_scene=self.scene.astype(np.str_),
            episode_split=self.split.astype(np.str_),
            episode_user=self.user.astype(np.str_),
            episode_end_reason=self.end_reason.astype(np.str_),
            episode_seed=self.seed,
            episode_meta=np.array([json.dumps(m, sort_keys=True, default=float) for m in self.meta]),
            dt=np.asarray(self.dt),
            schema=np.asarray(SCHEMA),
        )
        return out

    def content_hash(self) -> str:
        """SHA-256 of the dataset's arrays (see the module docstring)."""
        return _hash_arrays(self._npz_arrays())

    def summary(self) -> dict[str, Any]:
        """Counts per label and split, for the manifest and ``sctest demos info``."""
        lengths = self.lengths()
        per: dict[str, dict[str, int]] = {}
        for lab, spl, n in zip(self.label.tolist(), self.split.tolist(), lengths.tolist(), strict=True):
            d = per.setdefault(lab, {"episodes": 0, "frames": 0, "train_episodes": 0, "test_episodes": 0})
            d["episodes"] += 1
            d["frames"] += int(n)
            d[f"{spl}_episodes"] += 1
        scenes: dict[str, str] = {}
        for s, spl in zip(self.scene.tolist(), self.split.tolist(), strict=True):
            scenes.setdefault(s, spl)
        return {
            "episodes": len(self),
            "frames": self.n_frames,
            "dt": self.dt,
            "labels": per,
            "end_reasons": {
                r: int((self.end_reason == r).sum()) for r in sorted(set(self.end_reason.tolist()))
            },
            "scenes": {
                "train": sorted(k for k, v in scenes.items() if v == "train"),
                "test": sorted(k for k, v in scenes.items() if v == "test"),
            },
        }

    def save(self, out: str | Path, *, extra: dict[str, Any] | None = None) -> Path:
        """Write ``OUT/demos.npz`` and ``OUT/manifest.json``; returns the manifest path.

        Both files are written to temporary names first and renamed, the
        manifest last, so an interrupted save leaves no half dataset that
        looks complete.
        """
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        arrays = self._npz_arrays()
        digest = _hash_arrays(arrays)
        data_path = out / DATASET_FILE
        tmp = out / (DATASET_FILE + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        manifest = {
            "schema": SCHEMA,
            "dataset": DATASET_FILE,
            "content_hash": digest,
            **self.summary(),
            **self.info,
            **(extra or {}),
        }
        mtmp = out / (MANIFEST_FILE + ".tmp")
        mtmp.write_text(json.dumps(manifest, indent=2, sort_keys=False, default=_json_default) + "\n")
        os.replace(tmp, data_path)
        os.replace(mtmp, out / MANIFEST_FILE)
        return out / MANIFEST_FILE

    @classmethod
    def load(cls, path: str | Path) -> Demonstrations:
        """Read a dataset from its directory (or its ``demos.npz``).

        Raises:
            DataError: naming the file and the missing or malformed field.
        """
        path = Path(path)
        file = path / DATASET_FILE if path.is_dir() else path
        if not file.exists():
            raise DataError(f"{file}: no such dataset file (expected a dataset directory holding "
                            f"{DATASET_FILE}, or that file itself)")
        try:
            z = np.load(file, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{file}: not a demonstrations file ({e})") from None
        with z:
            need = [f"frame_{k}" for k in FRAME_FIELDS] + [
                "offsets",
                "episode_goal",
                "episode_label",
                "episode_scene",
                "episode_split",
                "episode_user",
                "episode_end_reason",
                "episode_seed",
                "episode_meta",
                "dt",
                "schema",
            ]
            missing = [k for k in need if k not in z.files]
            if missing:
                raise DataError(f"{file}: missing field(s) {', '.join(missing)}; is it a {SCHEMA} dataset?")
            schema = str(z["schema"])
            if schema != SCHEMA:
                raise DataError(f"{file}: schema {schema!r} is not {SCHEMA!r}")
            names = [*FRAME_FIELDS, *(k for k in OPTIONAL_FIELDS if f"frame_{k}" in z.files)]
            arrays = {k: z[f"frame_{k}"] for k in names}
            offsets = z["offsets"]
            ep = {
                k: z[f"episode_{k}"]
                for k in ("goal", "label", "scene", "split", "user", "end_reason", "seed")
            }
            meta = [json.loads(s) for s in z["episode_meta"].tolist()]
            dt = float(z["dt"])
        n = int(offsets[-1]) if offsets.size else -1
        for k, tail in frame_fields_of(arrays).items():
            if arrays[k].shape != (n, *tail):
                raise DataError(f"{file}: field frame_{k} has shape {arrays[k].shape}, expected {(n, *tail)}")
        info: dict[str, Any] = {}
        mpath = file.parent / MANIFEST_FILE
        if mpath.exists():
            try:
                man = json.loads(mpath.read_text())
                info = {
                    k: man[k] for k in ("generator", "seed", "users", "scenes_detail", "source") if k in man
                }
            except json.JSONDecodeError:
                pass
        return cls(arrays, offsets, ep, meta, dt=dt, info=info)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest of a dataset directory."""
    p = Path(path)
    p = p / MANIFEST_FILE if p.is_dir() else p
    try:
        return json.loads(p.read_text())
    except OSError as e:
        raise DataError(f"{p}: cannot read manifest ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise DataError(f"{p}:{e.lineno}: malformed manifest JSON ({e.msg})") from None
