"""The pybullet world: chair model, driving, limits, contacts, clearance, lidar, movers."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pybullet as p
import pytest

from harness.chair import ChairProfile, urdf_path
from harness.errors import EpisodeError
from harness.scenario import scenario_from_text
from harness.types import Command, Obstacles
from harness.world import World, _Mover, chair_urdf, scan_angles_for


def room(
    start: str = "[2.0, 2.0, 0.0]",
    extra: str = "",
    rates: str = "",
    lidar: str = "",
    chair: str = "",
    bounds: str = "[0, 0, 6, 4]",
):
    """A closed rectangular room; ``extra`` is YAML under ``map:`` (walls, boxes, ...)."""
    lines = ["name: inline", "map:", f"  bounds: {bounds}"]
    lines += ["  " + line for line in textwrap.dedent(extra).splitlines() if line.strip()]
    lines += [f"start: {start}", "goal: [5.0, 2.0]"]
    lines += [b for b in (rates, lidar, chair) if b]
    return scenario_from_text("\n".join(lines) + "\n", file="inline.yaml", check=False)


def world(sc, seed: int = 0, **kw) -> World:
    return World(sc, rng=np.random.default_rng(seed), **kw)


def drive(w: World, cmd: Command, seconds: float) -> list[np.ndarray]:
    out = []
    for _ in range(int(round(seconds / w.dt))):
        w.apply(cmd)
        out.append(w.velocity())
    return out


# ---------------------------------------------------------------- model


def test_import_connects_to_nothing() -> None:
    code = "import harness.world, pybullet; assert not pybullet.isConnected(0); print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "ok" in out.stdout


def test_shipped_urdf_is_the_generated_default() -> None:
    assert urdf_path().read_text() == chair_urdf(ChairProfile())


@pytest.mark.parametrize("casters", ["sphere", "swivel"])
def test_urdf_loads_with_mass_wheels_casters_and_footprint(casters: str) -> None:
    sc = room(start="[3.0, 2.0, 0.0]", chair=f"chair: {{casters: {casters}}}")
    with world(sc) as w:
        assert w.mass == pytest.approx(120.0, abs=0.5)
        names = [
            p.getJointInfo(w.chair_id, j, physicsClientId=w.client)[1].decode()
            for j in range(p.getNumJoints(w.chair_id, physicsClientId=w.client))
        ]
        for j in w.wheel_joints:
            assert p.getJointInfo(w.chair_id, j, physicsClientId=w.client)[2] == p.JOINT_REVOLUTE
        if casters == "swivel":
            assert sum("caster_swivel" in n for n in names) == 2
            assert sum("caster_wheel_joint" in n for n in names) == 2
            assert len(w.wheel_joints) == 2 and len(w.caster_joints) == 4
            for j in w.caster_joints:
                assert p.getJointInfo(w.chair_id, j, physicsClientId=w.client)[2] == p.JOINT_REVOLUTE
        else:
            # fixed frictionless spheres: 2 drive-wheel joints are the only degrees of freedom
            assert len(names) == 4 and len(w.caster_joints) == 2
            for j in w.caster_joints:
                assert p.getJointInfo(w.chair_id, j, physicsClientId=w.client)[2] == p.JOINT_FIXED
                assert p.getDynamicsInfo(w.chair_id, j, physicsClientId=w.client)[1] == 0.0
        lo, hi = p.getAABB(w.chair_id, -1, physicsClientId=w.client)
        assert hi[0] - lo[0] == pytest.approx(1.0, abs=0.01)
        assert hi[1] - lo[1] == pytest.approx(0.65, abs=0.01)
        # drive axle 0.25 m ahead of the back edge; the pose is the axle midpoint
        assert w.pose() == pytest.approx([3.0, 2.0, 0.0], abs=1e-6)
        assert 3.0 - lo[0] == pytest.approx(0.25, abs=0.01)
        # centre of mass low and between the axles
        com = p.getBasePositionAndOrientation(w.chair_id, physicsClientId=w.client)[0]
        assert 3.0 < com[0] < 3.6 and com[2] < 0.5


def test_custom_chair_geometry_gets_its_own_urdf() -> None:
    sc = room(start="[3.0, 2.0, 0.0]", chair="chair: {length: 1.2, width: 0.7, mass: 100}")
    with world(sc) as w:
        lo, hi = p.getAABB(w.chair_id, -1, physicsClientId=w.client)
        assert hi[0] - lo[0] == pytest.approx(1.2, abs=0.01)
        assert hi[1] - lo[1] == pytest.approx(0.7, abs=0.01)
        assert w.mass == pytest.approx(100.0, abs=0.5)
        drive(w, Command(0.5, 0.0), 1.0)
        assert w.velocity()[0] == pytest.approx(0.5, rel=0.02)


def test_sphere_casters_drive_like_swivel_casters() -> None:
    """The default frictionless sphere casters keep the swivel chair's trajectory (to ~2 mm)."""
    seq = [
        (Command(1.0, 0.0), 1.5),
        (Command(0.0, 1.5), 1.0),
        (Command(-0.5, 0.0), 1.5),
        (Command(0.8, -1.2), 1.5),
        (Command(0.4, 0.8), 2.0),
        (Command(0.0, -1.0), 2.0),
        (Command(1.0, 1.5), 2.0),
        (Command(0.0, 0.0), 1.0),
    ]
    poses = {}
    for casters in ("sphere", "swivel"):
        sc = room(start="[10.0, 10.0, 0.0]", bounds="[0, 0, 20, 20]", chair=f"chair: {{casters: {casters}}}")
        with world(sc) as w:
            out = []
            for cmd, secs in seq:
                for _ in range(int(round(secs / w.dt))):
                    w.apply(cmd)
                    out.append(w.pose())
            poses[casters] = np.array(out)
    a, b = poses["sphere"], poses["swivel"]
    assert np.hypot(*(a[:, :2] - b[:, :2]).T).max() < 0.005
    assert np.abs(np.angle(np.exp(1j * (a[:, 2] - b[:, 2])))).max() < math.radians(0.5)


