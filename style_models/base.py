"""The base joystick controller every synthetic user starts from (the ``none`` style).

A person who follows a route steers toward a point a little ahead on it and
pushes the stick less when the turn is sharp, when something is in the way
and when the goal is near. This module is that person without any
impairment: a pure-pursuit controller on the path preview, with a *soft*
heading gain, whose output is a joystick deflection ``(u_x, u_y)`` in
``[-1, 1]^2`` (forward, left)::

    alpha = atan2(l_y, l_x)                  bearing of the look-ahead point l [rad]
    u_y   = k_heading * alpha / omega_max
    u_x   = s * cos(alpha)_+^2 * min(1, (sqrt(2 a_dec (d' - r_stop)) + v_creep) / v_pref) * f_obst
    d'    = d_goal - v (tau + dt)                   (where the chair will be when this acts)
    u    <- u + (dt / (tau + dt)) * (u_target - u)     (the hand's smoothing)

where ``s = v_pref / v_max``. The gain is soft on purpose (0.8 rad/s per
rad against 1.5-2 for a tracking controller): a stiff controller cancels
most of any perturbation a style adds, so the style would show in the
command stream but hardly in the trajectory (see ``docs/users.md``).

Inside ``stop_radius`` of the goal (or once past it, within the tolerance)
the person lets go of the stick: the chair decelerates and rests at the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.chair import ChairProfile
from harness.types import Observation

#: Speed [m/s] kept on the last centimetres so that the chair reaches ``stop_radius``.
CREEP = 0.04
#: Free distance [m] over which a parking person slows from full speed to ``park_stop``.
PARK_SPAN = 0.3


class BaseConfig(BaseModel):
    """Tunables of the plan-following base controller (shared by every style)."""

    model_config = ConfigDict(extra="forbid")

    speed: float = Field(0.6, gt=0, le=1.0, description="preferred speed as a fraction of v_max")
    lookahead: float = Field(0.8, gt=0, description="pure-pursuit look-ahead distance [m]")
    k_heading: float = Field(0.8, gt=0, description="turn-rate gain on the bearing error [rad/s per rad]")
    decel: float = Field(0.35, gt=0, description="comfortable deceleration toward the goal [m/s^2]")
    stop_radius: float = Field(
        0.12, gt=0, description="distance to the goal at which the stick is released [m]"
    )
    smoothing: float = Field(0.15, ge=0, description="time constant of the hand's smoothing [s]")
    slow_distance: float = Field(1.2, gt=0, description="free distance ahead below which it slows [m]")
    stop_distance: float = Field(0.2, ge=0, description="free distance ahead at which it waits [m]")
    park_distance: float = Field(1.0, ge=0, description="distance to the goal within which it parks [m]")
    park_stop: float = Field(0.05, ge=0, description="free distance ahead at which it stops when parking [m]")

    #: Parameters that vary from one demonstration of a person to the next.
    VARY: ClassVar[tuple[str, ...]] = ("speed", "k_heading", "lookahead")


@dataclass
class Context:
    """What the base controller worked out this step, shared with the style stages.

    Attributes:
        obs: the observation.
        t: time since the episode started [s].
        dt: control period [s].
        alpha: bearing of the look-ahead point in the chair frame [rad].
        goal_distance: distance to the goal [m].
        intent: the base controller's deflection ``(u_x, u_y)`` this step, shape (2,).
        speed: the preferred forward deflection ``v_pref / v_max`` (cruising).
        extra: per-step values stages want to log.
    """

    obs: Observation
    t: float
    dt: float
    alpha: float
    goal_distance: float
    intent: np.ndarray
    speed: float = 0.6
    extra: dict[str, float] = field(default_factory=dict)


def lookahead_point(obs: Observation, distance: float) -> np.ndarray:
    """The first preview (or plan) waypoint at least ``distance`` [m] from the chair, shape (2,)."""
    x, y = float(obs.pose[0]), float(obs.pose[1])
    pts = obs.preview if obs.preview is not None and len(obs.preview) else obs.plan
    for p in pts:
        if math.hypot(p[0] - x, p[1] - y) >= distance:
            return np.asarray(p, dtype=float)
    return np.asarray(pts[-1], dtype=float)


#: ``(angles, cos, sin)`` of the last read-only angle array seen (a lidar's rays do not move: the world hands
#: out one read-only array; the array is kept, so its ``id`` is not reused while it is here).
_TRIG: list[Any] = [None, None, None]


def _cos_sin(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cos(a), sin(a)``, computed once per read-only array (the same bits as computing them each time)."""
    if a is _TRIG[0]:
        return _TRIG[1], _TRIG[2]
    c, s = np.cos(a), np.sin(a)
    if not a.flags.writeable:
        _TRIG[:] = a, c, s
    return c, s


