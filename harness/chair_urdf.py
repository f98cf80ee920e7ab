"""The chair's URDF, generated from a :class:`harness.chair.ChairProfile`.

``harness/assets/wheelchair.urdf`` is :func:`chair_urdf` of the default
profile (a test keeps them equal); a scenario whose ``chair:`` block changes
the geometry or mass gets its own generated file (:func:`write_urdf`).
"""

from __future__ import annotations

import os
import tempfile

from harness.chair import ChairProfile, urdf_path


def chair_urdf(profile: ChairProfile) -> str:
    """URDF text of the chair for ``profile``'s geometry and mass.

    ``harness/assets/wheelchair.urdf`` is this function's output for the
    default :class:`ChairProfile` (a test keeps them equal).
    """
    L, W, ro = profile.length, profile.width, profile.rear_overhang
    r, track = profile.wheel_radius, profile.track
    k = profile.mass / 120.0  # part masses scale with the total
    m_body, m_wheel, m_fork, m_cw = 112.0 * k, 3.0 * k, 0.4 * k, 0.6 * k
    body_z = 0.5 * (0.05 + 1.0) - r  # footprint prism, 0.05-1.0 m above the floor
    caster_x = (L - ro) - 0.15
    caster_y = max(0.5 * W - 0.125, 0.05)
    rc, trail = 0.075, 0.05
    com_x, com_z = 0.25 * caster_x, 0.40 - r
    # the body's inertia: a block of about 0.8 L x 0.92 W x 0.8 m
    a, b, c = 0.8 * L, 0.92 * W, 0.8
    ixx = m_body * (b * b + c * c) / 12
    iyy = m_body * (a * a + c * c) / 12
    izz = m_body * (a * a + b * b) / 12
    wi_a = 0.5 * m_wheel * r * r
    wi_r = m_wheel * (3 * r * r + 0.05**2) / 12
    ci_a = 0.5 * m_cw * rc * rc
    ci_r = m_cw * (3 * rc * rc + 0.04**2) / 12
    fi = m_fork * 0.00125

    def g(x: float) -> str:
        return f"{x:.6g}"

    half_pi = "1.5707963267948966"

    def wheel_link(
        name: str, mass: float, i_r: float, i_a: float, visual: str, rpy: str, collision_r: float
    ) -> str:
        """A wheel-like link at its joint: inertia ``i_r, i_a, i_r``, collides as a sphere."""
        return f"""
  <link name="{name}">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{g(mass)}"/>
      <inertia ixx="{g(i_r)}" ixy="0" ixz="0" iyy="{g(i_a)}" iyz="0" izz="{g(i_r)}"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="{rpy}"/>
      <geometry>{visual}</geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="{g(collision_r)}"/></geometry>
    </collision>
  </link>"""

    def drive_wheel(side: str, sign: float) -> str:
        cyl = f'<cylinder radius="{g(r)}" length="0.05"/>'
        return wheel_link(f"{side}_wheel", m_wheel, wi_r, wi_a, cyl, f"{half_pi} 0 0", r) + f"""
  <joint name="{side}_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="{side}_wheel"/>
    <origin xyz="0 {g(sign * 0.5 * track)} 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
"""

    def caster(side: str, sign: float) -> str:
        fork = f"""
  <link name="{side}_caster_fork">
    <inertial>
      <origin xyz="{g(-0.5 * trail)} 0 -0.05" rpy="0 0 0"/>
      <mass value="{g(m_fork)}"/>
      <inertia ixx="{g(fi)}" ixy="0" ixz="0" iyy="{g(fi)}" iyz="0" izz="{g(fi)}"/>
    </inertial>
    <visual>
      <origin xyz="{g(-0.5 * trail)} 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.06 0.05 0.1"/></geometry>
      <material name="frame"/>
    </visual>
  </link>
  <joint name="{side}_caster_swivel" type="continuous">
    <parent link="base_link"/>
    <child link="{side}_caster_fork"/>
    <origin xyz="{g(caster_x)} {g(sign * caster_y)} 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>"""
        cyl = f'<cylinder radius="{g(rc)}" length="0.04"/>'
        return fork + wheel_link(f"{side}_caster_wheel", m_cw, ci_r, ci_a, cyl, f"{half_pi} 0 0", rc) + f"""
  <joint name="{side}_caster_wheel_joint" type="continuous">
    <parent link="{side}_caster_fork"/>
    <child link="{side}_caster_wheel"/>
    <origin xyz="{g(-trail)} 0 {g(rc - r)}" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
"""

    def sphere_caster(side: str, sign: float) -> str:
        # fork and wheel in one rigid sphere where a trailing wheel touches the floor
        # when driving forward; World makes its contact frictionless
        m = m_fork + m_cw
        i = 0.4 * m * rc * rc
        sphere = f'<sphere radius="{g(rc)}"/>'
        return wheel_link(f"{side}_caster", m, i, i, sphere, "0 0 0", rc) + f"""
  <joint name="{side}_caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="{side}_caster"/>
    <origin xyz="{g(caster_x - trail)} {g(sign * caster_y)} {g(rc - r)}" rpy="0 0 0"/>
  </joint>
"""

    if profile.casters == "swivel":
        casters = caster("left", 1.0) + caster("right", -1.0)
        casters_doc = _SWIVEL_DOC
    else:
        casters = sphere_caster("left", 1.0) + sphere_caster("right", -1.0)
        casters_doc = _SPHERE_DOC
    header = _URDF_HEADER.format(
        casters_doc=casters_doc.format(
            caster_x=g(caster_x), caster_y=g(caster_y), contact_x=g(caster_x - trail)
        ),
        L=g(L),
        W=g(W),
        ro=g(ro),
        r=g(r),
        track=g(track),
        mass=g(profile.mass),
        m_body=g(m_body),
        com_x=g(com_x),
        com_zf=g(com_z + r),
        caster_x=g(caster_x),
        caster_y=g(caster_y),
        front=g(L - ro),
        half_w=g(0.5 * W),
    )
    body = f"""<robot name="wheelchair">
  <material name="frame"><color rgba="0.25 0.25 0.3 1"/></material>
  <material name="seat"><color rgba="0.15 0.35 0.65 1"/></material>
  <material name="tyre"><color rgba="0.08 0.08 0.08 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="{g(com_x)} 0 {g(com_z)}" rpy="0 0 0"/>
      <mass value="{g(m_body)}"/>
      <inertia ixx="{g(ixx)}" ixy="0" ixz="0" iyy="{g(iyy)}" iyz="0" izz="{g(izz)}"/>
    </inertial>
    <visual>
      <origin xyz="{g(0.5 * L - ro)} 0 {g(0.2 - r)}" rpy="0 0 0"/>
      <geometry><box size="{g(0.95 * L)} {g(0.65 * W)} 0.2"/></geometry>
      <material name="frame"/>
    </visual>
    <visual>
      <origin xyz="{g(0.2 * L)} 0 {g(0.5 - r)}" rpy="0 0 0"/>
      <geometry><box size="{g(0.5 * L)} {g(0.77 * W)} 0.1"/></geometry>
      <material name="seat"/>
    </visual>
    <visual>
      <origin xyz="{g(-0.07 * L)} 0 {g(0.8 - r)}" rpy="0 0 0"/>
      <geometry><box size="0.06 {g(0.77 * W)} 0.5"/></geometry>
      <material name="seat"/>
    </visual>
    <visual>
      <origin xyz="{g(L - ro - 0.07)} 0 {g(0.09 - r)}" rpy="0 0 0"/>
      <geometry><box size="0.12 {g(0.6 * W)} 0.03"/></geometry>
      <material name="frame"/>
    </visual>
    <collision>
      <origin xyz="{g(0.5 * L - ro)} 0 {g(body_z)}" rpy="0 0 0"/>
      <geometry><box size="{g(L)} {g(W)} 0.95"/></geometry>
    </collision>
  </link>
{drive_wheel("left", 1.0)}{drive_wheel("right", -1.0)}{casters}</robot>
"""
    return header + body