def test_close_and_context_manager() -> None:
    with world(room()) as w:
        cid = w.client
        assert p.isConnected(cid)
    assert w.closed and not p.isConnected(cid)
    w.close()  # idempotent


# -------------------------------------------------------------- driving


def test_straight_drive_distance_and_heading() -> None:
    sc = room(bounds="[0, 0, 10, 4]")
    with world(sc) as w:
        vel = drive(w, Command(0.5, 0.0), 3.0)
        x, y, th = w.pose()
        # 0.5 s ramp at a_max = 1 loses 0.125 m against 1.5 m
        assert x - 2.0 == pytest.approx(1.5, rel=0.10)
        assert x - 2.0 == pytest.approx(1.375, abs=0.02)
        assert abs(y - 2.0) < 0.01
        assert abs(th) < math.radians(2)
        assert w.t == pytest.approx(3.0)
        assert w.step_count == 30
        steady = np.array(vel[10:])
        assert np.all(np.abs(steady[:, 0] - 0.5) < 0.01)
        assert np.all(np.abs(steady[:, 1]) < 0.02)


def test_turn_on_the_spot() -> None:
    with world(room(start="[3.0, 2.0, 0.0]")) as w:
        vel = drive(w, Command(0.0, 1.0), 3.0)
        x, y, th = w.pose()
        assert math.hypot(x - 3.0, y - 2.0) < 0.03
        # 1/3 s ramp at alpha_max = 3 loses 1/6 rad against 3 rad
        turned = 3.0 - 1.0 / 6.0
        assert math.cos(th - turned) > math.cos(0.05)
        steady = np.array(vel[5:])
        assert np.all(np.abs(steady[:, 1] - 1.0) < 0.03)
        assert np.all(np.abs(steady[:, 0]) < 0.02)


@pytest.mark.parametrize(
    "cmd", [Command(0.8, 0.0), Command(-0.4, 0.0), Command(1.0, 1.5), Command(0.4, -0.8)]
)
def test_velocity_tracks_the_command(cmd: Command) -> None:
    sc = room(start="[10.0, 10.0, 0.0]", bounds="[0, 0, 20, 20]")
    with world(sc) as w:
        vel = np.array(drive(w, cmd, 2.0))[-5:]
        assert np.all(np.abs(vel[:, 0] - cmd.v) < 0.02 * max(abs(cmd.v), 0.5))
        assert np.all(np.abs(vel[:, 1] - cmd.omega) < 0.03 * max(abs(cmd.omega), 1.0))


def test_commands_are_clamped_to_the_limits() -> None:
    sc = room(start="[3.0, 10.0, 0.0]", bounds="[0, 0, 20, 20]")
    with world(sc) as w:
        vel = drive(w, Command(5.0, 0.0), 2.0)
        assert vel[-1][0] == pytest.approx(w.profile.v_max, rel=0.02)


