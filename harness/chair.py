"""The powered wheelchair: its limits and the (v, omega) -> wheel-speed map.

The physical model lives in ``harness/assets/wheelchair.urdf``; this module
holds the numbers every component needs (limits, footprint) so that users
and arbiters never have to read the URDF.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from harness.types import Command


class ChairProfile(BaseModel):
    """Limits and geometry of a rear-wheel-drive powered chair.

    The defaults describe a typical indoor chair with occupant: 1.0 m x
    0.65 m footprint, 0.17 m drive wheels on a 0.55 m track, 120 kg.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    v_max: float = Field(1.0, gt=0, description="forward speed limit [m/s]")
    v_min: float = Field(-0.5, le=0, description="reverse speed limit (negative) [m/s]")
    omega_max: float = Field(1.5, gt=0, description="turn-rate limit [rad/s]")
    a_max: float = Field(1.0, gt=0, description="linear acceleration limit [m/s^2]")
    alpha_max: float = Field(3.0, gt=0, description="angular acceleration limit [rad/s^2]")
    length: float = Field(1.0, gt=0, description="footprint length [m]")
    width: float = Field(0.65, gt=0, description="footprint width [m]")
    rear_overhang: float = Field(0.25, ge=0, description="distance from the drive axle to the back edge [m]")
    wheel_radius: float = Field(0.17, gt=0, description="drive-wheel radius [m]")
    track: float = Field(0.55, gt=0, description="distance between drive wheels [m]")
    mass: float = Field(120.0, gt=0, description="chair plus occupant [kg]")
    wheel_torque: float = Field(60.0, gt=0, description="torque limit per drive wheel [N m]")
    casters: Literal["sphere", "swivel"] = Field(
        "sphere",
        description=(
            "caster model: 'sphere' (frictionless spheres fixed to the frame, the default: "
            "the same driving within ~2 mm at ~40% of the physics cost) or 'swivel' "
            "(swivel forks with trailing wheels)"
        ),
    )

    @property
    def front_overhang(self) -> float:
        """Distance from the drive axle to the front edge [m]."""
        return self.length - self.rear_overhang

    @property
    def center_offset(self) -> float:
        """Footprint centre ahead of the drive axle (the pose origin) [m]."""
        return 0.5 * self.length - self.rear_overhang

    @property
    def circumradius(self) -> float:
        """Radius of the smallest circle about the footprint centre that covers it [m]."""
        return 0.5 * math.hypot(self.length, self.width)

    @property
    def inscribed_radius(self) -> float:
        """Half the footprint width [m]."""
        return 0.5 * self.width

    def clamp(self, cmd: Command) -> Command:
        """Clamp a command to the speed limits (keeps ``info``)."""
        v = min(max(cmd.v, self.v_min), self.v_max)
        w = min(max(cmd.omega, -self.omega_max), self.omega_max)
        if v == cmd.v and w == cmd.omega:
            return cmd
        return Command(v, w, cmd.info)

    def limit_rate(self, cmd: Command, prev: Command, dt: float) -> Command:
        """Limit the change from ``prev`` to ``cmd`` to the acceleration limits over ``dt`` [s]."""
        dv = self.a_max * dt
        dw = self.alpha_max * dt
        v = min(max(cmd.v, prev.v - dv), prev.v + dv)
        w = min(max(cmd.omega, prev.omega - dw), prev.omega + dw)
        return Command(v, w, cmd.info)

    def wheel_speeds(self, cmd: Command) -> tuple[float, float]:
        """Wheel angular speeds ``(left, right)`` [rad/s] for a command (differential drive)."""
        half = 0.5 * self.track
        left = (cmd.v - cmd.omega * half) / self.wheel_radius
        right = (cmd.v + cmd.omega * half) / self.wheel_radius
        return left, right

    def from_joystick(self, jx: float, jy: float) -> Command:
        """Map a joystick deflection to a command.

        Args:
            jx: forward deflection in [-1, 1] (clamped); negative reverses
                at ``|v_min|`` scale.
            jy: left deflection in [-1, 1] (clamped), positive turns left.
        """
        jx = min(max(jx, -1.0), 1.0)
        jy = min(max(jy, -1.0), 1.0)
        v = jx * self.v_max if jx >= 0 else -jx * self.v_min
        return Command(v, jy * self.omega_max)


def urdf_path() -> Path:
    """Path of the shipped wheelchair URDF."""
    return Path(str(resources.files("harness") / "assets" / "wheelchair.urdf"))
