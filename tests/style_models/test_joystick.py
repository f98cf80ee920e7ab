"""``joystick:<device>``: the Linux joystick API read without blocking, a file standing in for the device."""

from __future__ import annotations

import os

import numpy as np
import pytest

from harness.chair import ChairProfile
from harness.cli import main
from harness.errors import ConfigError
from harness.registry import make_user
from style_models.demos import Demonstrations
from style_models.joystick import EVENT, JS_EVENT_AXIS, JS_EVENT_BUTTON, JS_EVENT_INIT


def _events(*items: tuple[int, int, int]) -> bytes:
    """``(type, number, value)`` as struct js_event records."""
    return b"".join(EVENT.pack(1000 + i, value, kind, number)
                    for i, (kind, number, value) in enumerate(items))


class _Obs:
    def __init__(self, step: int = 0) -> None:
        self.step = step
        self.profile = ChairProfile()


def test_the_stick_drives_as_pushed_with_the_latest_position_of_each_axis(tmp_path) -> None:
    dev = tmp_path / "js0"
    # the driver's initial state on open, then the stick pushed fully forward and half left
    dev.write_bytes(_events((JS_EVENT_AXIS | JS_EVENT_INIT, 0, 0), (JS_EVENT_AXIS | JS_EVENT_INIT, 1, 0),
                            (JS_EVENT_AXIS, 1, -32767), (JS_EVENT_AXIS, 0, -16384), (JS_EVENT_BUTTON, 0, 1)))
    u = make_user(f"joystick:{dev}")
    u.reset(None, np.random.default_rng(0))
    prof = ChairProfile()
    cmd = u.act(_Obs(0))
    jy = (16384 / 32767 - 0.05) / 0.95  # the dead zone taken off and the rest rescaled
    assert cmd.info["jx"] == pytest.approx(1.0) and cmd.info["jy"] == pytest.approx(jy)
    want = prof.clamp(prof.from_joystick(1.0, jy))
    assert (cmd.v, cmd.omega) == pytest.approx((want.v, want.omega)) and cmd.v > 0 and cmd.omega > 0
    # nothing new: the same command; the stick let go to the dead zone: stop
    assert u.act(_Obs(1)).v == pytest.approx(cmd.v)
    with open(dev, "ab") as f:
        f.write(_events((JS_EVENT_AXIS, 1, 1000), (JS_EVENT_AXIS, 0, -800)))
    stop = u.act(_Obs(2))
    assert (stop.v, stop.omega, stop.info["jx"], stop.info["jy"]) == (0.0, 0.0, 0.0, 0.0)
    # pulled back, other axes and inverted settings
    with open(dev, "ab") as f:
        f.write(_events((JS_EVENT_AXIS, 1, 32767), (JS_EVENT_AXIS, 3, -32767)))
    back = u.act(_Obs(3))
    assert back.info["jx"] == pytest.approx(-1.0) and back.v < 0
    v = make_user(f"joystick:{dev}", {"forward_axis": 3, "invert_forward": False, "deadzone": 0.0})
    v.reset(None, np.random.default_rng(0))
    assert v.act(_Obs(0)).info["jx"] == pytest.approx(-1.0)
    # a device that fails mid-episode ends it as an error, which the episode records
    from harness.errors import EpisodeError

    os.close(u._fd)
    with pytest.raises(EpisodeError, match="failed .* at step 4"):
        u.act(_Obs(4))
    assert u.faults and u.faults[0][0] == 4 and "failed" in u.faults[0][1]
    u._fd = None


def test_a_missing_device_or_parameter_is_a_clear_error(tmp_path, capsys) -> None:
    with pytest.raises(ConfigError, match=r"cannot open the joystick device '.*nope' \(No such file"):
        make_user(f"joystick:{tmp_path / 'nope'}")
    dev = tmp_path / "js0"
    dev.write_bytes(b"")
    with pytest.raises(ConfigError, match="deadzon"):
        make_user(f"joystick:{dev}", {"deadzon": 0.1})
    rc = main(["run", "scenarios/open_room.yaml", "--user", f"joystick:{tmp_path / 'nope'}"])
    assert rc == 2 and "cannot open the joystick device" in capsys.readouterr().err


def test_a_person_at_the_stick_is_recorded_as_demonstrations(tmp_path, monkeypatch, capsys) -> None:
    from style_models.recording import draw_scenes, generate

    dev = tmp_path / "js0"
    dev.write_bytes(_events((JS_EVENT_AXIS, 1, -30000), (JS_EVENT_AXIS, 0, -3000)))  # forward, a little left
    scenes = draw_scenes(["open_room"], 2, seed=0, n_test=1, nominal=False, distance=(3.0, 4.0))
    d = generate([f"joystick:{dev}"], scenes, seed=0, label="p07")
    assert d.labels == ["p07"] and len(d) == 2 and d.info["users"][0]["label"] == "p07"
    jx, jy = (30000 / 32767 - 0.05) / 0.95, (3000 / 32767 - 0.05) / 0.95
    for e in d.episodes():
        np.testing.assert_allclose(e.joystick[1:], np.tile([jx, jy], (len(e) - 1, 1)), atol=1e-12)
        assert np.linalg.norm(e.pose[-1, :2] - e.pose[0, :2]) > 1.0  # it drove
    # the command line: a parameter for the user, a label for the person
    rc = main(["demos", "generate", "--users", f"joystick:{dev}", "--user-param", "deadzone=0.0", "--label",
               "p07", "--per-user", "1", "--scenarios", "open_room", "--out", str(tmp_path / "cli")])
    got = Demonstrations.load(tmp_path / "cli")
    assert rc == 0 and got.labels == ["p07"] and got.info["users"][0]["params"] == {"deadzone": 0.0}
    np.testing.assert_allclose(got.episode(0).joystick[1], [30000 / 32767, 3000 / 32767], atol=1e-12)
    # --gui without a display refuses before anything is driven, naming the flag
    monkeypatch.delenv("DISPLAY", raising=False)
    rc = main(["demos", "generate", "--users", f"joystick:{dev}", "--per-user", "1", "--gui",
               "--out", str(tmp_path / "o"), "--scenarios", "open_room"])
    assert rc == 2 and "--gui" in capsys.readouterr().err and not (tmp_path / "o").exists()
    rc = main(["demos", "generate", "--users", f"joystick:{dev}", "--per-user", "1", "--gui", "--jobs", "2",
               "--out", str(tmp_path / "o")])
    assert rc == 2 and "one episode at a time" in capsys.readouterr().err


