"""What the networks see, as numpy arrays: one function per input, shared by training and the loop.

Driver input at control step ``k`` (everything in the frame of the last
known pose ``pose_k``), from ``H`` history rows ``j = k-H+1 .. k``:

* row ``j``: ``x, y, cos, sin`` of ``pose_j``; the executed ``v, omega`` at
  ``t_j``; the deflection ``jx, jy`` chosen at step ``j-1``; the first and
  last of the 10 plan waypoints seen at ``pose_j`` (the plan that was on
  screen when the command of step ``j`` was chosen): 12 numbers;
* now: the 10 plan waypoints and the 8 preview waypoints of ``pose_k``
  (36 numbers), the goal distance (clipped at 5 m), bearing and relative
  heading as ``cos, sin`` (5 numbers);
* with ``clearance`` (a model whose config has ``clearance: true``): what
  the lidar shows at ``pose_k``, the free distance ahead in the chair's
  corridor and the nearest hit (``style_models.base.clearance``), 2 numbers
  between the preview and the goal; with ``clearance_dropout`` > 0 a third,
  1 when the clearance is seen and 0 when it is not (the two then 0): a new
  person's demonstrations without the field still fit a code.

Before the episode's first step the rows are the chair at rest at its start
pose with the first plan (as ``style_models.windows`` pads).

In a demonstrations dataset (``style_models.demos``) frame ``j`` holds
``pose_j``, ``velocity_j``, the deflection of step ``j-1`` and the plan
seen at ``pose_{j-1}``: the plan of row ``j`` is frame ``j+1``'s, and the
target (the deflection of step ``k``) is frame ``k+1``'s. A driver sample
is therefore a padded window of ``H + 1`` frames.

The output head (hold, or a censored Gaussian mixture per stick axis) is
``style_models.lord.head``.
"""

from __future__ import annotations

import numpy as np

from harness.errors import DataError
from style_models.windows import to_frame

ROW = 12
NOW = 2 * 10 + 2 * 8 + 5
#: Columns of a history row that carry pose (noised in training) and speeds.
POSE_COLS = (0, 1)
SPEED_COLS = (4, 5)
JOY_COLS = (6, 7)
#: Column of a driver input holding the goal distance (clipped at 5 m), counted from the end.
GOAL_DISTANCE_COL = -5
#: Numbers of the lidar clearance input (``style_models.base.clearance``).
CLEARANCE = 2
#: Column of the clearance's seen flag (``clearance_dropout`` > 0), counted from the end: before the goal.
SEEN_COL = GOAL_DISTANCE_COL - 1


def driver_width(history: int, clearance: bool = False, optional: bool = False) -> int:
    """Length of a driver input vector for ``history`` rows.

    ``clearance``: with the clearance input; ``optional``: with its seen flag too.
    """
    return history * ROW + NOW + (CLEARANCE + optional if clearance else 0)


def clearance_input(seen: np.ndarray | None, n: int, optional: bool) -> np.ndarray:
    """The clearance block of ``n`` driver inputs: ``seen`` (n, 2), with a seen flag when ``optional``.

    ``seen`` None (no lidar) is only valid when ``optional``: zeros, flag 0.
    """
    if not optional:
        assert seen is not None
        return seen
    if seen is None:
        return np.zeros((n, CLEARANCE + 1), np.float32)
    return np.concatenate([seen, np.ones((n, 1), seen.dtype)], axis=1)


def driver_features(
    pose: np.ndarray,
    velocity: np.ndarray,
    joystick: np.ndarray,
    plan: np.ndarray,
    preview: np.ndarray,
    goal: np.ndarray,
    clearance: np.ndarray | None = None,
) -> np.ndarray:
    """Driver inputs from ``B`` histories of ``H`` rows (see the module docstring).

    Args:
        pose: (B, H, 3) poses ``pose_j``, the last the current one [m, m, rad].
        velocity: (B, H, 2) executed ``v, omega`` at each [m/s, rad/s].
        joystick: (B, H, 2) deflection chosen at the step before each.
        plan: (B, H, 10, 2) plan seen at each pose, world frame [m].
        preview: (B, 8, 2) preview seen at the current pose [m].
        goal: (B, 3) goal pose.
        clearance: (B, 2) lidar clearance seen at the current pose, or ``None`` (no such input).

    Returns:
        (B, H * 12 + 41) float32, ``+ 2`` with ``clearance``.
    """
    B, H = pose.shape[:2]
    anchor = pose[:, -1]
    # every point into the last pose's frame in one call (elementwise: the same bits as one call each)
    pts = to_frame(np.concatenate([pose[..., :2], plan[:, :, [0, -1]].reshape(B, 2 * H, 2), plan[:, -1],
                                   preview, goal[:, None, :2]], axis=1), anchor)
    a, b, c = H, 3 * H, 3 * H + plan.shape[2]
    n_plan, n_prev = 2 * plan.shape[2], 2 * preview.shape[1]
    n_clear = 0 if clearance is None else clearance.shape[1]
    # written into the float32 result part by part (each cast as ``astype`` casts: the same bits as one
    # concatenation, without the float64 copies; ~15 us of a ~0.1 ms call at batch 1)
    out = np.empty((B, H * ROW + n_plan + n_prev + n_clear + 5), np.float32)
    rows = out[:, : H * ROW].reshape(B, H, ROW)
    rows[..., 0:2] = pts[:, :a]
    dth = pose[..., 2] - anchor[:, None, 2]
    rows[..., 2] = np.cos(dth)
    rows[..., 3] = np.sin(dth)
    rows[..., 4:6] = velocity
    rows[..., 6:8] = joystick
    rows[..., 8:12] = pts[:, a:b].reshape(B, H, 4)
    k = H * ROW
    out[:, k : k + n_plan] = pts[:, b:c].reshape(B, n_plan)
    k += n_plan
    out[:, k : k + n_prev] = pts[:, c : c + preview.shape[1]].reshape(B, n_prev)
    k += n_prev
    if clearance is not None:
        out[:, k : k + n_clear] = clearance
        k += n_clear
    g = pts[:, -1]
    bearing = np.arctan2(g[:, 1], g[:, 0])
    gh = goal[:, 2] - anchor[:, 2]
    out[:, k] = np.minimum(np.hypot(g[:, 0], g[:, 1]), 5.0)
    out[:, k + 1] = np.cos(bearing)
    out[:, k + 2] = np.sin(bearing)
    out[:, k + 3] = np.cos(gh)
    out[:, k + 4] = np.sin(gh)
    return out


