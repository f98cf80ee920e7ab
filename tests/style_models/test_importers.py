"""Importing CSV files and ROS 1 / ROS 2 bags: round trips and every malformed input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sm_data

from harness.errors import DataError
from style_models.demos import Demonstrations
from style_models.importers import DemoDataError, _is_paper_plan, import_files, write_csv

FIELDS = ("t", "pose", "plan", "joystick", "command", "velocity")


def _same_frames(a, b, fields=FIELDS, atol=1e-9) -> None:
    for f in fields:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=atol, err_msg=f)


def test_csv_round_trip_gives_the_same_frames(tmp_path) -> None:
    ep = sm_data.episode(60, seed=2)
    write_csv(ep, tmp_path / "ep.csv")
    d = import_files([tmp_path / "ep.csv"], label="p01", goal=ep.goal)
    back = d.episode(0)
    _same_frames(ep, back, FIELDS + ("preview",), atol=1e-12)
    assert back.label == "p01" and back.scene == "ep" and back.end_reason == "recorded"


def test_csv_clearance_columns_round_trip_and_a_negative_one_is_refused(tmp_path) -> None:
    ep = sm_data.episode(40, seed=3)
    c = np.random.default_rng(0).uniform(0.0, 3.0, (len(ep), 2))
    c[0] = c[1]  # frame 0 holds what was seen at the start pose, as frame 1 does
    ep.clearance = c
    write_csv(ep, tmp_path / "ep.csv")
    back = import_files([tmp_path / "ep.csv"], label="p", goal=ep.goal).episode(0)
    np.testing.assert_allclose(back.clearance, c, atol=1e-12)
    _same_frames(ep, back, FIELDS, atol=1e-12)
    # without the columns the dataset has no clearance field
    ep.clearance = None
    write_csv(ep, tmp_path / "bare.csv")
    assert import_files([tmp_path / "bare.csv"], label="p").episode(0).clearance is None
    text = (tmp_path / "ep.csv").read_text().splitlines()
    head = text[0].split(",")
    row = text[3].split(",")
    row[head.index("clear_near")] = "-0.5"
    (tmp_path / "neg.csv").write_text("\n".join([text[0], *text[1:3], ",".join(row), *text[4:]]) + "\n")
    with pytest.raises(DemoDataError, match=r"neg.csv: clear_near: row 4: clearance -0.5 is negative"):
        import_files([tmp_path / "neg.csv"], label="p")


def test_csv_at_another_rate_is_resampled_to_the_control_rate(tmp_path) -> None:
    ep = sm_data.episode(41, seed=1)
    write_csv(ep, tmp_path / "ep.csv")
    d = import_files([tmp_path / "ep.csv"], label="p", dt=0.2)
    back = d.episode(0)
    assert len(back) == 21
    np.testing.assert_allclose(back.t, 0.2 * np.arange(21))
    np.testing.assert_allclose(back.pose, ep.pose[::2], atol=1e-12)
    # frame k's command is the one held at t_{k-1}: row 2(k-1) of the CSV, i.e. frame 2k-1 of ep
    np.testing.assert_allclose(back.joystick[1:], ep.joystick[1::2][:20], atol=1e-12)


def test_csv_with_only_pose_and_twist_commands(tmp_path) -> None:
    p = tmp_path / "min.csv"
    rows = ["t,x,y,theta,v,omega,plan_0_x,plan_0_y,plan_1_x,plan_1_y"]
    for k in range(30):
        rows.append(f"{0.05 * k},{0.025 * k},0,0,0.5,0.3,{0.025 * k},0,{0.025 * k + 1},0")
    p.write_text("\n".join(rows) + "\n")
    back = import_files([p], label="p").episode(0)
    assert len(back) == 15  # 1.45 s at 10 Hz
    np.testing.assert_allclose(back.joystick[1:], [[0.5, 0.2]] * 14)
    np.testing.assert_allclose(np.diff(back.plan[5], axis=0), [[0.02, 0.0]] * 9, atol=1e-12)
    np.testing.assert_allclose(back.velocity[2:-2, 0], 0.5, atol=1e-9)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", r"the file is empty"),
        ("t,x,y\n0,0,0\n1,1,1\n", r"missing column\(s\) theta"),
        ("time,x,y,theta\n0,0,0,0\n1,1,1,0\n", r"missing column\(s\) t; .*did you mean"),
        (
            "t,x,y,theta\n0,0,0,0\n0.2,1,1,0\n0.1,2,2,0\n",
            r"t: time does not increase at row 4 \(0.2 then 0.1\)",
        ),
        ("t,x,y,theta\n0,0,0,0\n0,1,1,0\n", r"time does not increase at row 3"),
        ("t,x,y,theta\n0,0,0,0\n0.1,abc,1,0\n", r"x: row 3: 'abc' is not a number"),
        ("t,x,y,theta\n0,0,0,0\n0.1,1,0\n", r"row 3 has 3 fields, the header 4"),
        ("t,x,y,theta,jx\n0,0,0,0,0\n0.1,1,1,0,0\n", r"jy: column 'jx' needs 'jy' too"),
        ("t,x,y,theta,speed\n0,0,0,0,0\n0.1,1,1,0,0\n", r"unknown column\(s\) speed"),
        ("t,x,y,theta,jx,jy\n0,0,0,0,0,0\n0.1,1,1,0,2,0\n", r"deflection \[2.0, 0.0\] outside \[-1, 1\]"),
        ("t,x,y,theta\n0,0,0,0\n", r"1 data row\(s\)"),
        ("t,x,y,theta\n0,0,0,0\n0.1,1,1,0\n", r"plan: no plan was recorded and no scenario"),
        ("t,x,y,theta\n0,0,0,0\n0.05,1,1,0\n", r"shorter than one control period"),
    ],
)
def test_malformed_csv_fails_with_its_message_and_writes_nothing(tmp_path, text, match) -> None:
    from harness.cli import main

    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DataError, match=match) as e:
        import_files([p], label="p")
    assert str(p) in str(e.value)
    out = tmp_path / "out"
    assert main(["demos", "import", str(p), "--label", "p", "--out", str(out)]) == 2
    assert not out.exists()


def test_a_bad_file_among_good_ones_writes_nothing(tmp_path, capsys) -> None:
    from harness.cli import main

    good = tmp_path / "good.csv"
    write_csv(sm_data.episode(30), good)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y\n0,0,0\n")
    out = tmp_path / "out"
    assert main(["demos", "import", str(good), str(bad), "--label", "p", "--out", str(out)]) == 2
    assert "missing column(s) theta" in capsys.readouterr().err
    assert not out.exists()
    assert main(["demos", "import", str(good), "--label", "p", "--out", str(out)]) == 0
    assert len(Demonstrations.load(out)) == 1


# --------------------------------------------------------------------------- bags


def _stamp(T, t: float, ros1: bool):
    sec = int(math.floor(t))
    ns = int(round((t - sec) * 1e9))
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns)
    if ros1:
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="map")
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="map")


def _pose(T, x, y, th):
    P = T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)
    Q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2))
    return T["geometry_msgs/msg/Pose"](position=P, orientation=Q)


def write_bag(
    path: Path, ep, *, ros1: bool, t0: float = 1000.0, topics=("/odom", "/plan", "/joy"), empty: bool = False,
    scans=None,
) -> None:
    """Write an episode as a bag: odometry, the plan seen at each step, and the stick (Joy).

    ``scans``: per frame, the ranges of a ``LaserScan`` on ``/scan`` (a full turn from -pi).
    """
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=9)
        ser = ts.serialize_cdr
    F = len(ep)
    nxt = np.minimum(np.arange(F) + 1, F - 1)
    V3 = T["geometry_msgs/msg/Vector3"]
    with writer:
        c_odom = writer.add_connection(topics[0], "nav_msgs/msg/Odometry", typestore=ts)
        c_plan = writer.add_connection(topics[1], "nav_msgs/msg/Path", typestore=ts)
        c_joy = writer.add_connection(topics[2], "sensor_msgs/msg/Joy", typestore=ts)
        if scans is not None:
            c_scan = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        if empty:
            return
        for k in range(F):
            t = t0 + float(ep.t[k])
            ns = int(round(t * 1e9))
            h = _stamp(T, t, ros1)
            odom = T["nav_msgs/msg/Odometry"](
                header=h,
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=_pose(T, *ep.pose[k]), covariance=np.zeros(36)
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](
                        linear=V3(x=float(ep.velocity[k, 0]), y=0.0, z=0.0),
                        angular=V3(x=0.0, y=0.0, z=float(ep.velocity[k, 1])),
                    ),
                    covariance=np.zeros(36),
                ),
            )
            writer.write(c_odom, ns, ser(odom, "nav_msgs/msg/Odometry"))
            plan = ep.plan[nxt[k]]
            path = T["nav_msgs/msg/Path"](
                header=h,
                poses=[
                    T["geometry_msgs/msg/PoseStamped"](header=h, pose=_pose(T, px, py, 0.0))
                    for px, py in plan
                ],
            )
            writer.write(c_plan, ns, ser(path, "nav_msgs/msg/Path"))
            j = ep.joystick[nxt[k]] if k < F - 1 else np.zeros(2)
            joy = T["sensor_msgs/msg/Joy"](
                header=h, axes=np.array([j[1], j[0]], dtype=np.float32), buttons=np.zeros(2, dtype=np.int32)
            )
            writer.write(c_joy, ns, ser(joy, "sensor_msgs/msg/Joy"))
            if scans is not None:
                r = np.asarray(scans[k], dtype=np.float32)
                inc = 2 * math.pi / len(r)
                scan = T["sensor_msgs/msg/LaserScan"](
                    header=h, angle_min=-math.pi, angle_max=math.pi - inc, angle_increment=inc,
                    time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=8.0, ranges=r,
                    intensities=np.zeros(0, dtype=np.float32),
                )
                writer.write(c_scan, ns, ser(scan, "sensor_msgs/msg/LaserScan"))


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_bag_round_trip_gives_the_same_frames(tmp_path, ros1: bool) -> None:
    ep = sm_data.episode(50, seed=3)
    bag = tmp_path / ("rec.bag" if ros1 else "rec")
    write_bag(bag, ep, ros1=ros1)
    d = import_files([bag], label="p02", plan_topic="/plan", cmd_topic="/joy", goal=ep.goal)
    back = d.episode(0)
    _same_frames(ep, back, ("t", "pose", "plan", "velocity"), atol=1e-9)
    _same_frames(ep, back, ("joystick", "command"), atol=1e-6)  # Joy axes are float32


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_a_bags_laserscan_becomes_the_clearance_seen_with_the_plan(tmp_path, ros1: bool) -> None:
    from harness.chair import ChairProfile
    from style_models.base import scan_clearance

    ep = sm_data.episode(30, seed=4)
    n = 90
    angles = -math.pi + 2 * math.pi / n * np.arange(n)
    scans = []
    for k in range(len(ep)):
        r = np.full(n, np.inf)  # no return: nothing hit
        r[n // 2] = 1.5 + 0.05 * k  # straight ahead (angle 0)
        r[3 * n // 4] = 0.6 + 0.01 * k  # to the left (about +pi/2)
        r[3], r[5] = np.nan, 0.01  # not finite, below range_min: nothing hit
        scans.append(r)
    bag = tmp_path / ("rec.bag" if ros1 else "rec")
    write_bag(bag, ep, ros1=ros1, scans=scans)
    d = import_files([bag], label="p", plan_topic="/plan", cmd_topic="/joy", scan_topic="/scan",
                     scan_origin=(0.2, 0.0), goal=ep.goal)
    back = d.episode(0)
    prof = ChairProfile()
    seen = []
    for r in scans:
        r = r.astype(np.float32).astype(float)
        hit = np.isfinite(r) & (r >= 0.05)
        seen.append(scan_clearance(r[hit], angles[hit], (0.2, 0.0), prof))
    # frame k holds the scan of t_{k-1}, as its plan; frame 0 the first
    np.testing.assert_allclose(back.clearance, np.stack([seen[0], *seen[:-1]]), atol=1e-6)
    assert back.clearance[5, 0] == pytest.approx(0.2 + 1.5 + 0.05 * 4 - prof.front_overhang, abs=1e-5)
    a = angles[3 * n // 4]
    left = math.hypot(0.2 + 0.64 * math.cos(a), 0.64 * math.sin(a))
    assert back.clearance[5, 1] == pytest.approx(left - 0.5 * prof.width, abs=1e-5)
    with pytest.raises(DemoDataError, match="scan_topic: topic '/joy' has type sensor_msgs/msg/Joy"):
        import_files([bag], label="p", plan_topic="/plan", scan_topic="/joy")


def test_bag_without_plan_needs_a_scenario(tmp_path) -> None:
    ep = sm_data.episode(20)
    write_bag(tmp_path / "rec.bag", ep, ros1=True)
    with pytest.raises(DemoDataError, match="no plan was recorded"):
        import_files([tmp_path / "rec.bag"], label="p")


@pytest.mark.parametrize(
    "kw, match",
    [
        (
            {"pose_topic": "/odm"},
            r"pose_topic: no topic '/odm'; did you mean '/odom'\? topics in the bag: /joy",
        ),
        (
            {"plan_topic": "/joy"},
            r"plan_topic: topic '/joy' has type sensor_msgs/msg/Joy \(expected nav_msgs/msg/Path\)",
        ),
        (
            {"plan_topic": "/plan", "cmd_topic": "/joy", "joy_axes": (5, 0)},
            r"joy_axes: Joy message at t = .* has 2 axes",
        ),
    ],
)
def test_bag_topic_errors(tmp_path, kw, match) -> None:
    write_bag(tmp_path / "rec.bag", sm_data.episode(20), ros1=True)
    with pytest.raises(DemoDataError, match=match):
        import_files([tmp_path / "rec.bag"], label="p", **kw)


def test_empty_and_missing_bags(tmp_path) -> None:
    write_bag(tmp_path / "empty.bag", sm_data.episode(5), ros1=True, empty=True)
    with pytest.raises(DemoDataError, match=r"the bag holds no messages \(topics: /joy"):
        import_files([tmp_path / "empty.bag"], label="p")
    write_bag(tmp_path / "empty2", sm_data.episode(5), ros1=False, empty=True)
    with pytest.raises(DemoDataError, match="the bag holds no messages"):
        import_files([tmp_path / "empty2"], label="p")
    with pytest.raises(DemoDataError, match="no such bag"):
        import_files([tmp_path / "nothing.bag"], label="p")
    (tmp_path / "junk.bag").write_bytes(b"not a bag")
    with pytest.raises(DemoDataError, match="not a readable ROS bag"):
        import_files([tmp_path / "junk.bag"], label="p")


def test_a_missing_plan_is_recomputed_on_the_scenarios_map(tmp_path) -> None:
    from harness.planner import make_planner
    from harness.scenario import load_scenario

    p = tmp_path / "poses.csv"
    rows = ["t,x,y,theta"] + [f"{0.1 * k:.1f},{1.0 + 0.05 * k},1.0,0.0" for k in range(40)]
    p.write_text("\n".join(rows) + "\n")
    back = import_files([p], label="p", scenario="scenarios/open_room.yaml").episode(0)
    sc = load_scenario("scenarios/open_room.yaml", check=False)
    planner = make_planner(sc, seed=0)
    for k in (1, 10, 39):
        np.testing.assert_allclose(back.plan[k], planner.plan(*back.pose[k - 1, :2]), atol=1e-12)
        np.testing.assert_allclose(back.preview[k], planner.preview(*back.pose[k - 1, :2]), atol=1e-12)
    np.testing.assert_allclose(back.goal, sc.goal.as_array())
    assert np.all(back.joystick == 0)


def test_with_a_scenario_each_recording_becomes_a_drivable_scene_and_held_out_go_to_test(tmp_path) -> None:
    from style_models.lord.evaluate import scenes_of
    from style_models.recording import ROOT

    eps = [sm_data.episode(40, seed=s) for s in (4, 5, 6)]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    files = [tmp_path / "a" / "run.csv", tmp_path / "b" / "run.csv", tmp_path / "a" / "late.csv"]
    for e, f in zip(eps, files, strict=True):
        write_csv(e, f)
    scenario = ROOT / "scenarios" / "open_room.yaml"
    d = import_files(files[:2], label="p", scenario=scenario, held_out=files[2:], goal="last")
    # one scene per recording, the second file of a stem named apart, the held-out one in the test split
    assert d.scene.tolist() == ["run", "run~2", "late"] and d.split.tolist() == ["train", "train", "test"]
    train, test = scenes_of(d, "train"), scenes_of(d, "test")
    assert [s.id for s in train] == ["run", "run~2"] and [s.id for s in test] == ["late"]
    for s, e in zip(train + test, eps, strict=True):
        np.testing.assert_allclose(s.start, e.pose[0], atol=1e-12)
        assert Path(s.scenario) == scenario.resolve() and s.kind == "recorded"
        np.testing.assert_allclose(s.goal, e.pose[-1], atol=1e-12)  # --goal last: where each one ended
        assert s.path_length == pytest.approx(float(np.sum(np.hypot(*np.diff(e.pose[:, :2], axis=0).T))))
    # saved and loaded, the scenes come back (the manifest keeps them)
    d.save(tmp_path / "ds")
    assert [s.id for s in scenes_of(Demonstrations.load(tmp_path / "ds"), "test")] == ["late"]
    # without a scenario there is no map to drive on: no scenes
    assert "scenes_detail" not in import_files(files[:1], label="p").info
    # the goal: the 10-point look-ahead's end lies just ahead of the chair, so the scenario's goal wins over
    # it; a whole recorded plan's end is this recording's own goal and wins over the scenario's
    from harness.scenario import load_scenario

    assert _is_paper_plan(eps[0].plan[-1])
    g = import_files(files[:1], label="p", scenario=scenario).goal[0]
    np.testing.assert_allclose(g, load_scenario(scenario, check=False).goal.as_array())
    whole = tmp_path / "whole.csv"
    rows = ["t,x,y,theta,plan_0_x,plan_0_y,plan_1_x,plan_1_y,plan_2_x,plan_2_y"] + [
        f"{0.1 * k:.1f},{1.0 + 0.05 * k},1.0,0.0,{1.0 + 0.05 * k},1.0,4.0,1.0,6.5,2.5" for k in range(30)]
    whole.write_text("\n".join(rows) + "\n")
    np.testing.assert_allclose(import_files([whole], label="p", scenario=scenario).goal[0][:2], [6.5, 2.5])
    with pytest.raises(DataError, match="unknown goal"):
        import_files(files[:1], label="p", goal="first")
    with pytest.raises(DataError, match="given as a train file and as a held-out one"):
        import_files(files[:2], label="p", held_out=files[1:2])
    with pytest.raises(DataError, match="given twice"):
        import_files([files[0], files[0]], label="p")
    with pytest.raises(DataError, match=r"goal \(100.00, 100.00\) lies outside the map of open_room.yaml"):
        import_files(files[:1], label="p", scenario=scenario, goal=(100.0, 100.0, 0.0))
    with pytest.raises(DataError, match="unknown split"):
        import_files(files[:1], label="p", split="val")


def test_export_writes_into_a_directory_it_makes(tmp_path) -> None:
    ep = sm_data.episode(20, seed=7)
    write_csv(ep, tmp_path / "new" / "dir" / "ep.csv")
    assert (tmp_path / "new" / "dir" / "ep.csv").exists()


def test_the_cli_imports_held_out_files_and_export_names_a_bad_episode(tmp_path, capsys) -> None:
    from harness.cli import main
    from style_models.recording import ROOT

    for i in range(3):
        write_csv(sm_data.episode(30, seed=10 + i), tmp_path / f"r{i}.csv")
    out = tmp_path / "ds"
    rc = main(["demos", "import", str(tmp_path / "r0.csv"), str(tmp_path / "r1.csv"), "--held-out",
               str(tmp_path / "r2.csv"), "--label", "p07", "--scenario",
               str(ROOT / "scenarios" / "open_room.yaml"), "--out", str(out)])
    assert rc == 0
    d = Demonstrations.load(out)
    assert d.split.tolist() == ["train", "train", "test"]
    assert [s["id"] for s in d.info["scenes_detail"]] == ["r0", "r1", "r2"]
    capsys.readouterr()
    rc = main(["demos", "import", str(tmp_path / "r0.csv"), "--label", "p", "--goal", "lst", "--out",
               str(tmp_path / "g")])
    assert rc == 2 and "'lst' is not a goal" in capsys.readouterr().err
    rc = main(["demos", "export", str(out), "--episode", "7", "--out", str(tmp_path / "x.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "no episode 7; it holds 3 (0..2)" in err and not (tmp_path / "x.csv").exists()