def test_acceleration_limit() -> None:
    sc = room(start="[2.0, 10.0, 0.0]", bounds="[0, 0, 20, 20]", chair="chair: {a_max: 0.5}")
    with world(sc) as w:
        vel = [0.0, *[v[0] for v in drive(w, Command(1.0, 0.0), 2.5)]]
        dv = np.diff(vel)
        assert dv.max() <= 0.5 * w.dt * 1.05 + 1e-3
        assert vel[10] == pytest.approx(0.5, abs=0.02)  # still ramping at 1 s
        assert vel[-1] == pytest.approx(1.0, abs=0.02)
        # braking is limited too
        vel = [vel[-1], *[v[0] for v in drive(w, Command(0.0, 0.0), 1.0)]]
        assert np.diff(vel).min() >= -0.5 * w.dt * 1.05 - 1e-3
        # turning ramps within alpha_max
        om = [0.0, *[v[1] for v in drive(w, Command(0.0, 1.5), 1.0)]]
        assert np.diff(om).max() <= w.profile.alpha_max * w.dt * 1.05 + 2e-3


def test_non_finite_command_raises() -> None:
    with world(room()) as w, pytest.raises(EpisodeError):
        w.apply(Command(float("nan"), 0.0))


@pytest.mark.parametrize("physics", [60, 120])
def test_stable_at_low_physics_rates(physics: int) -> None:
    sc = room(
        start="[5.0, 5.0, 0.0]", bounds="[0, 0, 10, 10]", rates=f"rates: {{control: 10, physics: {physics}}}"
    )
    with world(sc) as w:
        zs, tilt = [], []
        for cmd, secs in [
            (Command(1.0, 0.0), 1.5),
            (Command(0.0, 1.5), 1.0),
            (Command(-0.5, 0.0), 1.5),
            (Command(0.8, -1.2), 1.5),
            (Command(0.0, 0.0), 1.0),
        ]:
            for _ in range(int(secs / w.dt)):
                w.apply(cmd)
                pos, rpy = w.base_state()
                zs.append(pos[2])
                tilt.append(max(abs(rpy[0]), abs(rpy[1])))
        assert np.max(np.abs(np.array(zs) - w.profile.wheel_radius)) < 0.005
        assert max(tilt) < 0.02
        assert np.abs(w.velocity()).max() < 0.01  # at rest after stopping


# ------------------------------------------------------ contact, clearance

WALL = """\
walls:
  - {start: [4.0, 0.0], end: [4.0, 4.0], thickness: 0.1}
"""


def test_clearance_one_metre_from_a_wall() -> None:
    # wall face at x = 3.95; axle 1 m from it; the front is 0.75 m ahead of the axle
    with world(room(start="[2.95, 2.0, 0.0]", extra=WALL)) as w:
        assert w.clearance() == pytest.approx(1.0 - w.profile.front_overhang, abs=0.005)
    # facing away: the back is 0.25 m behind the axle
    with world(room(start="[2.95, 2.0, 3.14159265]", extra=WALL)) as w:
        assert w.clearance() == pytest.approx(1.0 - w.profile.rear_overhang, abs=0.005)


def test_clearance_is_capped_at_the_clearance_range() -> None:
    """Nothing within CLEARANCE_RANGE reads CLEARANCE_RANGE (3 m), not inf (docs/metrics.md)."""
    from harness.world import CLEARANCE_RANGE

    with world(room(start="[6.0, 5.0, 0.0]", bounds="[0, 0, 12, 10]")) as w:
        assert CLEARANCE_RANGE == 3.0 and w.clearance() == CLEARANCE_RANGE


def test_driving_into_a_wall_contact_and_clearance() -> None:
    with world(room(start="[2.2, 2.0, 0.0]", extra=WALL)) as w:
        clear, contact = [w.clearance()], []
        for _ in range(40):
            w.apply(Command(0.5, 0.0))
            clear.append(w.clearance())
            contact.append(w.last_contact)
        assert clear[0] == pytest.approx(3.95 - 2.2 - 0.75, abs=0.005)
        first = contact.index(True)
        assert not any(contact[:first])
        before = np.array(clear[: first + 1])
        assert np.all(np.diff(before) <= 1e-6)  # approaches monotonically
        assert before[-2] > 0.0 and min(clear) < 0.005
        assert all(contact[first:])  # pressed against the wall
        assert w.pose()[0] == pytest.approx(3.95 - 0.75, abs=0.02)  # the wall stops it