def no_clearance_error(what: str, fix: str) -> DataError:
    """The error for demonstrations without the ``clearance`` field where a driver needs it (``what``)."""
    return DataError(
        "the demonstrations have no 'clearance' field (recorded before it, or imported without a lidar): "
        f"a driver with clearance: true needs it {what}; record them again (sctest demos generate), import "
        f"them with the lidar (CSV clear_ahead/clear_near columns, a bag's --scan-topic) {fix}"
    )


def driver_samples(
    windows: object, idx: np.ndarray | None = None, clearance: bool = False, optional: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs, previous deflections and targets from padded windows of ``H + 1`` frames.

    Args:
        windows: a :class:`style_models.windows.Windows` with ``length = H + 1``
            and ``pad = H`` (any form: only its padded frames are read).
        idx: windows to take (default all).
        clearance: with the lidar clearance input (the dataset must hold its ``clearance`` field).
        optional: with its seen flag (``clearance_dropout`` > 0): a dataset without the field gives
            every sample's clearance hidden instead of an error.

    Raises:
        DataError: ``clearance`` (not ``optional``) asked of a dataset recorded without it.

    Returns:
        ``x`` (n, width) float32, ``prev`` (n, 2) the deflection of step
        ``k-1``, ``target`` (n, 2) the deflection of step ``k``.
    """
    w = windows
    idx = np.arange(len(w)) if idx is None else np.asarray(idx)  # type: ignore[arg-type]
    L = w.length  # type: ignore[attr-defined]
    ix = w.starts[idx][:, None] + np.arange(L)[None, :]  # type: ignore[attr-defined]
    f = w.frames  # type: ignore[attr-defined]
    goal = w.demos.goal[w.episode[idx]]  # type: ignore[attr-defined]
    clear = None
    if clearance and optional:
        clear = clearance_input(f["clearance"][ix[:, -1]] if "clearance" in f else None, len(idx), True)
    elif clearance:
        if "clearance" not in f:
            raise no_clearance_error("to train or to fit a code",
                                     "or use a model with clearance: false (or clearance_dropout > 0)")
        clear = f["clearance"][ix[:, -1]]
    x = driver_features(
        f["pose"][ix[:, :-1]],
        f["velocity"][ix[:, :-1]],
        f["joystick"][ix[:, :-1]],
        f["plan"][ix[:, 1:]],
        f["preview"][ix[:, -1]],
        goal,
        clear,
    )
    return x, f["joystick"][ix[:, -2]].astype(np.float32), f["joystick"][ix[:, -1]].astype(np.float32)


# --------------------------------------------------------------------------- style-space windows

#: Numbers per frame of a style-space window: the canonical 24 and the stick deflection.
WINDOW_FEATURES = 26
#: Columns of a window frame unknown at the frame to be predicted: pose and deflection.
MASKED_COLS = (0, 1, 2, 3, 24, 25)


def style_windows(windows: object, idx: np.ndarray) -> np.ndarray:
    """Stage-1/2 inputs: canonical windows (``style_models.windows``) with the deflection; (B, X, 26)."""
    b = windows.batch(idx, extras=True)  # type: ignore[attr-defined]
    return np.concatenate([b["frames"], b["joystick"]], axis=-1).astype(np.float32)


def paper_window(pose: np.ndarray, plan: np.ndarray, joystick: np.ndarray) -> np.ndarray:
    """A canonical window from dataset-layout frames, anchored at frame ``X - 2``; (B, X, 26).

    Args:
        pose: (B, X, 3); the last frame's pose is unknown at inference (any value).
        plan: (B, X, 10, 2) plan of each frame (seen at the pose before it).
        joystick: (B, X, 2) deflection that led to each frame.
    """
    B, X = pose.shape[:2]
    anchor = pose[:, -2]
    xy = to_frame(pose[..., :2], anchor)
    dth = pose[..., 2] - anchor[:, None, 2]
    p = to_frame(plan.reshape(B, -1, 2), anchor).reshape(B, X, 20)
    return np.concatenate([xy, np.cos(dth)[..., None], np.sin(dth)[..., None], p, joystick], axis=-1).astype(
        np.float32
    )