def _scan_points(r: np.ndarray, a: np.ndarray, origin: Any) -> tuple[np.ndarray, np.ndarray]:
    """Hit points of ranges ``r`` at angles ``a`` from ``origin``, in the chair frame (origin: the pose)."""
    ox, oy = (float(v) for v in origin) if origin is not None else (0.0, 0.0)
    c, s = _cos_sin(a)
    return ox + r * c, oy + r * s


def _free_in_corridor(hits: tuple[np.ndarray, np.ndarray], half_width: float, front: float) -> float | None:
    fx, fy = hits
    ahead = (fx > 0) & (np.abs(fy) < half_width)
    if not ahead.any():
        return None
    return float(fx[ahead].min()) - front


def free_ahead(obs: Observation, half_width: float, front: float) -> float | None:
    """Free distance [m] ahead of the chair's front in its corridor (``|y| < half_width``).

    ``None`` when there is no scan or nothing of it lies in the corridor ahead.
    What :meth:`BaseController.obstacle_scale` slows and waits on.
    """
    if obs.scan is None or len(obs.scan) == 0:
        return None
    return _free_in_corridor(_scan_points(obs.scan, obs.scan_angles, obs.scan_origin), half_width, front)


#: Clearances are clipped here [m]: beyond it nothing changes how a person drives.
CLEARANCE_MAX = 3.0
#: Margin [m] each side of the chair of the corridor a person looks ahead in.
CORRIDOR_MARGIN = 0.05


def corridor_half_width(profile: ChairProfile) -> float:
    """Half the width [m] of the corridor ahead a person slows and waits on: the chair's, plus a margin."""
    return 0.5 * profile.width + CORRIDOR_MARGIN


def clearance(obs: Observation) -> np.ndarray:
    """What the user sees of the obstacles, as two numbers [m], each clipped to ``[0, CLEARANCE_MAX]``.

    The free distance ahead in the chair's corridor (half the chair's width
    plus 5 cm each side, from its front: what the synthetic persons slow and
    wait on) and the nearest lidar hit in any direction, from the pose point
    less half the chair's width. No scan, or nothing ahead: ``CLEARANCE_MAX``. The
    recorder keeps it per frame (``style_models.demos``, field
    ``clearance``) and a LORD driver with ``clearance: true`` reads it.
    """
    scan = () if obs.scan is None else obs.scan
    return scan_clearance(scan, obs.scan_angles, obs.scan_origin, obs.profile)


def scan_clearance(ranges: np.ndarray, angles: np.ndarray, origin: Any, profile: ChairProfile) -> np.ndarray:
    """:func:`clearance` of one scan: ``ranges`` (n,) [m] at ``angles`` (n,) [rad] from ``origin``.

    ``origin``: where the ranges are measured from, ``(x, y)`` in the chair
    frame (x forward from the pose point, y left). What the importers call
    for a recorded ``LaserScan``. No ranges: ``CLEARANCE_MAX`` for both.
    """
    ranges = np.asarray(ranges, dtype=float)
    if ranges.size == 0:
        return np.full(2, CLEARANCE_MAX)
    hits = _scan_points(ranges, np.asarray(angles, dtype=float), origin)
    free = _free_in_corridor(hits, corridor_half_width(profile), profile.front_overhang)
    near = float(np.min(np.hypot(*hits))) - profile.inscribed_radius
    # clipped to [0, CLEARANCE_MAX] (np.clip's bits, without its cost on two numbers)
    ahead = CLEARANCE_MAX if free is None else free
    return np.array([min(max(v, 0.0), CLEARANCE_MAX) for v in (ahead, near)])