class _Counting:
    """The pybullet module, counting the calls of some functions (stands in for ``World._p``)."""

    def __init__(self, *names: str) -> None:
        self.counts = dict.fromkeys(names, 0)

    def __getattr__(self, name: str):
        f = getattr(p, name)
        if name not in self.counts:
            return f

        def counted(*a, **k):
            self.counts[name] += 1
            return f(*a, **k)

        return counted


@pytest.mark.parametrize("cmd", [Command(1.0, 0.0), Command(0.8, 0.6)])
def test_contact_queries_are_skipped_only_far_from_obstacles(cmd: Command) -> None:
    """With clearance() measured each step (as the episode does), apply() skips the
    per-substep contact queries while nothing can be reached within the step, and
    finds exactly the same contacts as a world that queries after every substep."""
    runs = {}
    for measure in (True, False):
        sc = room(start="[1.3, 2.0, 0.0]", extra=WALL, bounds="[0, 0, 10, 4]")
        with world(sc) as w:
            w._p = counting = _Counting("getContactPoints")
            flags, queries, clear, reach = [], [], [], []
            for _ in range(40):
                if measure:
                    clear.append(w.clearance())
                    reach.append(w._contact_reach(cmd.v, cmd.omega))
                n0 = counting.counts["getContactPoints"]
                w.apply(cmd)
                queries.append(counting.counts["getContactPoints"] - n0)
                flags.append(w.last_contact)
            runs[measure] = (flags, queries, clear, reach, w.pose())
    flags, queries, clear, reach, pose = runs[True]
    assert flags == runs[False][0] and any(flags)
    assert np.array_equal(pose, runs[False][4])
    assert reach[0] == pytest.approx(0.05 + 1.5 * 0.1 * (cmd.v + cmd.omega * 0.83), abs=0.01)
    for q, c, r in zip(queries, clear, reach, strict=True):
        assert q == 0 if c > r else q > 0
    assert queries[0] == 0 and sum(q == 0 for q in queries) >= 5  # starts far away
    assert min(runs[False][1]) > 0  # without a clearance measurement it always looks


def test_standing_movers_are_left_alone() -> None:
    extra = """\
    moving:
      - {path: [[1.0, 3.5], [3.0, 3.5]], speed: 1.0, radius: 0.25, start_time: 1.0, mode: once}
    """
    sc = room(start="[2.0, 1.5, 0.0]", extra=extra)
    spec = sc.map.moving[0]
    with world(sc) as w:
        w._p = counting = _Counting("resetBasePositionAndOrientation")
        resets = []
        for k in range(50):
            n0 = counting.counts["resetBasePositionAndOrientation"]
            w.apply(Command(0.0, 0.0))
            resets.append(counting.counts["resetBasePositionAndOrientation"] - n0)
            t = (k + 1) * w.dt
            body = p.getBasePositionAndOrientation(w.moving_ids[0], physicsClientId=w.client)[0]
            assert body[:2] == pytest.approx(spec.position(t), abs=1e-9)
            assert w.obstacles().circles[0, :2] == pytest.approx(spec.position(t), abs=1e-9)
        assert resets[:10] == [0] * 10  # waits until t = 1 s
        assert resets[10:30] == [w.substeps] * 20  # walks 2 m at 1 m/s
        assert resets[30:] == [0] * 20  # then stands at the end
        assert w.obstacles().circles[0, :2] == pytest.approx((3.0, 3.5), abs=1e-12)


def test_clearance_nothing_near_returns_max() -> None:
    with world(room(start="[10.0, 10.0, 0.0]", bounds="[0, 0, 20, 20]")) as w:
        assert w.clearance() == 3.0
        # the front edge is 0.75 m ahead of the axle: 20 - 10.75 to the far wall
        assert w.clearance(max_distance=20.0) == pytest.approx(9.25, abs=0.005)


def test_free_ahead_front_and_back() -> None:
    with world(room(start="[2.95, 2.0, 0.0]", extra=WALL)) as w:
        w.scan()
        assert w.free_ahead(0.5) == pytest.approx(0.25, abs=0.01)
        # behind: the bounds wall's face at x = 0; the back edge at 2.70
        assert w.free_ahead(-0.3) == pytest.approx(2.70, abs=0.01)
    with world(room(start="[2.0, 2.0, 0.0]", bounds="[0, 0, 40, 4]")) as w:
        w.scan()
        assert w.free_ahead(0.5) == math.inf  # nothing within the 8 m range ahead