_URDF_HEADER = """<?xml version="1.0"?>
<!--
  Rear-wheel-drive powered wheelchair with occupant, for harness.world.
  GENERATED by harness.chair_urdf.chair_urdf(ChairProfile()); edit that, not this.

  Geometry (harness.chair.ChairProfile): footprint {L} m x {W} m, drive axle
  {ro} m ahead of the back edge, drive wheels r = {r} m on a {track} m track,
  {mass} kg in all.

  Frames
    base_link origin: the drive-axle midpoint at axle height ({r} m above the
    floor); x forward, y left, z up. World.pose() reports this point projected
    on the floor and the heading of the x axis. pybullet's
    getBasePositionAndOrientation returns the base's centre of mass; World
    converts back with the inertial offset.

  Links
    base_link   chassis, seat, batteries and occupant, {m_body} kg. Its collision
                shape is ONE box over the whole footprint (x -{ro}..{front},
                y +-{half_w}) from 0.05 m to 1.0 m above the floor: a prism, so
                surface distances to the (extruded) obstacles are the planar
                footprint distances. It never touches the floor, and every
                wheel lies inside it: contacts and clearance use this link only.
                Centre of mass {com_x} m ahead of the drive axle (75% of the
                weight on the drive wheels) and {com_zf} m above the floor;
                inertia of a block of about 0.8 L x 0.92 W x 0.8 m.
    *_wheel     drive wheels on continuous joints about +y (a positive speed
                drives forward). Visual: a 0.05 m wide cylinder; collision: a
                SPHERE of the wheel radius. A cylinder's contact with the floor
                hops between rim points and made the chair wobble, drift
                (~1 deg/s) and track speed only to +-5%; a sphere gives one
                clean rolling contact and tracking to 0.1%. World filters the
                wheels to collide with the floor only, so the sphere's width
                never touches an obstacle.
{casters_doc}
  Load with flags=URDF_USE_INERTIA_FROM_FILE (pybullet otherwise recomputes
  the inertia from the collision shapes).
-->
"""