def to_chair_frame(pose: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """A world point expressed in the chair frame (x forward, y left) [m]."""
    dx, dy = float(p[0]) - float(pose[0]), float(p[1]) - float(pose[1])
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    return c * dx + s * dy, -s * dx + c * dy


class BaseController:
    """The plan-following person without impairment; deterministic (draws nothing)."""

    def __init__(self, config: BaseConfig) -> None:
        self.config = config
        self._u = np.zeros(2)
        self._arrived = False
        self._half_width = 0.35
        self._front = 0.75

    def reset(self, profile: ChairProfile) -> None:
        """Start an episode (the chair's size sets the corridor the lidar check looks at)."""
        self._u = np.zeros(2)
        self._arrived = False
        self._half_width = corridor_half_width(profile)
        self._front = profile.front_overhang

    @property
    def arrived(self) -> bool:
        """True once the person has let go of the stick at the goal."""
        return self._arrived

    def step(self, obs: Observation) -> Context:
        """Compute this step's intended deflection; see the module docstring."""
        c = self.config
        prof = obs.profile
        dt = float(obs.dt)
        d_goal = obs.goal_distance
        lx, ly = to_chair_frame(obs.pose, lookahead_point(obs, c.lookahead))
        alpha = math.atan2(ly, lx) if (lx or ly) else 0.0
        gx, _ = to_chair_frame(obs.pose, obs.goal)
        tol = float(obs.goal_tolerance)
        if d_goal <= c.stop_radius or (d_goal <= 0.8 * tol and gx < 0.0):
            self._arrived = True
        elif d_goal > tol:
            self._arrived = False
        if self._arrived:
            self._u = np.zeros(2)
            return Context(obs, float(obs.t), dt, alpha, d_goal, self._u.copy(), c.speed)
        v_pref = c.speed * prof.v_max
        # aim at where the chair will be once the hand and the chair have responded
        d_pred = d_goal - max(0.0, float(obs.velocity[0])) * (c.smoothing + dt)
        v_goal = math.sqrt(2.0 * c.decel * max(0.0, d_pred - c.stop_radius)) + CREEP
        v = v_pref * max(0.0, math.cos(alpha)) ** 2 * min(1.0, v_goal / v_pref)
        v *= self.obstacle_scale(obs, parking=d_goal < c.park_distance)
        target = np.array([v / prof.v_max, c.k_heading * alpha / prof.omega_max])
        np.clip(target, -1.0, 1.0, out=target)
        a = dt / (c.smoothing + dt) if c.smoothing > 0 else 1.0
        self._u = self._u + a * (target - self._u)
        return Context(obs, float(obs.t), dt, alpha, d_goal, self._u.copy(), c.speed)

    def obstacle_scale(self, obs: Observation, parking: bool = False) -> float:
        """Speed factor in [0, 1] from the free distance in the corridor ahead.

        When ``parking`` (the goal is near) the person accepts coming as close
        as ``park_stop`` [m] to what is ahead, as people do when they park,
        slowing over the last :data:`PARK_SPAN` only.
        """
        c = self.config
        free = free_ahead(obs, self._half_width, self._front)
        if free is None:
            return 1.0
        if parking:  # slow only over the last PARK_SPAN: no crawl into the goal
            stop = min(c.stop_distance, c.park_stop)
            span = PARK_SPAN
        else:
            stop = c.stop_distance
            span = max(1e-6, c.slow_distance - stop)
        return min(1.0, max(0.0, (free - stop) / span))
