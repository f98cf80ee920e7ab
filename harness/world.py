"""The pybullet world: the chair, the room, the lidar, contacts and clearance.

One :class:`World` is one episode: build it from a :class:`~harness.scenario.Scenario`,
drive it with :meth:`World.apply`, read it with :meth:`World.pose`,
:meth:`World.velocity`, :meth:`World.scan`, :meth:`World.clearance`,
:meth:`World.free_ahead` and :meth:`World.obstacles`, then :meth:`World.close`
it (or use it as a context manager). There is no ``reset()``: a fresh world
per episode costs ~20 ms (mostly ``p.connect``) and leaves no state behind,
which is what makes episodes bit-for-bit repeatable.

Each world owns its pybullet client (``p.DIRECT``, or ``p.GUI`` on request) and
passes its id to every call, so several worlds coexist in one process.
Importing this module connects to nothing.

Geometry
    * The chair is ``harness/assets/wheelchair.urdf`` (see its header). Its
      pose is the drive-axle midpoint projected on the floor and the heading
      of the chair's x axis. A scenario whose ``chair`` block changes the
      geometry (length, width, rear overhang, wheel radius, track, mass) or
      the caster model (``casters: swivel``) gets a URDF generated for it by
      :func:`harness.chair_urdf.chair_urdf` (the shipped file is that
      function's output for the defaults).
    * Casters: by default two frictionless spheres fixed to the frame (the
      chair's only joints are its drive wheels); ``casters: swivel`` gives
      swivel forks with trailing wheels instead, which drive the same within
      ~2 mm at about twice the physics cost.
    * Collision filtering (``GROUP_*``): the chair's body, one box over the
      whole footprint 0.05-1.0 m above the floor that contains every wheel,
      meets obstacles only; the wheels (spheres, for one clean rolling
      contact) meet the floor only. Contacts and clearance therefore look at
      the body link alone.
    * Static obstacles (bounds walls, walls, doorway jambs and boxes as
      rotated boxes; cylinders) are fixed compound bodies of at most 16
      shapes each (pybullet silently drops the rest), grouped spatially.
      Walls take their height from the model (1.0 m default), boxes and
      cylinders theirs.
    * Moving obstacles are kinematic cylinders (mass 0) moved with
      ``resetBasePositionAndOrientation`` to ``MovingObstacle.position(t)``
      **before every physics substep**, so contacts see them move smoothly
      (a teleport of 0.1 m per control step would punch into the chair);
      one that stands (before its ``start_time``, after the end of a ``once``
      path) is left where it is.
      Position look-ups use a precomputed copy of the path (the same
      arithmetic as ``MovingObstacle.position``, ~1 us instead of ~15 us).

Lidar
    A planar scanner at the footprint centre (:attr:`World.scan_origin`:
    ``center_offset`` ahead of the pose point, in the chair frame), at
    ``lidar.height`` above the floor, rays in the horizontal plane. Each ray
    starts on the footprint rectangle's boundary (plus 1 cm), so it never
    sees the chair, and its range is reported from the scan origin. Misses
    read ``lidar.range``. Gaussian noise of ``lidar.noise`` [m] is added to
    hits, drawn from the world's ``rng`` (nothing is drawn when it is 0).
    Obstacles no taller than the lidar are invisible to it.

    Two interchangeable backends (tested to agree: median difference under
    0.1 mm, at most ~2 mm where bullet's convex ray cast grazes a cylinder):
    ``"analytic"`` intersects the rays with the scenario's exact
    rectangles and circles in numpy, 5-10x faster than ``"bullet"`` (the
    default, ``lidar.backend`` of the scenario), which casts them with
    ``p.rayTestBatch`` against the pybullet bodies (180 rays, 20 obstacles:
    ~85 us against ~420 us). Where a ray starts inside an obstacle (the chair
    pressed into it) the analytic backend reads the start distance; bullet
    sees through that obstacle.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
from bisect import bisect_right
from collections.abc import Iterator
from typing import TYPE_CHECKING, Literal

import numpy as np

from harness.chair_urdf import chair_urdf, write_urdf
from harness.errors import EpisodeError, HarnessError
from harness.types import Command, Obstacles

if TYPE_CHECKING:  # pragma: no cover
    from harness.scenario import MovingObstacle, Scenario

#: Constraint-solver iterations per physics step (bullet's default is 50).
SOLVER_ITERATIONS = 50
#: Maximum shapes per compound body (pybullet silently drops the rest).
_COMPOUND_MAX = 16
#: Contacts count as touching when the reported distance is at most this [m]
#: (bullet keeps manifold points up to ~2 cm apart).
CONTACT_TOLERANCE = 1e-3
#: ``clearance()`` looks this far [m]; nothing nearer returns this value.
CLEARANCE_RANGE = 3.0
#: Rays start this far [m] outside the footprint rectangle.
RAY_START_MARGIN = 0.01
#: Coulomb friction of the caster swivel [N m] (a velocity motor with a low
#: force limit): damps caster shimmy without noticeably steering the chair.
CASTER_SWIVEL_FRICTION = 0.3
#: Rolling resistance of the caster wheel axles [N m].
CASTER_ROLL_FRICTION = 0.02
#: Tyre friction coefficients.
DRIVE_WHEEL_FRICTION = 1.0
CASTER_WHEEL_FRICTION = 0.8
#: Friction of the chair's body against walls and obstacles.
BODY_FRICTION = 0.4

#: Collision groups (bit masks). Bullet gives ray tests group 1 and a ray
#: sees a body only if that body's mask has bit 1, so the chair's body is
#: group 1 and obstacles (mask: the chair only) never pair with each other
#: in the broadphase (with 100 obstacles such pairs cost ~1 ms per control
#: step as compounds, ~4.5 ms as single bodies). Rays are cast with
#: ``collisionFilterMask=GROUP_OBSTACLE``: they see obstacles only.
GROUP_CHAIR = 1
GROUP_OBSTACLE = 2
GROUP_FLOOR = 4
GROUP_WHEEL = 8
_OBSTACLE_MASK = GROUP_CHAIR

_WHEEL_JOINTS = ("left_wheel_joint", "right_wheel_joint")
_SWIVEL_JOINTS = ("left_caster_swivel", "right_caster_swivel")
_CASTER_WHEEL_JOINTS = ("left_caster_wheel_joint", "right_caster_wheel_joint")
_SPHERE_CASTER_JOINTS = ("left_caster_joint", "right_caster_joint")

LidarBackend = Literal["analytic", "bullet"]


# ---------------------------------------------------------------------------
# Helpers


class _Mover:
    """Fast position look-up for one :class:`MovingObstacle` (same arithmetic)."""

    __slots__ = ("pts", "cum", "seg", "total", "speed", "start_time", "end_time", "mode")

    def __init__(self, m: MovingObstacle) -> None:
        pts = np.asarray(m.path, dtype=float)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.pts = [tuple(map(float, q)) for q in pts]
        self.seg = [float(s) for s in seg]
        self.cum = [0.0, *map(float, np.cumsum(seg))]
        self.total = float(seg.sum())
        self.speed = float(m.speed)
        self.start_time = float(m.start_time)
        self.mode = m.mode
        # It stands at pts[0] until start_time and, in "once" mode, at the end from end_time on.
        if self.total <= 0 or self.speed <= 0:
            self.end_time = -math.inf  # never moves
        elif self.mode == "once":
            self.end_time = self.start_time + self.total / self.speed
        else:
            self.end_time = math.inf

    def position(self, t: float) -> tuple[float, float]:
        total = self.total
        s = max(0.0, t - self.start_time) * self.speed
        if total <= 0:
            return self.pts[0]
        if self.mode == "once":
            s = min(s, total)
        elif self.mode == "loop":
            s = s % total
        else:
            s = s % (2 * total)
            if s > total:
                s = 2 * total - s
        nseg = len(self.seg)
        i = min(max(bisect_right(self.cum, s) - 1, 0), nseg - 1)
        f = (s - self.cum[i]) / self.seg[i] if self.seg[i] > 0 else 0.0
        (x0, y0), (x1, y1) = self.pts[i], self.pts[i + 1]
        return x0 + f * (x1 - x0), y0 + f * (y1 - y0)


def _group_static(items: list) -> list[list]:
    """Chunks of static shapes, one compound body each, grouped spatially.

    Rows of 2 m, then along x, cut into chunks of 16. Few compounds beat
    many small ones here: one ``getClosestPoints`` per compound, and the
    compound's own tree skips far children (measured: 20 obstacles clearance
    8 us in rows vs 30 us in 2.5 m cells vs 47 us as single bodies).
    """
    items = sorted(items, key=lambda it: (math.floor(it[1][1] / 2.0), float(it[1][0])))
    return [items[k : k + _COMPOUND_MAX] for k in range(0, len(items), _COMPOUND_MAX)]


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def scan_angles_for(rays: int, fov: float) -> np.ndarray:
    """Ray angles in the chair frame [rad] for ``rays`` rays over ``fov``.

    A full circle gives ``-pi + 2 pi i / n`` (ray ``n/2`` points straight
    ahead when ``n`` is even); a narrower field spans ``[-fov/2, fov/2]``
    with both ends included.
    """
    if fov >= 2.0 * math.pi - 1e-9:
        return -math.pi + 2.0 * math.pi * np.arange(rays) / rays
    if rays == 1:
        return np.zeros(1)
    return np.linspace(-0.5 * fov, 0.5 * fov, rays)


# ---------------------------------------------------------------------------
# The world


def gui_unavailable() -> str | None:
    """Why pybullet's GUI window cannot open in this process, or ``None`` when it may.

    On Linux the window needs an X display: without ``DISPLAY`` pybullet
    would end the whole process (exit status 1, its message swallowed with
    its banner) instead of raising.
    """
    if not sys.platform.startswith("linux"):
        return None
    way_out = ("run without --gui (headless; --out DIR keeps the step log), or under a virtual display: "
               "xvfb-run -a sctest ...")
    display = os.environ.get("DISPLAY", "")
    if not display:
        return f"no display to open the pybullet window on (DISPLAY is not set); {way_out}"
    m = re.fullmatch(r"(?:unix)?:(\d+)(?:\.\d+)?", display)
    if m:  # a local display: an X server listens on its socket (a file, or the abstract one)
        sock = f"/tmp/.X11-unix/X{m.group(1)}"
        try:
            with open("/proc/net/unix", encoding="ascii", errors="replace") as fh:
                names = {line.split()[-1] for line in fh if line.strip()}
            listening = sock in names or f"@{sock}" in names
        except OSError:
            listening = True  # cannot tell: let pybullet try
        if not os.path.exists(sock) and not listening:
            return f"DISPLAY is {display!r} but no X server listens there (no {sock}); {way_out}"
    return None


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Send C-level stdout and stderr (fds 1, 2) to /dev/null for the block.

    pybullet's C extension prints a "pybullet build time" banner when it is
    imported and when it connects; it would corrupt ``sctest run --json``
    output and progress bars. Python exceptions raised inside the block are
    not lost: they propagate and are printed after the fds are restored.
    """
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    try:
        saved = (os.dup(1), os.dup(2))
    except OSError:  # no fds (embedded interpreters)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
        try:  # the banner may sit in C's stdio buffer: flush it into /dev/null
            import ctypes

            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def import_pybullet():  # noqa: ANN201
    """Import pybullet without its banner on stdout."""
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with quiet_stdout():
        import pybullet
    import atexit

    atexit.register(_mute_c_stdout_at_exit)
    return pybullet