def test_with_a_start_button_each_episode_waits_for_a_press(tmp_path) -> None:
    import threading
    import time

    from harness.errors import HarnessError

    dev = tmp_path / "js0"
    dev.write_bytes(_events((JS_EVENT_BUTTON | JS_EVENT_INIT, 2, 1), (JS_EVENT_BUTTON, 2, 1)))  # before
    u = make_user(f"joystick:{dev}", {"start_button": 2, "start_timeout": 5.0})

    def press() -> None:
        time.sleep(0.2)
        with open(dev, "ab") as f:
            f.write(_events((JS_EVENT_BUTTON, 1, 1), (JS_EVENT_BUTTON, 2, 0), (JS_EVENT_BUTTON, 2, 1)))

    t = threading.Thread(target=press)
    t0 = time.monotonic()
    t.start()
    u.reset(None, np.random.default_rng(0))  # a press from before the episode does not count
    t.join()
    assert time.monotonic() - t0 >= 0.2
    v = make_user(f"joystick:{dev}", {"start_button": 2, "start_timeout": 0.1})
    with pytest.raises(HarnessError, match="button 2 was not pressed within 0.1 s"):
        v.reset(None, np.random.default_rng(0))


def test_a_suite_with_a_waiting_joystick_loads_without_waiting(tmp_path) -> None:
    import time

    from harness.suite import suite_from_text
    from style_models.recording import ROOT

    dev = tmp_path / "js0"
    dev.write_bytes(b"")
    text = (f"name: j\nscenarios: [{ROOT / 'scenarios' / 'doorway.yaml'}]\n"
            f"users: [{{name: 'joystick:{dev}', params: {{start_button: 0}}}}]\narbiters: [passthrough]\n")
    t0 = time.monotonic()
    suite = suite_from_text(text, file=str(tmp_path / "s.yaml"), check=False, build=True)
    assert len(suite.cells()) == 1 and time.monotonic() - t0 < 5.0


def test_a_gui_session_cut_short_keeps_what_was_driven(tmp_path, monkeypatch) -> None:
    import dataclasses

    import harness.world
    from style_models import recording
    from style_models.recording import draw_scenes, generate

    dev = tmp_path / "js0"
    dev.write_bytes(_events((JS_EVENT_AXIS, 1, -30000)))
    scenes = draw_scenes(["open_room"], 3, seed=0, n_test=1, nominal=False, distance=(3.0, 4.0))
    real = recording.record
    calls = []

    def record(job):  # the window itself cannot open here: drive headless, then the person presses Ctrl-C
        calls.append(job.gui)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(dataclasses.replace(job, gui=False))

    monkeypatch.setattr(recording, "record", record)
    monkeypatch.setattr(harness.world, "gui_unavailable", lambda: None)
    d = generate([f"joystick:{dev}"], scenes, seed=0, gui=True, label="p07")
    assert calls == [True, True] and len(d) == 1 and d.scene.tolist() == [scenes[0].id]
    assert "stopped at scene" in d.info["stopped"] and "1 of 3 recorded" in d.info["stopped"]
    assert [s["id"] for s in d.info["scenes_detail"]] == [scenes[0].id]
    d.save(tmp_path / "kept")  # what the command line does before it exits 1
    assert len(Demonstrations.load(tmp_path / "kept")) == 1


def test_the_command_line_keeps_a_joystick_to_one_episode_at_a_time_and_says_when_it_is_blind(
        tmp_path, capsys) -> None:
    dev = tmp_path / "js0"
    dev.write_bytes(_events((JS_EVENT_AXIS, 1, -30000)))
    rc = main(["demos", "generate", "--users", f"joystick:{dev}", "--per-user", "2", "--jobs", "2",
               "--out", str(tmp_path / "o")])
    assert rc == 2 and "one episode at a time" in capsys.readouterr().err and not (tmp_path / "o").exists()
    main(["run", "scenarios/open_room.yaml", "--user", f"joystick:{dev}"])
    assert "without --gui drives blind" in capsys.readouterr().err


def test_a_batch_with_a_joystick_runs_serially_or_not_at_all(tmp_path) -> None:
    from harness.batch import run_suite
    from harness.results import read_results
    from style_models.recording import ROOT

    dev = tmp_path / "js0"
    dev.write_bytes(_events((JS_EVENT_AXIS, 1, -30000)))
    suite = tmp_path / "s.yaml"
    suite.write_text(f"name: j\nscenarios: [{ROOT / 'scenarios' / 'open_room.yaml'}]\n"
                     f"users: ['joystick:{dev}']\narbiters: [passthrough]\n")
    with pytest.raises(ConfigError, match="one episode at a time.*--executor serial"):
        run_suite(suite, tmp_path / "p", executor="process", workers=2, progress=False)
    assert not (tmp_path / "p").exists()
    run_suite(suite, tmp_path / "s", executor="serial", progress=False)
    assert read_results(tmp_path / "s")[0]["status"] == "ok"
