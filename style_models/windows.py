"""Sliding windows of X frames over a demonstrations dataset, as the paper's LORD inputs.

Frame features (``form``):

* ``"paper"``: the paper's 23 numbers per frame, ``x, y, theta`` and the 10
  plan waypoints, in absolute map coordinates.
* ``"canonical"`` (default): 24 numbers per frame, everything expressed in the
  frame of the window's *anchor* pose, theta as ``(cos, sin)``:
  ``x', y', cos theta', sin theta', p'_1 .. p'_10``. The anchor is the last
  pose a model knows when it predicts the last one (frame ``X - 2``;
  ``anchor=-1`` for the last frame). This is what lets a style learned in one
  scene transfer to another.

Windows never copy the dataset: the frames are held once (with the padding),
and a window is a start index. ``windows[i]`` in the paper form is a view;
:meth:`Windows.batch` gathers and transforms a batch on the fly. The start of
every episode is padded with ``pad`` frames of the chair at rest at its
start pose (zero command, zero velocity, the first plan), so a model can
learn to start from standstill; with ``pad = X - 1`` (the default) there is
a window ending at every frame after the first, ``F - 1`` per episode.
``pad=0`` gives the paper's count, ``F - X + 1`` per episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from harness.errors import ConfigError
from style_models.demos import PLAN_POINTS, Demonstrations, frame_fields_of

Form = Literal["paper", "canonical"]
FEATURES = {"paper": 3 + 2 * PLAN_POINTS, "canonical": 4 + 2 * PLAN_POINTS}


def to_frame(xy: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """Points ``xy`` (..., K, 2) in the frame of poses ``anchor`` (..., 3), broadcasting over K."""
    c = np.cos(anchor[..., 2])[..., None]
    s = np.sin(anchor[..., 2])[..., None]
    dx = xy[..., 0] - anchor[..., None, 0]
    dy = xy[..., 1] - anchor[..., None, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


class Windows:
    """Sliding windows (length ``X``, stride ``s``) over the episodes of a dataset.

    Args:
        demos: the dataset.
        length: frames per window ``X`` (64 in the paper).
        stride: step between window starts (1 in the paper).
        form: ``"canonical"`` or ``"paper"`` (see the module docstring).
        pad: rest frames prepended to each episode (default ``length - 1``).
        anchor: index in the window of the pose the canonical form is relative to.
        split: keep only episodes of this split (``train``/``test``), or all.
        labels: keep only episodes with these labels.

    Attributes:
        starts: (n,) row of each window's first frame in the padded arrays.
        episode: (n,) episode index of each window.
        label_names: the labels in class-index order.
        y: (n,) class index of each window.
    """

    def __init__(
        self,
        demos: Demonstrations,
        length: int = 64,
        stride: int = 1,
        *,
        form: Form = "canonical",
        pad: int | None = None,
        anchor: int = -2,
        split: str | None = None,
        labels: Sequence[str] | None = None,
    ) -> None:
        if length < 2:
            raise ConfigError(
                "a window needs at least 2 frames", path="length", value=length, expected=">= 2"
            )
        if stride < 1:
            raise ConfigError("stride must be >= 1", path="stride", value=stride, expected=">= 1")
        if form not in FEATURES:
            raise ConfigError(
                f"unknown form {form!r}", path="form", value=form, expected="paper or canonical"
            )
        pad = length - 1 if pad is None else int(pad)
        if not 0 <= pad <= length - 1:
            raise ConfigError(
                "pad must be in [0, length - 1]", path="pad", value=pad, expected=f"0..{length - 1}"
            )
        if not -length <= anchor < length:
            raise ConfigError(
                "anchor must index the window",
                path="anchor",
                value=anchor,
                expected=f"{-length}..{length - 1}",
            )
        self.demos = demos
        self.length = int(length)
        self.stride = int(stride)
        self.form = form
        self.pad = pad
        self.anchor = anchor % length
        self.label_names = list(labels) if labels is not None else demos.labels
        keep = np.ones(len(demos), dtype=bool)
        if split is not None:
            keep &= demos.split == split
        if labels is not None:
            keep &= np.isin(demos.label, list(labels))
        self._build(np.flatnonzero(keep))

    def _build(self, episodes: np.ndarray) -> None:
        d = self.demos
        X, P = self.length, self.pad
        lengths = d.lengths()
        fields = frame_fields_of(d.arrays)
        parts: dict[str, list[np.ndarray]] = {k: [] for k in fields}
        starts, eps = [], []
        row = 0
        for e in episodes.tolist():
            a, b = int(d.offsets[e]), int(d.offsets[e + 1])
            F = int(lengths[e])
            for k in fields:
                src = d.arrays[k][a:b]
                if P:
                    rest = np.repeat(src[:1], P, axis=0)
                    if k in ("joystick", "command", "velocity"):
                        rest = np.zeros_like(rest)
                    elif k == "t":
                        rest = src[0] - d.dt * np.arange(P, 0, -1)
                    parts[k].append(rest)
                parts[k].append(src)
            total = P + F
            # windows ending at real frames k >= 1 (k >= X - 1 when unpadded)
            first_end = max(X - 1, P + 1) if P else X - 1
            ends = np.arange(first_end, total, self.stride)
            starts.append(row + ends - (X - 1))
            eps.append(np.full(ends.shape, e, dtype=np.int64))
            row += total
        self.frames = {
            k: (np.concatenate(v) if v else np.zeros((0, *fields[k]))) for k, v in parts.items()
        }
        self.starts = np.concatenate(starts).astype(np.int64) if starts else np.zeros(0, np.int64)
        self.episode = np.concatenate(eps) if eps else np.zeros(0, np.int64)
        index = {lab: i for i, lab in enumerate(self.label_names)}
        self.y = np.array([index.get(str(d.label[e]), -1) for e in self.episode.tolist()], dtype=np.int64)
        self._flat = self._paper_frames() if self.form == "paper" else None

    def _paper_frames(self) -> np.ndarray:
        f = self.frames
        return np.concatenate([f["pose"], f["plan"].reshape(-1, 2 * PLAN_POINTS)], axis=1)

    # ------------------------------------------------------------------ access

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    @property
    def n_features(self) -> int:
        """Numbers per frame (23 for ``paper``, 24 for ``canonical``)."""
        return FEATURES[self.form]

    def __getitem__(self, i: int) -> np.ndarray:
        """Window ``i``, shape (X, n_features): a view in the paper form."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"window {i} out of range (0..{len(self) - 1})")
        s = int(self.starts[i])
        if self._flat is not None:
            return self._flat[s : s + self.length]
        return self.batch([i])["frames"][0]

    def _index(self, idx: Sequence[int] | np.ndarray) -> np.ndarray:
        idx = np.asarray(idx, dtype=np.int64)
        return self.starts[idx][:, None] + np.arange(self.length)[None, :]

    def batch(self, idx: Sequence[int] | np.ndarray, *, extras: bool = False) -> dict[str, np.ndarray]:
        """Gather windows ``idx`` (B,).

        Returns:
            ``frames`` (B, X, n_features), ``y`` (B,) class index, ``episode`` (B,);
            with ``extras``, also (in the same form's frame) ``preview``
            (B, X, 8, 2), ``goal`` (B, 3) (canonical: ``x, y, heading``),
            ``command`` (B, X, 2), ``joystick`` (B, X, 2), ``velocity`` (B, X, 2).
        """
        idx = np.asarray(idx, dtype=np.int64)
        ix = self._index(idx)
        f = self.frames
        ep = self.episode[idx]
        goal = self.demos.goal[ep]
        out: dict[str, np.ndarray] = {"y": self.y[idx], "episode": ep}
        if self.form == "paper":
            out["frames"] = self._flat[ix]  # type: ignore[index]
            if extras:
                out["preview"] = f["preview"][ix]
                out["goal"] = goal
        else:
            pose = f["pose"][ix]  # (B, X, 3)
            anchor = pose[:, self.anchor]  # (B, 3)
            xy = to_frame(pose[..., :2], anchor)
            dth = pose[..., 2] - anchor[:, None, 2]
            plan = to_frame(f["plan"][ix].reshape(len(idx), -1, 2), anchor).reshape(len(idx), self.length, -1)
            out["frames"] = np.concatenate(
                [xy, np.cos(dth)[..., None], np.sin(dth)[..., None], plan], axis=-1
            )
            if extras:
                pv = f["preview"][ix]
                out["preview"] = to_frame(pv.reshape(len(idx), -1, 2), anchor).reshape(pv.shape)
                g = to_frame(goal[:, None, :2], anchor)[:, 0]
                out["goal"] = np.concatenate([g, (goal[:, 2] - anchor[:, 2])[:, None]], axis=1)
        if extras:
            for k in ("command", "joystick", "velocity"):
                out[k] = f[k][ix]
        return out

    def split_counts(self) -> dict[str, int]:
        """Windows per split of their episodes."""
        spl = self.demos.split[self.episode]
        return {s: int((spl == s).sum()) for s in ("train", "test")}

    def describe(self) -> dict[str, Any]:
        """Counts and settings, for reports."""
        return {
            "windows": len(self),
            "length": self.length,
            "stride": self.stride,
            "pad": self.pad,
            "form": self.form,
            "features": self.n_features,
            **self.split_counts(),
        }


def paper_window_count(lengths: Sequence[int] | np.ndarray, length: int = 64) -> int:
    """The paper's count ``sum(|r_i| - X)`` for episodes of ``lengths`` frames."""
    return int(sum(max(0, int(n) - length) for n in lengths))
