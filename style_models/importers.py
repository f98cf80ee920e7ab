"""Importing real demonstrations: CSV files and ROS 1 / ROS 2 bags (read with ``rosbags``).

Both become the dataset's frames (``style_models.demos``) the same way:

1. A *series* of timestamped samples: poses, optionally joystick deflections
   and/or ``(v, omega)`` commands, measured velocities, and the global plan
   (a polyline per sample time).
2. Resampled to the control rate: frame ``k`` is at ``t_k = t_0 + k dt``; the
   pose is interpolated linearly (theta unwrapped); the command of frame
   ``k`` is the one held at ``t_{k-1}`` (zero-order hold), and the plan of
   frame ``k`` is the plan in force at ``t_{k-1}``, resampled from the pose
   at ``t_{k-1}`` to 10 waypoints 2 cm apart (a plan that already has that
   form is kept as it is). Frame 0 gets a zero command and the first plan.
3. Where no plan was recorded it is recomputed from a scenario's map
   (``scenario=``) with the harness planner; without a scenario that is an error.

Every malformed input raises :class:`DemoDataError` (a ``DataError``) that
names the file, the field, the bad value and what would be valid, before
anything is written.

CSV (one header row; one row per sample)::

    t,x,y,theta[,jx,jy][,v,omega][,v_meas,omega_meas][,clear_ahead,clear_near][,plan_0_x,...][,preview_0_x,...]

``jx, jy``: deflection (forward, left) in [-1, 1]; ``v, omega``: the
commanded speeds [m/s, rad/s] (either gives the other through the chair
profile); ``v_meas, omega_meas``: measured speeds (else differentiated from
the poses); ``plan_<i>_x/y``: the global plan ahead at that time, any number
of points; ``preview_<i>_x/y``: the longer look-ahead (else sampled from the
plan or the scenario's path); ``clear_ahead, clear_near``: what the lidar
showed at that time (``style_models.base.clearance``: the free distance
ahead in the chair's corridor and the nearest hit less half the chair's
width [m]; clipped to [0, 3]), kept as the dataset's ``clearance`` field,
which a LORD model with ``clearance: true`` needs.
"""

from __future__ import annotations

import csv
import difflib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.chair import ChairProfile
from harness.errors import DataError
from style_models.base import CLEARANCE_MAX, scan_clearance
from style_models.demos import (
    PLAN_POINTS,
    PLAN_SPACING,
    PREVIEW_POINTS,
    PREVIEW_SPACING,
    Demonstrations,
    Episode,
)
from style_models.paths import project, sample


class DemoDataError(DataError):
    """A malformed demonstration file.

    Attributes:
        file: the offending file.
        field: the column, topic or field.
        value: the bad value.
        expected: what would be valid.
    """

    def __init__(
        self, reason: str, *, file: str | Path, field: str = "", value: Any = None, expected: str = ""
    ):
        self.file = str(file)
        self.field = field
        self.value = value
        self.expected = expected
        text = f"{file}: " + (f"{field}: " if field else "") + reason
        if expected:
            text += f" (expected {expected})"
        super().__init__(text)


@dataclass
class Series:
    """Timestamped samples of one demonstration, before resampling.

    Attributes:
        t: (n,) pose times [s]; pose: (n, 3).
        cmd_t: (m,) command times; joystick: (m, 2) or None; command: (m, 2) or None.
        vel_t: (q,) and velocity (q, 2), or None (differentiated from poses).
        plan_t: (r,) plan times and plans: r polylines (K_j, 2), or None.
        preview_t / previews: like plans, or None.
        clear_t / clearance: (c,) times and (c, 2) lidar clearances, or None.
    """

    t: np.ndarray
    pose: np.ndarray
    cmd_t: np.ndarray | None = None
    joystick: np.ndarray | None = None
    command: np.ndarray | None = None
    vel_t: np.ndarray | None = None
    velocity: np.ndarray | None = None
    plan_t: np.ndarray | None = None
    plans: list[np.ndarray] | None = None
    preview_t: np.ndarray | None = None
    previews: list[np.ndarray] | None = None
    clear_t: np.ndarray | None = None
    clearance: np.ndarray | None = None


