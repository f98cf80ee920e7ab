"""``joystick:<device>``: a person at a real stick drives the simulated chair (Linux joystick API).

For recording a patient's demonstrations in the simulator, or for trying an
arbiter by hand::

    sctest demos generate --users joystick:/dev/input/js0 --user-param start_button=0 --label p07 \
        --per-user 10 --scenarios office --gui --out data/p07-sim   # 10 scenes in the pybullet window
    sctest run scenarios/doorway.yaml --user joystick:/dev/input/js0 --arbiter cbf_qp --gui

The device is read with the kernel's joystick interface (``/dev/input/js*``:
8-byte events of time, value, type and number; no extra package), without
blocking: every control step takes the events that arrived since the last
one and uses the latest position of each axis. The deflection is ``(forward,
left)`` in [-1, 1]: by default axis 1 pushed away (negative on most sticks)
is forward and axis 0 pushed left (negative) is left (``forward_axis``,
``left_axis``, ``invert_forward``, ``invert_left``), with a ``deadzone``
around the centre. The command is the chair profile's mapping of the
deflection, clamped to its limits, with the deflection in ``Command.info``
(``jx``, ``jy``), so a recording keeps exactly what the person did. A device
that stops answering (unplugged) ends the episode as an error (recorded as
such, never as a person who stopped; also listed in ``user.faults``); one
that cannot be opened is a ConfigError when the user is made.
"""

from __future__ import annotations

import errno
import os
import struct
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from harness.errors import ConfigError
from harness.scenario import Scenario
from harness.types import Command, Observation

EVENT = struct.Struct("<IhBB")  #: struct js_event: u32 time [ms], s16 value, u8 type, u8 number
JS_EVENT_BUTTON, JS_EVENT_AXIS, JS_EVENT_INIT = 0x01, 0x02, 0x80
AXIS_MAX = 32767.0


class JoystickConfig(BaseModel):
    """Parameters of ``joystick:<device>``."""

    model_config = ConfigDict(extra="forbid")

    forward_axis: int = Field(1, ge=0, le=255, description="the axis that drives forward and back")
    left_axis: int = Field(0, ge=0, le=255, description="the axis that turns")
    invert_forward: bool = Field(True, description="pushing the forward axis negative drives forward")
    invert_left: bool = Field(True, description="pushing the turn axis negative turns left")
    deadzone: float = Field(0.05, ge=0.0, lt=1.0, description="deflections below this are 0 (rescaled above)")
    start_button: int | None = Field(
        None, ge=0, le=255, description="wait at each episode's start until this button is pressed (none: go)"
    )
    start_timeout: float = Field(600.0, gt=0, description="how long to wait for the start button [s]")


class JoystickUser:
    """A person at a joystick device (see the module docstring)."""

    def __init__(self, device: str, config: JoystickConfig | None = None) -> None:
        self.device = device
        self.config = config or JoystickConfig()
        self.axes: dict[int, float] = {}
        self.faults: list[tuple[int, str]] = []
        self._fd: int | None = None
        try:
            self._fd = os.open(device, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as e:
            raise ConfigError(
                f"cannot open the joystick device {device!r} ({e.strerror})",
                path=f"joystick:{device}",
                value=device,
                expected="a readable joystick device such as /dev/input/js0 (ls /dev/input/js*; the user may "
                "need to be in the 'input' group)",
            ) from None
        self._buf = b""
        self._pressed = False

    def __repr__(self) -> str:
        return f"JoystickUser({self.device!r})"

    @property
    def reset_waits(self) -> bool:
        """Whether ``reset`` waits for a person (a start button): a suite's load check does not try it."""
        return self.config.start_button is not None

    def close(self) -> None:
        """Close the device."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __del__(self) -> None:
        try:
            self.close()
        except OSError:
            pass

    def _drain(self) -> str | None:
        """Read every event waiting; None, or why the device failed."""
        if self._fd is None:
            return "the device is closed"
        while True:
            try:
                chunk = os.read(self._fd, EVENT.size * 64)
            except BlockingIOError:
                break
            except OSError as e:
                if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    break
                return f"reading {self.device} failed ({e.strerror})"
            if not chunk:  # nothing more for now (a file or a pipe at its end)
                break
            self._buf += chunk
        n = len(self._buf) // EVENT.size
        for i in range(n):
            _, value, kind, number = EVENT.unpack_from(self._buf, i * EVENT.size)
            if kind & ~JS_EVENT_INIT == JS_EVENT_AXIS:
                self.axes[number] = value / AXIS_MAX
            elif kind == JS_EVENT_BUTTON and value and number == self.config.start_button:
                self._pressed = True  # a real press (not the state the driver reports on open)
        self._buf = self._buf[n * EVENT.size :]
        return None

    def deflection(self) -> tuple[float, float]:
        """``(forward, left)`` from the latest axis positions, dead zone applied, in [-1, 1]."""
        c = self.config

        def axis(i: int, invert: bool) -> float:
            v = float(np.clip(self.axes.get(i, 0.0), -1.0, 1.0))
            v = -v if invert else v
            m = abs(v)
            return 0.0 if m <= c.deadzone else float(np.sign(v) * (m - c.deadzone) / (1.0 - c.deadzone))

        return axis(c.forward_axis, c.invert_forward), axis(c.left_axis, c.invert_left)

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Start an episode: the events so far only set where the stick is now.

        With ``start_button``, wait until it is pressed (so that a person can
        get ready between scenes before the episode's clock runs).

        Raises:
            HarnessError: no press within ``start_timeout`` seconds, or the device failed while waiting.
        """
        import time

        from harness.errors import HarnessError

        self.faults = []
        why = self._drain()
        b = self.config.start_button
        if b is None:
            return
        self._pressed = False
        t0 = time.monotonic()
        while not self._pressed:
            if why is not None:
                raise HarnessError(f"joystick:{self.device}: {why} while waiting for button {b}")
            if time.monotonic() - t0 > self.config.start_timeout:
                raise HarnessError(f"joystick:{self.device}: button {b} was not pressed within "
                                   f"{self.config.start_timeout:g} s of the episode's start")
            time.sleep(0.02)
            why = self._drain()

    def act(self, obs: Observation) -> Command:
        """This step's command: the latest deflection through the chair profile."""
        why = self._drain()
        if why is not None:  # the episode ends as an error (recorded), not as a person who stopped
            from harness.errors import EpisodeError

            self.faults.append((int(obs.step), why))
            self.axes = {}
            raise EpisodeError(f"joystick:{self.device}: {why} at step {int(obs.step)}")
        jx, jy = self.deflection()
        cmd = obs.profile.clamp(obs.profile.from_joystick(jx, jy))
        return Command(cmd.v, cmd.omega, {"jx": jx, "jy": jy})


def make_joystick(rest: str, params: dict[str, Any] | None = None) -> JoystickUser:
    """The registry's factory for ``joystick:<device>``."""
    from style_models.synthetic import _validate

    if not rest:
        raise ConfigError("joystick needs a device", path="joystick", expected="joystick:/dev/input/js0")
    return JoystickUser(rest, _validate(JoystickConfig, params, f"joystick:{rest}"))
