"""``planner``: a user who follows the global plan smoothly (the paper's no-style baseline).

A pure-pursuit controller on the path preview with a soft heading gain, a
speed that falls with the heading error, with what the lidar sees ahead (a
person waits for a pedestrian) and with the distance to the goal (it
decelerates and comes to rest at the goal, as people do).

    alpha = atan2(l_y, l_x)                         heading error to the look-ahead point l
    omega = k_heading * alpha                        [rad/s]
    v     = v_pref * max(0, cos(alpha))^2 * min(1, sqrt(2 a_dec (d_goal - s)) / v_pref)
            * clip((free_ahead - d_stop) / (d_slow - d_stop), 0, 1)
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.scenario import Scenario
from harness.types import Command, Observation


class PlannerUserConfig(BaseModel):
    """Tunables of the plan-following user."""

    model_config = ConfigDict(extra="forbid")

    speed: float = Field(0.7, gt=0, description="preferred speed as a fraction of v_max")
    lookahead: float = Field(0.6, gt=0, description="pure-pursuit look-ahead distance [m]")
    k_heading: float = Field(1.5, gt=0, description="turn-rate gain on the heading error [1/s]")
    decel: float = Field(0.4, gt=0, description="comfortable deceleration near the goal [m/s^2]")
    slow_distance: float = Field(1.2, gt=0, description="free distance ahead below which it slows [m]")
    stop_distance: float = Field(0.2, ge=0, description="free distance ahead at which it waits [m]")


class PlannerUser:
    """Follows ``obs.preview`` with pure pursuit; deterministic (draws nothing)."""

    Config = PlannerUserConfig

    def __init__(self, config: PlannerUserConfig | None = None) -> None:
        self.config = config or PlannerUserConfig()
        self._angles: np.ndarray | None = None  # scan angles whose cos and sin are kept

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Remember the chair's half-width for the look-ahead corridor."""
        self._half_width = 0.5 * scenario.chair.width + 0.05
        self._front = scenario.chair.front_overhang
        self._angles = None

    def act(self, obs: Observation) -> Command:
        """Steer toward the look-ahead point; slow for obstacles and the goal."""
        c = self.config
        x, y, th = obs.pose.tolist()
        pts = obs.preview.tolist()  # Python floats: the same arithmetic, less overhead
        target = pts[-1]
        for p in pts:
            if math.hypot(p[0] - x, p[1] - y) >= c.lookahead:
                target = p
                break
        dx, dy = target[0] - x, target[1] - y
        lx = math.cos(th) * dx + math.sin(th) * dy
        ly = -math.sin(th) * dx + math.cos(th) * dy
        alpha = math.atan2(ly, lx) if (lx or ly) else 0.0
        prof = obs.profile
        v_pref = c.speed * prof.v_max
        d_goal = obs.goal_distance
        v_goal = math.sqrt(2.0 * c.decel * max(0.0, d_goal - 0.3 * obs.goal_tolerance))
        v = v_pref * max(0.0, math.cos(alpha)) ** 2 * min(1.0, v_goal / v_pref)
        v *= self._obstacle_scale(obs)
        omega = c.k_heading * alpha
        if d_goal < 0.5 * obs.goal_tolerance:
            v, omega = 0.0, 0.0
        return prof.clamp(Command(v, omega))

    def _obstacle_scale(self, obs: Observation) -> float:
        """Speed factor in [0, 1] from the free distance in the corridor ahead."""
        c = self.config
        a = obs.scan_angles
        if a is not self._angles:  # the same (read-only) array every step of an episode
            self._angles, self._cos, self._sin = a, np.cos(a), np.sin(a)
        r = obs.scan
        fx = obs.scan_origin[0] + r * self._cos
        fy = obs.scan_origin[1] + r * self._sin
        ahead = (fx > 0) & (np.abs(fy) < self._half_width)
        if not ahead.any():
            return 1.0
        free = float(fx[ahead].min()) - self._front
        return min(1.0, max(0.0, (free - c.stop_distance) / (c.slow_distance - c.stop_distance)))