_SPHERE_DOC = """\
    *_caster    the front casters (ChairProfile.casters = "sphere", the
                default): fork and wheel as one r = 0.075 m sphere on a fixed
                joint, where a trailing caster wheel touches the floor when
                driving forward (x = {contact_x} m, y = +-{caster_y} m; the
                swivel axis is at x = {caster_x} m). World makes their floor
                contact frictionless, so they carry the chair's front without
                steering it, as free swivel casters do. The chair drives the
                same as with "swivel" casters (within ~2 mm over a 15 s drive,
                bench/sim_throughput.py) at ~40% of the physics cost: 8 degrees
                of freedom instead of 12, and no caster-fork dynamics.
"""

_SWIVEL_DOC = """\
    *_caster_*  swivel casters (ChairProfile.casters = "swivel"): a continuous
                swivel about z at x = {caster_x} m, y = +-{caster_y} m, and a
                wheel trailing it by 0.05 m, r = 0.075 m (sphere collision,
                floor only), on a continuous joint about y. They swing round
                when the chair reverses and line up tangentially when it turns
                on the spot. Stable at 240, 120, 60 and 30 Hz; World adds a
                little Coulomb friction on the swivel (a velocity motor with a
                low force limit) against shimmy.
"""


def write_urdf(profile: ChairProfile) -> tuple[str, bool]:
    """A URDF path for ``profile``: the shipped file, or a temporary generated one."""
    geometry = ("length", "width", "rear_overhang", "wheel_radius", "track", "mass", "casters")
    default = ChairProfile()
    if all(getattr(profile, k) == getattr(default, k) for k in geometry):
        return str(urdf_path()), False
    fd, path = tempfile.mkstemp(prefix="wheelchair_", suffix=".urdf")
    with os.fdopen(fd, "w") as fh:
        fh.write(chair_urdf(profile))
    return path, True