# ------------------------------------------------------------------ lidar


def _box_distances(origin: np.ndarray, dirs: np.ndarray, lo, hi) -> np.ndarray:
    """Distance from a point inside an axis-aligned rectangle to its boundary along dirs."""
    out = []
    for dx, dy in dirs:
        ts = []
        if dx > 1e-12:
            ts.append((hi[0] - origin[0]) / dx)
        if dx < -1e-12:
            ts.append((lo[0] - origin[0]) / dx)
        if dy > 1e-12:
            ts.append((hi[1] - origin[1]) / dy)
        if dy < -1e-12:
            ts.append((lo[1] - origin[1]) / dy)
        out.append(min(ts))
    return np.array(out)


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.5])
@pytest.mark.parametrize("backend", ["analytic", "bullet"])
def test_lidar_in_a_box_room(theta: float, backend: str) -> None:
    sc = room(start=f"[2.0, 1.8, {theta}]")
    with world(sc, lidar_backend=backend) as w:
        ranges = w.scan()
        assert ranges.shape == (180,) and not ranges.flags.writeable
        assert w.scan_angles.shape == (180,)
        origin = w.scan_origin_world()
        assert origin == pytest.approx([2.0 + 0.25 * math.cos(theta), 1.8 + 0.25 * math.sin(theta)])
        ang = theta + w.scan_angles
        expected = _box_distances(origin, np.stack([np.cos(ang), np.sin(ang)], 1), (0, 0), (6, 4))
        expected = np.minimum(expected, w.scan_range)
        assert np.max(np.abs(ranges - expected)) < 0.02
        # no ray sees the chair: every ray hits a wall body, never the chair
        _, res = w._cast_bullet()
        ids = {h[0] for h in res}
        assert w.chair_id not in ids and ids <= set(w.static_ids)


def test_lidar_misses_read_the_range_and_low_obstacles_are_invisible() -> None:
    extra = """\
    boxes:
      - {center: [4.0, 2.0], size: [0.4, 0.4], height: 0.2}
    """
    sc = room(bounds="[0, 0, 30, 4]", extra=extra, lidar="lidar: {rays: 90, range: 5.0, height: 0.3}")
    with world(sc) as w:
        r = w.scan()
        ahead = np.argmin(np.abs(w.scan_angles))
        assert w.scan_angles[ahead] == 0.0
        assert r[ahead] == 5.0  # the low box is below the scan plane; the far wall out of range
        assert r.max() == 5.0


def test_lidar_backends_agree_in_clutter() -> None:
    extra = """\
    boxes:
      - {center: [4.0, 1.0], size: [0.6, 0.4], yaw: 0.5}
      - {center: [1.0, 3.2], size: [0.8, 0.3], yaw: -1.1}
      - {center: [4.5, 3.0], size: [0.5, 0.5]}
    cylinders:
      - {center: [2.2, 0.6], radius: 0.25}
      - {center: [5.2, 2.0], radius: 0.3}
      - {center: [0.7, 1.0], radius: 0.2}
    moving:
      - {path: [[3.0, 3.3], [5.0, 3.3]], speed: 0.5}
    """
    for theta in (0.0, 1.0, 2.2):
        with world(room(start=f"[2.5, 2.0, {theta}]", extra=extra)) as w:
            w.apply(Command(0.0, 0.0))
            a, b = w.cast("analytic"), w.cast("bullet")
            assert np.max(np.abs(a - b)) < 0.005
            assert np.median(np.abs(a - b)) < 1e-4


def test_lidar_fov_and_angles() -> None:
    full = scan_angles_for(180, 2 * math.pi)
    assert full[0] == pytest.approx(-math.pi) and full[90] == pytest.approx(0.0)
    assert np.allclose(np.diff(full), 2 * math.pi / 180)
    half = scan_angles_for(91, math.pi)
    assert half[0] == pytest.approx(-math.pi / 2) and half[-1] == pytest.approx(math.pi / 2)
    assert scan_angles_for(1, 1.0) == pytest.approx([0.0])