def _hold(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each ``at`` (the first sample before it starts)."""
    return np.clip(np.searchsorted(times, at + 1e-9, side="right") - 1, 0, len(times) - 1)


def _is_paper_plan(p: np.ndarray) -> bool:
    """True for 10 points 2 cm apart, possibly ending short of that on the goal and repeating it."""
    if p.shape != (PLAN_POINTS, 2):
        return False
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    off = np.flatnonzero(np.abs(seg - PLAN_SPACING) > 1e-3)
    if off.size == 0:
        return True
    k = int(off[0])  # the first segment that is not 2 cm: the last, shorter step onto the goal
    return bool(seg[k] <= PLAN_SPACING + 1e-3 and np.all(seg[k + 1 :] < 1e-9))


def _is_preview(p: np.ndarray) -> bool:
    return p.shape == (PREVIEW_POINTS, 2)


def resample_plan(path: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The paper's plan (10, 2) from a polyline ``path`` seen from ``xy`` (kept if already in that form)."""
    path = np.asarray(path, dtype=float)
    if _is_paper_plan(path):
        return path.copy()
    return sample(path, project(path, xy) + PLAN_SPACING, PLAN_SPACING, PLAN_POINTS)


def resample_preview(path: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The preview (8, 2): points 0.25 m apart from 0.25 m ahead of ``xy``'s projection."""
    path = np.asarray(path, dtype=float)
    return sample(path, project(path, xy) + PREVIEW_SPACING, PREVIEW_SPACING, PREVIEW_POINTS)


def frames_from_series(
    s: Series,
    *,
    file: str | Path,
    dt: float,
    profile: ChairProfile,
    planner: Any = None,
) -> dict[str, np.ndarray]:
    """Resample a series to frames at the control rate (see the module docstring)."""
    t0, t1 = float(s.t[0]), float(s.t[-1])
    n = int(math.floor((t1 - t0) / dt + 1e-6)) + 1
    if n < 2:
        raise DemoDataError(
            f"the recording lasts {t1 - t0:.3f} s, shorter than one control period",
            file=file,
            field="t",
            value=t1 - t0,
            expected=f">= {dt} s of samples",
        )
    tk = t0 + dt * np.arange(n)
    th = np.unwrap(s.pose[:, 2])
    pose = np.stack(
        [np.interp(tk, s.t, s.pose[:, 0]), np.interp(tk, s.t, s.pose[:, 1]), np.interp(tk, s.t, th)], axis=1
    )
    prev_t = np.concatenate([tk[:1], tk[:-1]])  # the time the command/plan of frame k was chosen
    prev_xy = np.concatenate([pose[:1, :2], pose[:-1, :2]])
    joy = np.zeros((n, 2))
    cmd = np.zeros((n, 2))
    if s.cmd_t is not None and len(s.cmd_t):
        i = _hold(s.cmd_t, prev_t[1:])
        if s.joystick is not None:
            joy[1:] = np.clip(s.joystick[i], -1.0, 1.0)
        if s.command is not None:
            cmd[1:] = s.command[i]
        if s.joystick is None:
            joy[1:] = np.stack([_to_joy(v, w, profile) for v, w in cmd[1:]])
        if s.command is None:
            cmd[1:] = np.stack([profile.from_joystick(*j).as_array() for j in joy[1:]])
    if s.vel_t is not None and len(s.vel_t):
        vel = np.stack(
            [np.interp(tk, s.vel_t, s.velocity[:, 0]), np.interp(tk, s.vel_t, s.velocity[:, 1])], 1
        )
    else:
        vel = _differentiate(s.t, s.pose[:, :2], th, tk)
    plan = np.zeros((n, PLAN_POINTS, 2))
    preview = np.zeros((n, PREVIEW_POINTS, 2))
    if s.plans is not None:
        ip = _hold(s.plan_t, prev_t)
        for k in range(n):
            plan[k] = resample_plan(s.plans[ip[k]], prev_xy[k])
        if s.previews is not None:
            iv = _hold(s.preview_t, prev_t)
            for k in range(n):
                pv = s.previews[iv[k]]
                preview[k] = pv if _is_preview(pv) else resample_preview(pv, prev_xy[k])
        elif planner is not None:
            for k in range(n):
                preview[k] = planner.preview(*prev_xy[k])
        else:
            for k in range(n):
                preview[k] = resample_preview(s.plans[ip[k]], prev_xy[k])
    elif planner is not None:
        for k in range(n):
            plan[k] = planner.plan(*prev_xy[k])
            preview[k] = planner.preview(*prev_xy[k])
    else:
        raise DemoDataError(
            "no plan was recorded and no scenario was given to recompute it",
            file=file,
            field="plan",
            expected="plan columns / a plan topic, or a scenario whose map to plan on",
        )
    out = {
        "t": tk - t0,
        "pose": pose,
        "plan": plan,
        "preview": preview,
        "joystick": joy,
        "command": cmd,
        "velocity": vel,
    }
    if s.clearance is not None and len(s.clearance):
        # seen with the plan: the value held when the command of frame k was chosen
        out["clearance"] = np.clip(s.clearance[_hold(s.clear_t, prev_t)], 0.0, CLEARANCE_MAX)
    return out


def _to_joy(v: float, w: float, prof: ChairProfile) -> np.ndarray:
    jx = v / prof.v_max if v >= 0 else v / -prof.v_min
    return np.clip(np.array([jx, w / prof.omega_max]), -1.0, 1.0)


def _differentiate(t: np.ndarray, xy: np.ndarray, th: np.ndarray, tk: np.ndarray) -> np.ndarray:
    if len(t) < 2:
        return np.zeros((len(tk), 2))
    vx, vy, w = (np.gradient(a, t) for a in (xy[:, 0], xy[:, 1], th))
    v = vx * np.cos(th) + vy * np.sin(th)
    return np.stack([np.interp(tk, t, v), np.interp(tk, t, w)], axis=1)


def _check_times(t: np.ndarray, file: str | Path, field: str, rows: Sequence[int] | None = None) -> None:
    if t.size == 0:
        raise DemoDataError("no samples", file=file, field=field, expected="at least two samples")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        where = f"row {rows[k]}" if rows is not None else f"sample {k}"
        raise DemoDataError(
            f"time does not increase at {where} ({float(t[k - 1])!r} then {float(t[k])!r})",
            file=file,
            field=field,
            value=float(t[k]),
            expected="strictly increasing timestamps",
        )


# --------------------------------------------------------------------------- CSV

_PT = re.compile(r"^(plan|preview)_(\d+)_(x|y)$")
REQUIRED = ("t", "x", "y", "theta")
SYNONYMS = {"t": ("time", "stamp", "timestamp", "sec"), "theta": ("yaw", "heading", "th")}


def read_csv_series(path: str | Path) -> Series:
    """Parse a demonstration CSV (see the module docstring) into a :class:`Series`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise DemoDataError(f"cannot read the file ({e.strerror})", file=path) from None
    rows = list(csv.reader(text.splitlines()))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if not rows:
        raise DemoDataError(
            "the file is empty", file=path, expected=f"a header row with {', '.join(REQUIRED)}"
        )
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        hints = []
        for m in missing:
            close = difflib.get_close_matches(m, header, n=1) or [
                h for h in header if h in SYNONYMS.get(m, ())
            ]
            if close:
                hints.append(f"{close[0]!r} for {m!r}?")
        raise DemoDataError(
            f"missing column(s) {', '.join(missing)}; found {', '.join(header) or '(none)'}"
            + (f"; did you mean {' '.join(hints)}" if hints else ""),
            file=path,
            field=",".join(missing),
            expected=f"columns {', '.join(REQUIRED)} (plus optional ones)",
        )
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise DemoDataError("duplicate column(s)", file=path, field=",".join(dup), value=dup)
    known = set(REQUIRED) | {"jx", "jy", "v", "omega", "v_meas", "omega_meas", "clear_ahead", "clear_near"}
    unknown = [h for h in header if h not in known and not _PT.match(h)]
    if unknown:
        raise DemoDataError(
            f"unknown column(s) {', '.join(unknown)}",
            file=path,
            field=",".join(unknown),
            expected="t, x, y, theta, jx, jy, v, omega, v_meas, omega_meas, clear_ahead, clear_near, "
            "plan_<i>_x/y, preview_<i>_x/y",
        )
    for a, b in (("jx", "jy"), ("v", "omega"), ("v_meas", "omega_meas"), ("clear_ahead", "clear_near")):
        if (a in header) != (b in header):
            have, lack = (a, b) if a in header else (b, a)
            raise DemoDataError(f"column {have!r} needs {lack!r} too", file=path, field=lack)
    body = rows[1:]
    if len(body) < 2:
        raise DemoDataError(f"{len(body)} data row(s)", file=path, expected="at least two data rows")
    col = {h: i for i, h in enumerate(header)}
    data = np.full((len(body), len(header)), np.nan)
    for r, row in enumerate(body):
        line = r + 2
        if len(row) != len(header):
            raise DemoDataError(
                f"row {line} has {len(row)} fields, the header {len(header)}",
                file=path,
                field=f"row {line}",
                value=len(row),
                expected=f"{len(header)} fields",
            )
        for c, cell in enumerate(row):
            cell = cell.strip()
            if cell == "" and _PT.match(header[c]):
                continue  # a shorter plan in this row
            try:
                data[r, c] = float(cell)
            except ValueError:
                raise DemoDataError(
                    f"row {line}: {cell!r} is not a number",
                    file=path,
                    field=header[c],
                    value=cell,
                    expected="a decimal number",
                ) from None
            if not math.isfinite(data[r, c]) and not _PT.match(header[c]):
                raise DemoDataError(
                    f"row {line}: {cell!r} is not finite", file=path, field=header[c], value=cell
                )
    t = data[:, col["t"]]
    _check_times(t, path, "t", rows=list(range(2, len(body) + 2)))
    pose = data[:, [col["x"], col["y"], col["theta"]]]
    s = Series(t=t, pose=pose)
    if "jx" in col or "v" in col:
        s.cmd_t = t
        if "jx" in col:
            s.joystick = data[:, [col["jx"], col["jy"]]]
            if np.any(np.abs(s.joystick) > 1.0 + 1e-9):
                r = int(np.argwhere(np.abs(s.joystick) > 1.0 + 1e-9)[0, 0])
                raise DemoDataError(
                    f"row {r + 2}: deflection {s.joystick[r].tolist()} outside [-1, 1]",
                    file=path,
                    field="jx,jy",
                    value=s.joystick[r].tolist(),
                    expected="deflections in [-1, 1]",
                )
        if "v" in col:
            s.command = data[:, [col["v"], col["omega"]]]
    if "v_meas" in col:
        s.vel_t, s.velocity = t, data[:, [col["v_meas"], col["omega_meas"]]]
    if "clear_ahead" in col:
        c = data[:, [col["clear_ahead"], col["clear_near"]]]
        if np.any(c < 0):
            r, j = (int(v) for v in np.argwhere(c < 0)[0])
            raise DemoDataError(
                f"row {r + 2}: clearance {c[r, j]} is negative",
                file=path,
                field=("clear_ahead", "clear_near")[j],
                value=float(c[r, j]),
                expected="distances >= 0 [m]",
            )
        s.clear_t, s.clearance = t, c
    for kind in ("plan", "preview"):
        idx = sorted({int(m.group(2)) for h in header if (m := _PT.match(h)) and m.group(1) == kind})
        if not idx:
            continue
        if idx != list(range(len(idx))):
            raise DemoDataError(
                f"{kind} columns must be numbered 0..{len(idx) - 1}",
                file=path,
                field=f"{kind}_<i>_x",
                value=idx,
            )
        for i in idx:
            for ax in ("x", "y"):
                if f"{kind}_{i}_{ax}" not in col:
                    raise DemoDataError(
                        f"missing column {kind}_{i}_{ax}", file=path, field=f"{kind}_{i}_{ax}"
                    )
        xs = data[:, [col[f"{kind}_{i}_x"] for i in idx]]
        ys = data[:, [col[f"{kind}_{i}_y"] for i in idx]]
        polys = []
        for r in range(len(body)):
            ok = np.isfinite(xs[r]) & np.isfinite(ys[r])
            if not ok.any():
                raise DemoDataError(
                    f"row {r + 2}: the {kind} is empty",
                    file=path,
                    field=f"{kind}_0_x",
                    expected=f"at least one {kind} point per row",
                )
            polys.append(np.stack([xs[r][ok], ys[r][ok]], axis=1))
        if kind == "plan":
            s.plan_t, s.plans = t, polys
        else:
            s.preview_t, s.previews = t, polys
    return s


def write_csv(ep: Episode, path: str | Path) -> None:
    """Write an episode as a raw CSV series (the inverse of the import: re-reading gives its frames).

    Row ``k`` is the sample at ``t_k``: ``pose_k``, the command chosen there
    (frame ``k + 1``'s), the measured velocity, and the plan seen there.
    """
    F = len(ep)
    nxt = np.minimum(np.arange(F) + 1, F - 1)
    joy = ep.joystick[nxt].copy()
    cmd = ep.command[nxt].copy()
    joy[-1] = 0.0
    cmd[-1] = 0.0
    plan, prev = ep.plan[nxt], ep.preview[nxt]
    header = ["t", "x", "y", "theta", "jx", "jy", "v", "omega", "v_meas", "omega_meas"]
    parts = [ep.t[:, None], ep.pose, joy, cmd, ep.velocity]
    if ep.clearance is not None:
        header += ["clear_ahead", "clear_near"]
        parts.append(ep.clearance[nxt])
    header += [f"plan_{i}_{a}" for i in range(PLAN_POINTS) for a in "xy"]
    header += [f"preview_{i}_{a}" for i in range(PREVIEW_POINTS) for a in "xy"]
    cols = np.concatenate([*parts, plan.reshape(F, -1), prev.reshape(F, -1)], axis=1)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise DataError(f"{path}: cannot write there ({e.strerror})") from None
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in cols:
            w.writerow([repr(float(v)) for v in row])
    tmp.replace(path)


# --------------------------------------------------------------------------- ROS bags

POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
)
PLAN_TYPES = ("nav_msgs/msg/Path",)
CMD_TYPES = ("sensor_msgs/msg/Joy", "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
SCAN_TYPES = ("sensor_msgs/msg/LaserScan",)


def _stamp(msg: Any, logtime: int) -> float:
    h = getattr(msg, "header", None)
    if h is not None:
        st = h.stamp
        sec = getattr(st, "sec", getattr(st, "secs", 0))
        ns = getattr(st, "nanosec", getattr(st, "nsecs", 0))
        if sec or ns:
            return float(sec) + 1e-9 * float(ns)
    return 1e-9 * float(logtime)


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose_of(msg: Any, typ: str) -> tuple[float, float, float]:
    p = msg.pose.pose if typ != "geometry_msgs/msg/PoseStamped" else msg.pose
    return float(p.position.x), float(p.position.y), _yaw(p.orientation)


def read_bag_series(
    path: str | Path,
    *,
    pose_topic: str = "/odom",
    plan_topic: str | None = None,
    cmd_topic: str | None = None,
    joy_axes: tuple[int, int] = (1, 0),
    scan_topic: str | None = None,
    scan_origin: tuple[float, float] = (0.0, 0.0),
    profile: ChairProfile | None = None,
) -> Series:
    """Read a ROS 1 bag (file) or ROS 2 bag (directory) into a :class:`Series`.

    Args:
        path: the bag.
        pose_topic: ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or
            ``PoseWithCovarianceStamped`` (in the plan's frame, e.g. ``map``).
        plan_topic: ``nav_msgs/Path`` (the global plan), or None.
        cmd_topic: ``sensor_msgs/Joy`` (deflection from ``joy_axes`` =
            (forward, left) indices) or ``geometry_msgs/Twist[Stamped]``, or None.
        joy_axes: axis indices of the forward and left deflection in ``Joy.axes``.
        scan_topic: ``sensor_msgs/LaserScan`` (a planar lidar facing forward), or None: each
            scan becomes the two numbers of ``style_models.base.clearance`` (returns outside
            ``[range_min, range_max)``, or not finite, count as nothing hit).
        scan_origin: where the scanner sits, ``(x, y)`` [m] in the chair frame (x forward
            from the pose point, y left).
        profile: the chair (its width and front overhang set the clearance's corridor).
    """
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise DemoDataError("no such bag", file=path, expected="a ROS 1 .bag file or a ROS 2 bag directory")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, ValueError) as e:
        raise DemoDataError(
            f"not a readable ROS bag ({e})", file=path, expected="a ROS 1 .bag file or a ROS 2 bag directory"
        ) from None
    try:
        conns = {c.topic: c for c in reader.connections}
        topics = ", ".join(f"{t} ({c.msgtype})" for t, c in sorted(conns.items())) or "(none)"
        if reader.message_count == 0:
            raise DemoDataError(
                f"the bag holds no messages (topics: {topics})",
                file=path,
                expected="a recording with pose messages",
            )

        def conn(topic: str, types: tuple[str, ...], field: str) -> Any:
            if topic not in conns:
                close = difflib.get_close_matches(topic, list(conns), n=1)
                hint = f"did you mean {close[0]!r}? " if close else ""
                raise DemoDataError(
                    f"no topic {topic!r}; {hint}topics in the bag: {topics}",
                    file=path,
                    field=field,
                    value=topic,
                    expected=f"a topic of type {' or '.join(types)}",
                )
            c = conns[topic]
            if c.msgtype not in types:
                raise DemoDataError(
                    f"topic {topic!r} has type {c.msgtype}",
                    file=path,
                    field=field,
                    value=c.msgtype,
                    expected=" or ".join(types),
                )
            return c

        want = {"pose": conn(pose_topic, POSE_TYPES, "pose_topic")}
        if plan_topic:
            want["plan"] = conn(plan_topic, PLAN_TYPES, "plan_topic")
        if cmd_topic:
            want["cmd"] = conn(cmd_topic, CMD_TYPES, "cmd_topic")
        if scan_topic:
            want["scan"] = conn(scan_topic, SCAN_TYPES, "scan_topic")
        by_id = {id(c): k for k, c in want.items()}
        got: dict[str, list[tuple[float, Any]]] = {k: [] for k in want}
        for c, logtime, raw in reader.messages(connections=list(want.values())):
            kind = by_id.get(id(c))
            if kind is None:
                kind = next(k for k, cc in want.items() if cc.topic == c.topic)
            msg = reader.deserialize(raw, c.msgtype)
            got[kind].append((_stamp(msg, logtime), msg))
    finally:
        reader.close()
    for kind, items in got.items():
        if not items:
            topic = want[kind].topic
            raise DemoDataError(
                f"topic {topic!r} has no messages",
                file=path,
                field=f"{kind}_topic",
                value=topic,
                expected="at least two messages",
            )
    ptype = want["pose"].msgtype
    poses = got["pose"]
    t = np.array([s for s, _ in poses])
    _check_times(t, path, pose_topic)
    s = Series(t=t, pose=np.array([_pose_of(m, ptype) for _, m in poses]))
    if ptype == "nav_msgs/msg/Odometry":
        s.vel_t = t
        s.velocity = np.array([(m.twist.twist.linear.x, m.twist.twist.angular.z) for _, m in poses])
    if "plan" in got:
        pt = np.array([st for st, _ in got["plan"]])
        _check_times(pt, path, plan_topic or "plan")
        plans = []
        for st, m in got["plan"]:
            if not m.poses:
                raise DemoDataError(
                    f"an empty plan at t = {st:.3f} s",
                    file=path,
                    field=str(plan_topic),
                    expected="plans with at least one pose",
                )
            plans.append(np.array([(p.pose.position.x, p.pose.position.y) for p in m.poses]))
        s.plan_t, s.plans = pt, plans
    if "cmd" in got:
        ctype = want["cmd"].msgtype
        ct = np.array([st for st, _ in got["cmd"]])
        _check_times(ct, path, cmd_topic or "cmd")
        s.cmd_t = ct
        if ctype == "sensor_msgs/msg/Joy":
            fwd, left = joy_axes
            vals = []
            for st, m in got["cmd"]:
                ax = np.asarray(m.axes, dtype=float)
                if len(ax) <= max(fwd, left):
                    raise DemoDataError(
                        f"Joy message at t = {st:.3f} s has {len(ax)} axes",
                        file=path,
                        field="joy_axes",
                        value=list(joy_axes),
                        expected=f"axis indices below {len(ax)}",
                    )
                vals.append((ax[fwd], ax[left]))
            s.joystick = np.array(vals)
        else:

            def tw(m: Any) -> Any:
                return m.twist if ctype.endswith("TwistStamped") else m

            s.command = np.array([(tw(m).linear.x, tw(m).angular.z) for _, m in got["cmd"]])
    if "scan" in got:
        st = np.array([x for x, _ in got["scan"]])
        _check_times(st, path, scan_topic or "scan")
        prof = profile or ChairProfile()
        s.clear_t = st
        s.clearance = np.stack([_scan_clearance(m, scan_origin, prof) for _, m in got["scan"]])
    return s


def _scan_clearance(m: Any, origin: tuple[float, float], prof: ChairProfile) -> np.ndarray:
    """``style_models.base.clearance`` of a ``LaserScan`` message."""
    r = np.asarray(m.ranges, dtype=float)
    a = float(m.angle_min) + float(m.angle_increment) * np.arange(len(r))
    # no return (not finite, or at or past range_max) and returns below range_min: nothing hit
    hit = np.isfinite(r) & (r >= float(m.range_min)) & (r < float(m.range_max))
    return scan_clearance(r[hit], a[hit], origin, prof)


# --------------------------------------------------------------------------- datasets


def import_files(
    files: Sequence[str | Path],
    *,
    label: str,
    fmt: str = "auto",
    dt: float | None = None,
    scenario: str | Path | None = None,
    goal: Sequence[float] | str | None = None,
    split: str = "train",
    held_out: Sequence[str | Path] = (),
    pose_topic: str = "/odom",
    plan_topic: str | None = None,
    cmd_topic: str | None = None,
    joy_axes: tuple[int, int] = (1, 0),
    scan_topic: str | None = None,
    scan_origin: tuple[float, float] = (0.0, 0.0),
) -> Demonstrations:
    """Import recordings as one dataset (one episode per file), all parsed before anything is written.

    Args:
        files: CSV files, ROS 1 ``.bag`` files or ROS 2 bag directories.
        label: the person who drove them.
        fmt: ``csv``, ``bag`` or ``auto`` (by suffix: ``.csv`` is CSV, the rest bags).
        dt: control period to resample to [s] (default: the scenario's, else 0.1).
        scenario: a scenario file whose map recomputes missing plans and whose
            goal and chair profile are used.
        goal: the goal pose ``[x, y, theta]``, or ``"last"`` for each recording's
            last pose (recordings that end where the person was going); default:
            the end of the last recorded plan when that is a whole plan (not the
            10-point look-ahead, whose end lies 18 cm ahead of the chair), else the
            scenario's goal, else the end of the look-ahead, else the last pose.
        split: the split every file of ``files`` goes to.
        held_out: more files of the same person, imported into the ``test``
            split (held-out recordings, as ``sctest check-person`` compares with).

            With ``scenario``, each episode's scene (its first pose as the
            start, the goal, the split, on that scenario's map) goes into the
            manifest's ``scenes_detail``, so that a simulated user can drive
            where the person drove (``sctest check-person``); the scene id is
            the file's stem (``run1``, then ``run1~2`` for a second file of
            that stem).
        pose_topic: for bags, the pose topic (see :func:`read_bag_series`).
        plan_topic: for bags, the global plan topic, or None.
        cmd_topic: for bags, the joystick or command topic, or None.
        joy_axes: for bags, the ``Joy.axes`` indices of the forward and left deflection.
        scan_topic: for bags, a ``LaserScan`` topic to keep as the ``clearance`` field, or None.
        scan_origin: for bags, where the scanner sits in the chair frame [m].
    """
    from harness.scenario import load_scenario

    if not files and not held_out:
        raise DataError("no file to import")
    if split not in ("train", "test"):
        raise DataError(f"unknown split {split!r}; expected train or test")
    every = [str(Path(f).resolve()) for f in [*files, *held_out]]
    twice = sorted({f for f in every if every.count(f) > 1})
    both = sorted({str(Path(f).resolve()) for f in files} & {str(Path(f).resolve()) for f in held_out})
    if twice and not both:
        raise DataError(f"{twice[0]}: given twice; each recording is one episode")
    if both:
        raise DataError(f"{both[0]}: given as a train file and as a held-out one; a recording is one or "
                        "the other (held-out recordings are never fitted on)")
    sc = load_scenario(scenario, check=False) if scenario else None
    prof = sc.chair if sc is not None else ChairProfile()
    dt = float(dt) if dt else (sc.dt if sc is not None else 0.1)
    planner = None
    if sc is not None:
        from harness.planner import make_planner

        planner = make_planner(sc, seed=0)
    episodes = []
    scenes: list[dict[str, Any]] = []
    for f, f_split in [*((f, split) for f in files), *((f, "test") for f in held_out)]:
        f = Path(f)
        kind = fmt if fmt != "auto" else ("csv" if f.suffix.lower() == ".csv" else "bag")
        if kind == "csv":
            s = read_csv_series(f)
        elif kind == "bag":
            s = read_bag_series(
                f, pose_topic=pose_topic, plan_topic=plan_topic, cmd_topic=cmd_topic, joy_axes=joy_axes,
                scan_topic=scan_topic, scan_origin=scan_origin, profile=prof,
            )
        else:
            raise DemoDataError(
                f"unknown format {fmt!r}", file=f, field="format", value=fmt, expected="csv, bag or auto"
            )
        fr = frames_from_series(s, file=f, dt=dt, profile=prof, planner=planner)
        whole_plan = s.plans is not None and not all(_is_paper_plan(np.asarray(p)) for p in s.plans[-1:])
        if isinstance(goal, str):
            if goal != "last":
                raise DemoDataError("unknown goal", file=f, field="goal", value=goal,
                                    expected="x,y,theta or 'last' (each recording's last pose)")
            g = fr["pose"][-1].copy()
        elif goal is not None:
            g = np.asarray(goal, dtype=float)
            if g.shape != (3,):
                raise DemoDataError(
                    "goal needs three numbers",
                    file=f,
                    field="goal",
                    value=list(goal),
                    expected="[x, y, theta]",
                )
        elif whole_plan:  # a recorded global plan ends where this recording was going
            g = np.array([*s.plans[-1][-1], fr["pose"][-1, 2]])
        elif sc is not None:
            g = sc.goal.as_array()
        elif s.plans is not None:  # the 10-point look-ahead: its end is only near the goal at the end
            g = np.array([*s.plans[-1][-1], fr["pose"][-1, 2]])
        else:
            g = fr["pose"][-1].copy()
        if sc is not None:
            b = sc.map.bounds
            if not (b.xmin <= g[0] <= b.xmax and b.ymin <= g[1] <= b.ymax):
                raise DemoDataError(
                    f"the goal ({g[0]:.2f}, {g[1]:.2f}) lies outside the map of {Path(scenario).name} "
                    f"[{b.xmin:g}, {b.ymin:g}, {b.xmax:g}, {b.ymax:g}]", file=f, field="goal",
                    value=g[:2].tolist(),
                    expected="a goal inside the scenario's map (--goal x,y,theta or --goal last)",
                )
        sid, n = f.stem, 1
        while any(e.scene == sid for e in episodes):
            n += 1
            sid = f"{f.stem}~{n}"
        if sc is not None:
            scenes.append(_scene_of(scenario, sid, fr["pose"], g, f_split))
        episodes.append(
            Episode(
                **fr,
                goal=g,
                label=label,
                scene=sid,
                split=f_split,
                user="import",
                seed=0,
                end_reason="recorded",
                meta={"source": str(f), "format": kind},
            )
        )
    info: dict[str, Any] = {"generator": "sctest demos import",
                            "source": [str(f) for f in [*files, *held_out]]}
    if scenes:
        info["scenes_detail"] = scenes
    return Demonstrations.from_episodes(episodes, dt=dt, info=info)


def _scene_of(scenario: str | Path, sid: str, pose: np.ndarray, goal: np.ndarray,
              split: str) -> dict[str, Any]:
    """The manifest entry of an imported episode's scene: its first pose to its goal on ``scenario``'s map.

    The path length is the recorded one (what the chair drove), which sets
    the time limit of a simulated drive there (``recording.demo_scenario``).
    """
    from style_models.recording import Scene

    length = float(np.sum(np.hypot(*np.diff(pose[:, :2], axis=0).T))) if len(pose) > 1 else math.nan
    return Scene(
        id=sid,
        scenario=str(Path(scenario).resolve()),
        start=tuple(float(v) for v in pose[0]),
        goal=tuple(float(v) for v in goal),
        split=split,
        kind="recorded",
        path_length=length,
    ).to_dict()