def _mute_c_stdout_at_exit() -> None:
    """Pybullet writes its banner again while the process exits.

    Runs after Python has printed any traceback: flush Python's streams, then
    point fds 1 and 2 at /dev/null so the banner goes nowhere.
    """
    import sys

    try:
        sys.stdout.flush()
        sys.stderr.flush()
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
    except (OSError, ValueError):
        pass


class World:
    """A pybullet world for one episode of one scenario.

    Args:
        scenario: the (realised) scenario to build.
        rng: the generator for the world's own random draws (lidar noise).
        gui: open a pybullet GUI window instead of a headless client.
        lidar_backend: ``"bullet"`` (``p.rayTestBatch``) or ``"analytic"``
            (exact ray-rectangle/circle intersection in numpy, ~5x cheaper);
            both give the same ranges (tested). Default: ``scenario.lidar.backend``.

    Attributes:
        client: the pybullet physics client id (pass it as ``physicsClientId``).
        chair_id: body id of the chair.
        wheel_joints: joint indices ``(left, right)`` of the drive wheels.
        caster_joints: joint indices of the casters: ``(left, right)`` fixed
            joints of the default sphere casters, ``(swivel_l, swivel_r,
            wheel_l, wheel_r)`` of swivel casters (``chair: {casters: swivel}``).
        static_ids: body ids of the static obstacle compounds.
        moving_ids: body ids of the moving obstacles, in ``scenario.map.moving`` order.
        floor_id: body id of the floor.
        profile: ``scenario.chair``.
        mass: the chair's total mass as loaded [kg].
        substeps: physics steps per :meth:`apply`.
        dt: control period [s]; ``dt_physics``: the physics step [s].
        step_count: control steps applied so far.
        scan_range: the lidar's maximum range [m].
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        rng: np.random.Generator,
        gui: bool = False,
        lidar_backend: LidarBackend | None = None,
    ) -> None:
        p = import_pybullet()

        if lidar_backend is None:
            lidar_backend = scenario.lidar.backend
        if lidar_backend not in ("analytic", "bullet"):
            raise ValueError(f"lidar_backend must be 'analytic' or 'bullet', got {lidar_backend!r}")
        self._p = p
        self._closed = True
        self.scenario = scenario
        self.profile = scenario.chair
        self.lidar_backend: LidarBackend = lidar_backend
        self._rng = rng
        self.substeps = scenario.rates.substeps
        self.dt = 1.0 / scenario.rates.control
        self.dt_physics = 1.0 / scenario.rates.physics
        self._gui = gui
        if gui and (why := gui_unavailable()):
            raise HarnessError(f"gui=True: {why}")
        with quiet_stdout():
            self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect (only one GUI per process)")
        self._closed = False
        cid = self.client
        try:
            if gui:
                p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 0, physicsClientId=cid)
                p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
            p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
            p.setPhysicsEngineParameter(
                fixedTimeStep=self.dt_physics,
                numSubSteps=0,
                deterministicOverlappingPairs=1,
                numSolverIterations=SOLVER_ITERATIONS,
                physicsClientId=cid,
            )
            self._build_floor()
            self._build_static()
            self._build_moving()
            self._build_chair()
            if gui:
                p.configureDebugVisualizer(p.COV_ENABLE_RENDERING, 1, physicsClientId=cid)
        except BaseException:
            self.close()
            raise

        self.step_count = 0
        self._base_step = -1  # step_count of _base_cache
        self._obstacles_step = -1  # step_count of _obstacles_cache (moving obstacles)
        self._clearance_step = -1  # step_count of the last clearance() (a lower bound then)
        self._clearance = 0.0
        prof = self.profile
        com_x = self._com_local[0]
        self._rho = math.hypot(
            max(prof.front_overhang - com_x, prof.rear_overhang + com_x), 0.5 * prof.width
        ) + abs(com_x)
        self._target = (0.0, 0.0)  # ramped (v, omega) wheel target after the last substep
        self._last_contact = False
        self._last_scan: np.ndarray | None = None
        self._init_lidar()

    # ------------------------------------------------------------------ build

    def _build_floor(self) -> None:
        # A thin box, not a GEOM_PLANE: creating a plane body costs 3-9 ms, a
        # box 0.3 ms. It reaches past the bounds farther than the chair can
        # drive within the time limit (for rooms with ``closed: false``).
        p, cid = self._p, self.client
        b = self.scenario.map.bounds
        margin = max(100.0, self.profile.v_max * self.scenario.time_limit + 10.0)
        half = [0.5 * (b.xmax - b.xmin) + margin, 0.5 * (b.ymax - b.ymin) + margin, 0.05]
        centre = [0.5 * (b.xmin + b.xmax), 0.5 * (b.ymin + b.ymax), -0.05]
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis = -1
        if self._gui:
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=half, rgbaColor=[0.85, 0.85, 0.8, 1], physicsClientId=cid
            )
        self.floor_id = p.createMultiBody(0.0, shape, vis, basePosition=centre, physicsClientId=cid)
        p.changeDynamics(self.floor_id, -1, lateralFriction=1.0, physicsClientId=cid)
        p.setCollisionFilterGroupMask(self.floor_id, -1, GROUP_FLOOR, GROUP_WHEEL, physicsClientId=cid)

    def _build_static(self) -> None:
        p, cid = self._p, self.client
        sc = self.scenario
        boxes = [a for _, a in sc.static_boxes()]
        box_h = [w.height for _, w in sc.all_walls()] + [bx.height for bx in sc.map.boxes]
        circles = [a for _, a in sc.static_circles()]
        cyl_h = [c.height for c in sc.map.cylinders]
        self._static_boxes = np.array(boxes, dtype=float).reshape(-1, 5)
        self._static_circles = np.array(circles, dtype=float).reshape(-1, 3)
        self._static_box_h = np.array(box_h, dtype=float)
        self._static_circle_h = np.array(cyl_h, dtype=float)
        for a in (self._static_boxes, self._static_circles):
            a.setflags(write=False)

        items = [("box", a, h) for a, h in zip(boxes, box_h, strict=True)]
        items += [("cyl", a, h) for a, h in zip(circles, cyl_h, strict=True)]
        self.static_ids: list[int] = []
        for chunk in _group_static(items):
            types, radii, halves, lengths, pos, orn = [], [], [], [], [], []
            for kind, a, h in chunk:
                if kind == "box":
                    types.append(p.GEOM_BOX)
                    radii.append(0.0)
                    halves.append([float(a[2]), float(a[3]), 0.5 * h])
                    lengths.append(0.0)
                    orn.append(_yaw_quat(float(a[4])))
                else:
                    types.append(p.GEOM_CYLINDER)
                    radii.append(float(a[2]))
                    halves.append([0.0, 0.0, 0.0])
                    lengths.append(float(h))
                    orn.append((0.0, 0.0, 0.0, 1.0))
                pos.append([float(a[0]), float(a[1]), 0.5 * h])
            shape = p.createCollisionShapeArray(
                types,
                radii=radii,
                halfExtents=halves,
                lengths=lengths,
                collisionFramePositions=pos,
                collisionFrameOrientations=orn,
                physicsClientId=cid,
            )
            vis = -1
            if self._gui:
                vis = p.createVisualShapeArray(
                    types,
                    radii=radii,
                    halfExtents=halves,
                    lengths=lengths,
                    visualFramePositions=pos,
                    visualFrameOrientations=orn,
                    rgbaColors=[[0.6, 0.55, 0.5, 1]] * len(types),
                    physicsClientId=cid,
                )
            bid = p.createMultiBody(0.0, shape, vis, physicsClientId=cid)
            p.changeDynamics(bid, -1, lateralFriction=0.5, physicsClientId=cid)
            p.setCollisionFilterGroupMask(bid, -1, GROUP_OBSTACLE, _OBSTACLE_MASK, physicsClientId=cid)
            self.static_ids.append(bid)

    def _build_moving(self) -> None:
        p, cid = self._p, self.client
        moving = self.scenario.map.moving
        self._movers = [_Mover(m) for m in moving]
        self._mover_r = [float(m.radius) for m in moving]
        self._mover_z = [0.5 * float(m.height) for m in moving]
        self._mover_h = [float(m.height) for m in moving]
        self.moving_ids: list[int] = []
        self._mover_xy: list[tuple[float, float]] = []
        for m, mv in zip(moving, self._movers, strict=True):
            shape = p.createCollisionShape(
                p.GEOM_CYLINDER, radius=m.radius, height=m.height, physicsClientId=cid
            )
            vis = -1
            if self._gui:
                vis = p.createVisualShape(
                    p.GEOM_CYLINDER,
                    radius=m.radius,
                    length=m.height,
                    rgbaColor=[0.85, 0.3, 0.2, 1],
                    physicsClientId=cid,
                )
            x, y = mv.position(0.0)
            bid = p.createMultiBody(0.0, shape, vis, basePosition=[x, y, 0.5 * m.height], physicsClientId=cid)
            p.setCollisionFilterGroupMask(bid, -1, GROUP_OBSTACLE, _OBSTACLE_MASK, physicsClientId=cid)
            self.moving_ids.append(bid)
            self._mover_xy.append((x, y))
        # settled: it will not move again (its body already stands where it stays)
        self._mover_settled = [mv.end_time == -math.inf for mv in self._movers]

    def _build_chair(self) -> None:
        p, cid = self._p, self.client
        st = self.scenario.start
        path, temporary = write_urdf(self.profile)
        try:
            chair = p.loadURDF(
                path,
                basePosition=[st.x, st.y, self.profile.wheel_radius],
                baseOrientation=_yaw_quat(st.theta),
                flags=p.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=cid,
            )
        finally:
            if temporary:
                os.unlink(path)
        self.chair_id = chair
        names = {}
        for j in range(p.getNumJoints(chair, physicsClientId=cid)):
            info = p.getJointInfo(chair, j, physicsClientId=cid)
            names[info[1].decode()] = j
        self.wheel_joints = tuple(names[n] for n in _WHEEL_JOINTS)
        for j in self.wheel_joints:
            p.changeDynamics(
                chair,
                j,
                lateralFriction=DRIVE_WHEEL_FRICTION,
                rollingFriction=0.0,
                spinningFriction=0.0,
                physicsClientId=cid,
            )
        p.changeDynamics(chair, -1, lateralFriction=BODY_FRICTION, physicsClientId=cid)
        # The body meets obstacles only; the wheels meet the floor only.
        p.setCollisionFilterGroupMask(chair, -1, GROUP_CHAIR, GROUP_OBSTACLE, physicsClientId=cid)
        if self.profile.casters == "sphere":
            cwheels = [names[n] for n in _SPHERE_CASTER_JOINTS]
            self.caster_joints = tuple(cwheels)
            # Fixed spheres, frictionless on the floor: they carry the front, never steer.
            for j in cwheels:
                p.changeDynamics(
                    chair,
                    j,
                    lateralFriction=0.0,
                    rollingFriction=0.0,
                    spinningFriction=0.0,
                    physicsClientId=cid,
                )
            for j in (*self.wheel_joints, *cwheels):
                p.setCollisionFilterGroupMask(chair, j, GROUP_WHEEL, GROUP_FLOOR, physicsClientId=cid)
        else:
            swivels = [names[n] for n in _SWIVEL_JOINTS]
            cwheels = [names[n] for n in _CASTER_WHEEL_JOINTS]
            self.caster_joints = (*swivels, *cwheels)
            for j in cwheels:
                p.changeDynamics(
                    chair,
                    j,
                    lateralFriction=CASTER_WHEEL_FRICTION,
                    rollingFriction=0.0,
                    spinningFriction=0.0,
                    physicsClientId=cid,
                )
            for j in (*self.wheel_joints, *cwheels):
                p.setCollisionFilterGroupMask(chair, j, GROUP_WHEEL, GROUP_FLOOR, physicsClientId=cid)
            for j in swivels:
                p.setCollisionFilterGroupMask(chair, j, 0, 0, physicsClientId=cid)
            # Casters: free swivel with a little Coulomb friction, free-rolling wheels.
            p.setJointMotorControlArray(
                chair,
                swivels + cwheels,
                p.VELOCITY_CONTROL,
                targetVelocities=[0.0] * 4,
                forces=[CASTER_SWIVEL_FRICTION] * 2 + [CASTER_ROLL_FRICTION] * 2,
                physicsClientId=cid,
            )
        # Drive wheels: velocity servos, holding still until commanded.
        self._wheel_list = list(self.wheel_joints)
        self._torque = float(self.profile.wheel_torque)
        p.setJointMotorControlArray(
            chair,
            self._wheel_list,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0, 0.0],
            forces=[self._torque] * 2,
            physicsClientId=cid,
        )
        dyn = p.getDynamicsInfo(chair, -1, physicsClientId=cid)
        self._com_local = tuple(float(c) for c in dyn[3])  # base COM in the base-link frame
        self.mass = float(dyn[0]) + sum(
            float(p.getDynamicsInfo(chair, j, physicsClientId=cid)[0])
            for j in range(p.getNumJoints(chair, physicsClientId=cid))
        )

    def _contact_reach(self, v: float, omega: float, active: list | None = None) -> float:
        """How much the gap between the chair's body and an obstacle can close in the next ``dt`` [m].

        For a step towards the (clamped) command ``(v, omega)``: every point
        of the body moves at most ``|v_c| + |w| * rho`` (``rho``: the body's
        farthest point from the centre of mass plus the latter's offset from
        the drive axle), where ``|v_c|`` and ``|w|`` are the larger of the
        measured base speeds now and the wheel targets, which ramp from the
        present target towards the command within the profile's limits; a
        moving obstacle that may move during the step (``active``, default
        all) at most its speed. 1.5 times that (servo overshoot, a push) plus
        5 cm. :meth:`apply` skips the contact queries of a step that starts
        farther than this from every obstacle.
        """
        (vx, vy, vz), (wx, wy, wz) = self._p.getBaseVelocity(self.chair_id, physicsClientId=self.client)
        tv, tw = self._target
        vb = max(abs(tv), abs(v), math.sqrt(vx * vx + vy * vy + vz * vz))
        wb = max(abs(tw), abs(omega), math.sqrt(wx * wx + wy * wy + wz * wz))
        movers = self._movers if active is None else [mv for _, mv in active]
        speed = vb + wb * self._rho + max((mv.speed for mv in movers), default=0.0)
        return 1.5 * speed * self.dt + 0.05

    def _init_lidar(self) -> None:
        lid = self.scenario.lidar
        prof = self.profile
        self.scan_range = float(lid.range)
        self._lidar_height = float(lid.height)
        self._noise = float(lid.noise)
        ang = scan_angles_for(lid.rays, lid.fov)
        ang.setflags(write=False)
        self._angles = ang
        self._cos = np.cos(ang)
        self._sin = np.sin(ang)
        hx, hy = 0.5 * prof.length, 0.5 * prof.width
        with np.errstate(divide="ignore"):
            s = np.minimum(hx / np.abs(self._cos), hy / np.abs(self._sin))
        self._ray_start = np.minimum(s + RAY_START_MARGIN, self.scan_range)
        self._scan_origin = np.array([prof.center_offset, 0.0])
        self._scan_origin.setflags(write=False)
        # What the lidar sees: obstacles taller than its plane.
        h = self._lidar_height
        b = self._static_boxes[self._static_box_h > h]
        self._ray_boxes = b
        self._ray_bc = np.cos(b[:, 4])
        self._ray_bs = np.sin(b[:, 4])
        self._ray_circles = self._static_circles[self._static_circle_h > h]
        self._ray_movers = [i for i, mh in enumerate(self._mover_h) if mh > h]

    # --------------------------------------------------------------- lifecycle

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if not getattr(self, "_closed", True):
            self._closed = True
            try:
                self._p.disconnect(physicsClientId=self.client)
            except Exception:  # pragma: no cover - already gone
                pass

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover
            pass

    # ------------------------------------------------------------------ state

    @property
    def t(self) -> float:
        """Time since the episode started [s] (``step_count * dt``)."""
        return self.step_count * self.dt

    @property
    def last_contact(self) -> bool:
        """Whether the chair's body touched an obstacle during the last :meth:`apply`."""
        return self._last_contact

    @property
    def target(self) -> Command:
        """The ramped (acceleration-limited) wheel target after the last :meth:`apply`."""
        return Command(*self._target)

    def _base(self) -> tuple[float, float, float, float, float, float, float]:
        """The drive-axle midpoint (at axle height) and the base quaternion.

        Kept for the current step: the state changes only in :meth:`apply`
        (pose, scan and clearance all read it every step).
        """
        if self._base_step == self.step_count:
            return self._base_cache
        (cx, cy, cz), (qx, qy, qz, qw) = self._p.getBasePositionAndOrientation(
            self.chair_id, physicsClientId=self.client
        )
        lx, ly, lz = self._com_local
        # axle = com - R @ com_local
        ax = cx - (
            (1 - 2 * (qy * qy + qz * qz)) * lx + 2 * (qx * qy - qz * qw) * ly + 2 * (qx * qz + qy * qw) * lz
        )
        ay = cy - (
            2 * (qx * qy + qz * qw) * lx + (1 - 2 * (qx * qx + qz * qz)) * ly + 2 * (qy * qz - qx * qw) * lz
        )
        az = cz - (
            2 * (qx * qz - qy * qw) * lx + 2 * (qy * qz + qx * qw) * ly + (1 - 2 * (qx * qx + qy * qy)) * lz
        )
        self._base_cache = out = (ax, ay, az, qx, qy, qz, qw)
        self._base_step = self.step_count
        return out

    def pose(self) -> np.ndarray:
        """True pose ``[x, y, theta]``: the drive-axle midpoint and the heading [m, m, rad]."""
        ax, ay, _, qx, qy, qz, qw = self._base()
        theta = math.atan2(2 * (qx * qy + qz * qw), 1 - 2 * (qy * qy + qz * qz))
        return np.array([ax, ay, theta])

    def base_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Axle-midpoint ``(x, y, z)`` [m] and body ``(roll, pitch, yaw)`` [rad], for checks."""
        ax, ay, az, qx, qy, qz, qw = self._base()
        rpy = self._p.getEulerFromQuaternion((qx, qy, qz, qw))
        return np.array([ax, ay, az]), np.array(rpy)

    def velocity(self) -> np.ndarray:
        """Measured ``[v, omega]``: forward speed of the axle midpoint [m/s], yaw rate [rad/s]."""
        p, cid = self._p, self.client
        (vx, vy, _), (wx, wy, wz) = p.getBaseVelocity(self.chair_id, physicsClientId=cid)
        qx, qy, qz, qw = self._base()[3:]
        lx, ly, lz = self._com_local
        # d = axle - com = -R @ com_local; v_axle = v_com + w x d (cancels the seat's pitch wobble)
        dx = -(
            (1 - 2 * (qy * qy + qz * qz)) * lx + 2 * (qx * qy - qz * qw) * ly + 2 * (qx * qz + qy * qw) * lz
        )
        dy = -(
            2 * (qx * qy + qz * qw) * lx + (1 - 2 * (qx * qx + qz * qz)) * ly + 2 * (qy * qz - qx * qw) * lz
        )
        dz = -(
            2 * (qx * qz - qy * qw) * lx + 2 * (qy * qz + qx * qw) * ly + (1 - 2 * (qx * qx + qy * qy)) * lz
        )
        vax = vx + wy * dz - wz * dy
        vay = vy + wz * dx - wx * dz
        hx = 1 - 2 * (qy * qy + qz * qz)
        hy = 2 * (qx * qy + qz * qw)
        n = math.hypot(hx, hy) or 1.0
        return np.array([(vax * hx + vay * hy) / n, wz])

    # ---------------------------------------------------------------- control

    def apply(self, cmd: Command) -> None:
        """Execute ``cmd`` for one control period ``dt``.

        The command is clamped to the chair's speed limits; the wheel target
        ramps towards it within ``a_max`` / ``alpha_max`` from the previous
        target, once per physics substep; the drive wheels are velocity
        servos limited to ``wheel_torque`` [N m]. Moving obstacles advance
        before every substep. Sets :attr:`last_contact` (the chair's body
        within :data:`CONTACT_TOLERANCE` of an obstacle after any substep)
        and advances :attr:`t` by ``dt``.

        The contact query runs after every substep, except in a step that
        starts farther from every obstacle than the chair and the movers can
        close within ``dt`` (:meth:`_contact_reach`: 5 cm at rest, ~0.4 m at
        full speed and turn rate), as measured by a :meth:`clearance` call at
        this step's state (the episode loop makes one every step): no contact
        can begin there.

        Raises:
            EpisodeError: when ``cmd`` is not finite.
        """
        if not (math.isfinite(cmd.v) and math.isfinite(cmd.omega)):
            raise EpisodeError(
                f"non-finite command ({cmd.v}, {cmd.omega})",
                step=self.step_count,
                component="world",
            )
        p, cid, chair = self._p, self.client, self.chair_id
        prof = self.profile
        cmd = prof.clamp(cmd)
        cv, cw = float(cmd.v), float(cmd.omega)
        dtp = self.dt_physics
        dv = prof.a_max * dtp
        dw = prof.alpha_max * dtp
        half = 0.5 * prof.track
        rw = prof.wheel_radius
        v, w = self._target
        wheels = self._wheel_list
        forces = [self._torque, self._torque]
        vel_ctrl = p.VELOCITY_CONTROL
        motors = p.setJointMotorControlArray
        step = p.stepSimulation
        contacts = p.getContactPoints
        reset = p.resetBasePositionAndOrientation
        movers = self._movers
        ids, zs, xy = self.moving_ids, self._mover_z, self._mover_xy
        t0 = self.t
        settled = self._mover_settled
        # Movers that may move during this step; one standing before its start time
        # or after the end of a "once" path is not touched (its body is already there).
        t_last = t0 + self.substeps * dtp  # the last substep's tk, computed the same way
        active = [(i, mv) for i, mv in enumerate(movers) if not settled[i] and t_last > mv.start_time]
        # Contacts are queried after every substep, unless clearance() measured at this
        # step's state is too large for anything to touch before the step ends.
        check = not (
            self._clearance_step == self.step_count
            and self._clearance > 0.05
            and self._clearance > self._contact_reach(cv, cw, active)
        )
        touched = False
        tol = CONTACT_TOLERANCE
        ident = (0.0, 0.0, 0.0, 1.0)
        for k in range(self.substeps):
            if k == 0 or v != cv or w != cw:
                nv = min(max(cv, v - dv), v + dv)
                nw = min(max(cw, w - dw), w + dw)
                if k == 0 or nv != v or nw != w:
                    v, w = nv, nw
                    motors(
                        chair,
                        wheels,
                        vel_ctrl,
                        targetVelocities=[(v - w * half) / rw, (v + w * half) / rw],
                        forces=forces,
                        physicsClientId=cid,
                    )
            if active:
                tk = t0 + (k + 1) * dtp
                for i, mv in active:
                    if settled[i]:
                        continue
                    x, y = mv.position(tk)
                    xy[i] = (x, y)
                    reset(ids[i], (x, y, zs[i]), ident, physicsClientId=cid)
                    if tk >= mv.end_time:
                        settled[i] = True
            step(physicsClientId=cid)
            if check and not touched:
                for c in contacts(bodyA=chair, linkIndexA=-1, physicsClientId=cid):
                    if c[8] <= tol:
                        touched = True
                        break
        self._target = (v, w)
        self._last_contact = touched
        self.step_count += 1

    # ------------------------------------------------------------------ lidar

    @property
    def scan_angles(self) -> np.ndarray:
        """Ray angles in the chair frame [rad], read-only, shape (n_rays,)."""
        return self._angles

    @property
    def scan_origin(self) -> np.ndarray:
        """Where ranges are measured from, chair frame ``[x, y]`` [m] relative to the pose point.

        The footprint centre, ``(profile.center_offset, 0)`` (0.25 m ahead of
        the drive axle by default). A hit at range ``r`` on ray angle ``a`` lies at
        ``pose_xy + R(theta) @ (scan_origin + r * [cos a, sin a])``.
        """
        return self._scan_origin

    def scan_origin_world(self) -> np.ndarray:
        """The scan origin in the world frame ``[x, y]`` [m]."""
        x, y, th = self.pose()
        ox = self._scan_origin[0]
        return np.array([x + ox * math.cos(th), y + ox * math.sin(th)])

    def _ray_dirs(self, th: float) -> tuple[np.ndarray, np.ndarray]:
        c, s = math.cos(th), math.sin(th)
        return c * self._cos - s * self._sin, s * self._cos + c * self._sin

    def _cast_bullet(self) -> tuple[np.ndarray, tuple]:
        """Noise-free ranges via ``p.rayTestBatch``, and pybullet's raw results."""
        x, y, th = self.pose()
        ox = x + self._scan_origin[0] * math.cos(th)
        oy = y + self._scan_origin[0] * math.sin(th)
        dx, dy = self._ray_dirs(th)
        n = dx.shape[0]
        z = np.full(n, self._lidar_height)
        st = self._ray_start
        R = self.scan_range
        fr = np.stack([ox + st * dx, oy + st * dy, z], axis=1).tolist()
        to = np.stack([ox + R * dx, oy + R * dy, z], axis=1).tolist()
        res = self._p.rayTestBatch(
            fr, to, numThreads=1, collisionFilterMask=GROUP_OBSTACLE, physicsClientId=self.client
        )
        frac = np.fromiter((h[2] if h[0] >= 0 else 1.0 for h in res), dtype=float, count=n)
        ranges = st + frac * (R - st)
        ranges[frac >= 1.0] = R
        return ranges, res

    def _cast_analytic(self) -> np.ndarray:
        """Noise-free ranges by exact ray-rectangle and ray-circle intersection."""
        x, y, th = self.pose()
        ox = x + self._scan_origin[0] * math.cos(th)
        oy = y + self._scan_origin[0] * math.sin(th)
        dx, dy = self._ray_dirs(th)
        st = self._ray_start
        R = self.scan_range
        best = np.full(dx.shape[0], R)
        b = self._ray_boxes
        if b.shape[0]:
            bc, bs = self._ray_bc[:, None], self._ray_bs[:, None]
            rx, ry = ox - b[:, 0], oy - b[:, 1]
            oxb = (self._ray_bc * rx + self._ray_bs * ry)[:, None]
            oyb = (self._ray_bs * -rx + self._ray_bc * ry)[:, None]
            dxb = bc * dx + bs * dy
            dyb = bc * dy - bs * dx
            hx, hy = b[:, 2:3], b[:, 3:4]
            with np.errstate(divide="ignore", invalid="ignore"):
                ix, iy = 1.0 / dxb, 1.0 / dyb
                t1, t2 = (-hx - oxb) * ix, (hx - oxb) * ix
                t3, t4 = (-hy - oyb) * iy, (hy - oyb) * iy
            # nan (0 * inf: origin exactly on a slab plane, ray parallel) counts as outside
            tin = np.fmax(np.fmin(t1, t2), np.fmin(t3, t4))
            tout = np.fmin(np.fmax(t1, t2), np.fmax(t3, t4))
            tin = np.maximum(tin, st)
            tb = np.where(tin <= tout, tin, np.inf).min(axis=0)
            np.minimum(best, tb, out=best)
        circ = self._ray_circles
        if self._ray_movers:
            mov = np.array([(*self._mover_xy[i], self._mover_r[i]) for i in self._ray_movers])
            circ = np.concatenate([circ, mov], axis=0)
        if circ.shape[0]:
            rx, ry = circ[:, 0] - ox, circ[:, 1] - oy
            proj = rx[:, None] * dx + ry[:, None] * dy
            disc = proj * proj - (rx * rx + ry * ry - circ[:, 2] ** 2)[:, None]
            with np.errstate(invalid="ignore"):
                sq = np.sqrt(disc)
            tin = np.maximum(proj - sq, st)
            tc = np.where((disc >= 0) & (tin <= proj + sq), tin, np.inf).min(axis=0)
            np.minimum(best, tc, out=best)
        return best

    def cast(self, backend: LidarBackend | None = None) -> np.ndarray:
        """Noise-free lidar ranges [m] now (no random draw, no state change)."""
        if (backend or self.lidar_backend) == "bullet":
            return self._cast_bullet()[0]
        return self._cast_analytic()

    def scan(self) -> np.ndarray:
        """A lidar scan: ranges [m] from :attr:`scan_origin`, read-only, shape (n_rays,).

        Misses read :attr:`scan_range`. The scan is kept for :meth:`free_ahead`.
        """
        ranges = self.cast()
        if self._noise > 0:
            hit = ranges < self.scan_range
            noise = self._rng.normal(0.0, self._noise, ranges.shape[0])
            ranges = np.where(hit, np.clip(ranges + noise, 0.0, self.scan_range), ranges)
        ranges.setflags(write=False)
        self._last_scan = ranges
        return ranges

    def free_ahead(self, v: float) -> float:
        """Free distance [m] from the chair's front (its back when ``v < 0``) along its axis.

        From the last :meth:`scan` (a noise-free cast if there was none): the
        nearest hit inside the chair's width corridor ahead (behind), less
        the front (rear) overhang; ``inf`` when no ray in the corridor hit.
        """
        ranges = self._last_scan
        if ranges is None:
            ranges = self.cast()
        prof = self.profile
        px = self._scan_origin[0] + ranges * self._cos
        py = ranges * self._sin
        hit = (ranges < self.scan_range) & (np.abs(py) <= 0.5 * prof.width)
        if v >= 0:
            sel = px[hit & (px > 0.0)]
            if sel.size == 0:
                return math.inf
            return max(0.0, float(sel.min()) - prof.front_overhang)
        sel = px[hit & (px < 0.0)]
        if sel.size == 0:
            return math.inf
        return max(0.0, -prof.rear_overhang - float(sel.max()))

    # -------------------------------------------------------------- clearance

    def clearance(self, max_distance: float = CLEARANCE_RANGE) -> float:
        """Surface-to-surface distance [m] from the chair's body to the nearest obstacle.

        Static and moving obstacles, via ``p.getClosestPoints`` on the
        chair's footprint box; ``max_distance`` when nothing is nearer; 0 when
        touching or pressed in. Moving obstacles whose centre is farther than
        ``max_distance`` plus their radius plus the chair's circumradius from
        the footprint centre are skipped without asking pybullet.
        """
        p, cid, chair = self._p, self.client, self.chair_id
        best = max_distance
        closest = p.getClosestPoints
        for b in self.static_ids:
            for c in closest(chair, b, max_distance, linkIndexA=-1, physicsClientId=cid):
                if c[8] < best:
                    best = c[8]
        if self.moving_ids:
            x, y, th = self.pose()
            co = self.profile.center_offset
            cx, cy = x + co * math.cos(th), y + co * math.sin(th)
            reach = max_distance + self.profile.circumradius
            for i, b in enumerate(self.moving_ids):
                mx, my = self._mover_xy[i]
                if math.hypot(mx - cx, my - cy) - self._mover_r[i] > reach:
                    continue
                for c in closest(chair, b, max_distance, linkIndexA=-1, physicsClientId=cid):
                    if c[8] < best:
                        best = c[8]
        out = max(0.0, float(best))
        # a lower bound of the clearance now, for apply()'s contact queries
        self._clearance_step = self.step_count
        self._clearance = out
        return out

    # -------------------------------------------------------------- obstacles

    def obstacles(self) -> Obstacles:
        """Obstacle geometry now, world frame: circles (static, then moving) and boxes."""
        if not self._movers:
            obs = getattr(self, "_static_obstacles", None)
            if obs is None:
                obs = Obstacles(circles=self._static_circles, boxes=self._static_boxes)
                self._static_obstacles = obs
            return obs
        if self._obstacles_step == self.step_count:
            return self._obstacles_cache
        if self._obstacles_step >= 0 and self._obstacles_xy == self._mover_xy:
            self._obstacles_step = self.step_count  # nothing moved since
            return self._obstacles_cache
        mov = np.array(
            [(x, y, r) for (x, y), r in zip(self._mover_xy, self._mover_r, strict=True)],
            dtype=float,
        ).reshape(-1, 3)
        circles = np.concatenate([self._static_circles, mov], axis=0)
        obs = Obstacles(circles=circles, boxes=self._static_boxes)
        self._obstacles_cache, self._obstacles_step = obs, self.step_count
        self._obstacles_xy = list(self._mover_xy)
        return obs


__all__ = [
    "CLEARANCE_RANGE",
    "gui_unavailable",
    "CONTACT_TOLERANCE",
    "LidarBackend",
    "World",
    "chair_urdf",
    "scan_angles_for",
]