def test_lidar_noise_is_seeded() -> None:
    sc = room(lidar="lidar: {noise: 0.02}")
    with world(sc, seed=1) as a, world(sc, seed=1) as b, world(sc, seed=2) as c:
        sa, sb, sc_ = a.scan(), b.scan(), c.scan()
        clean = a.cast()
        assert np.array_equal(sa, sb)
        assert not np.array_equal(sa, sc_)
        err = sa - clean
        assert 0.01 < err.std() < 0.03
        assert not np.array_equal(a.scan(), sa)  # fresh noise each scan


# ----------------------------------------------------------- moving obstacles

MOVER = """\
moving:
  - {path: [[1.0, 3.5], [5.0, 3.5]], speed: 1.0, radius: 0.25}
"""


def test_moving_obstacle_follows_its_path() -> None:
    sc = room(start="[2.0, 1.0, 0.0]", extra=MOVER)
    spec = sc.map.moving[0]
    with world(sc) as w:
        obs = w.obstacles()
        assert isinstance(obs, Obstacles)
        assert obs.circles.shape == (1, 3) and obs.boxes.shape == (4, 5)
        assert obs.circles[0] == pytest.approx([1.0, 3.5, 0.25])
        for _ in range(20):
            w.apply(Command(0.0, 0.0))
        assert w.t == pytest.approx(2.0)
        expect = spec.position(2.0)
        assert w.obstacles().circles[0, :2] == pytest.approx(expect, abs=1e-9)
        body = p.getBasePositionAndOrientation(w.moving_ids[0], physicsClientId=w.client)[0]
        assert body[:2] == pytest.approx(expect, abs=1e-9)
        # pingpong: back at 1 m/s after reaching the end at t = 4 s
        for _ in range(30):
            w.apply(Command(0.0, 0.0))
        assert w.obstacles().circles[0, :2] == pytest.approx((4.0, 3.5), abs=1e-6)
        # the lidar sees it where it is
        ox, oy = w.scan_origin_world()
        r = w.scan()
        ang = np.arctan2(3.5 - oy, 4.0 - ox)
        i = int(np.argmin(np.abs(np.angle(np.exp(1j * (w.scan_angles - ang))))))
        assert r[i] == pytest.approx(math.hypot(4.0 - ox, 3.5 - oy) - 0.25, abs=0.05)


def test_moving_obstacle_hits_the_chair() -> None:
    extra = """\
    moving:
      - {path: [[2.25, 3.6], [2.25, 0.5]], speed: 0.8, radius: 0.25, mode: once}
    """
    with world(room(start="[2.0, 2.0, 0.0]", extra=extra)) as w:
        clear, contact = [], []
        for _ in range(40):
            w.apply(Command(0.0, 0.0))
            clear.append(w.clearance())
            contact.append(w.last_contact)
        assert clear[0] == pytest.approx((3.6 - 0.08) - 0.25 - (2.0 + 0.325), abs=0.005)
        assert any(contact) and min(clear) == 0.0


def test_fast_mover_matches_the_model() -> None:
    for mode in ("once", "loop", "pingpong"):
        extra = f"""\
        moving:
          - {{path: [[0.5, 0.5], [3.0, 0.5], [3.0, 3.0], [1.0, 2.0]], speed: 0.7, start_time: 1.5,
              mode: {mode}}}
        """
        spec = room(extra=extra).map.moving[0]
        fast = _Mover(spec)
        for t in np.linspace(0.0, 40.0, 401):
            assert fast.position(t) == pytest.approx(spec.position(t), abs=1e-12)


# ------------------------------------------------------------ determinism


def test_two_worlds_are_bit_identical() -> None:
    extra = """\
    cylinders:
      - {center: [3.5, 2.6], radius: 0.3}
    moving:
      - {path: [[5.0, 0.5], [5.0, 3.5]], speed: 0.6}
    """
    sc = room(start="[1.5, 1.5, 0.3]", extra=extra, lidar="lidar: {noise: 0.01}")
    rng = np.random.default_rng(7)
    cmds = [Command(float(v), float(w)) for v, w in rng.uniform([-0.3, -1.5], [1.0, 1.5], (40, 2))]
    a, b = world(sc, seed=3), world(sc, seed=3)
    try:
        for cmd in cmds:  # interleaved: the worlds must not share any state
            a.apply(cmd)
            b.apply(cmd)
            assert np.array_equal(a.pose(), b.pose())
            assert np.array_equal(a.velocity(), b.velocity())
            assert np.array_equal(a.scan(), b.scan())
            assert a.clearance() == b.clearance()
            assert a.last_contact == b.last_contact
    finally:
        a.close()
        b.close()
