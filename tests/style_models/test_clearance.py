"""The lidar clearance: what the synthetic persons wait on, recorded per frame, and a LORD driver input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import sm_kinematic as K
from sm_data import without_clearance

from harness.errors import DataError
from style_models.base import CLEARANCE_MAX, BaseConfig, BaseController, clearance
from style_models.demos import Demonstrations

torch = pytest.importorskip("torch")

PATH = K.straight(14.0)


def scan_of(points, n=360):
    """A scan (ranges, angles) from the pose point that hits the chair-frame ``points`` and nothing else."""
    angles = np.linspace(-math.pi, math.pi, n, endpoint=False)
    r = np.full(n, 8.0)
    for x, y in points:
        i = int(np.argmin(np.abs(np.angle(np.exp(1j * (angles - math.atan2(y, x)))))))
        r[i] = min(r[i], math.hypot(x, y))
    return r, angles


def observe(points, **kw):
    o = K.observation((1.0, 4.0, 0.0), PATH, velocity=(0.4, 0.0), **kw)
    r, a = scan_of(points)
    return dataclasses.replace(o, scan=r, scan_angles=a, scan_origin=np.zeros(2))


def test_clearance_is_the_free_distance_the_synthetic_person_waits_on():
    prof = K.ChairProfile()
    front = prof.front_overhang
    ahead = observe([(front + 1.0, 0.0)])
    c = clearance(ahead)
    assert c[0] == pytest.approx(1.0, abs=0.02)  # from the chair's front
    assert c[1] == pytest.approx(front + 1.0 - 0.5 * prof.width, abs=0.02)  # nearest hit, less half the width
    # a post beside the corridor: nothing ahead, but it is the nearest thing
    beside = observe([(0.3, 0.5 * prof.width + 0.2)])
    b = clearance(beside)
    assert b[0] == CLEARANCE_MAX
    assert b[1] == pytest.approx(math.hypot(0.3, 0.5 * prof.width + 0.2) - 0.5 * prof.width, abs=0.02)
    # far or no scan: clipped
    assert clearance(K.observation((1.0, 4.0, 0.0), PATH)).tolist() == [CLEARANCE_MAX, CLEARANCE_MAX]
    # it is the distance the base controller slows on: waits (scale 0) below stop_distance, full speed past
    # slow_distance, with the corridor the controller takes from the chair
    cfg = BaseConfig()
    ctrl = BaseController(cfg)
    ctrl.reset(prof)
    mid = (0.7 - cfg.stop_distance) / (cfg.slow_distance - cfg.stop_distance)
    for free, scale in ((0.1, 0.0), (0.7, mid), (2.0, 1.0)):
        o = observe([(front + free, 0.0)])
        assert clearance(o)[0] == pytest.approx(free, abs=0.02)
        assert ctrl.obstacle_scale(o) == pytest.approx(scale, abs=0.05)
    assert ctrl.obstacle_scale(beside) == 1.0


@pytest.fixture(scope="module")
def cluttered(tmp_path_factory):
    """Two persons on four short cluttered-room scenes (one held out), recorded in pybullet (seconds)."""
    from style_models.recording import draw_scenes, generate

    scenes = draw_scenes(["cluttered_room"], 4, seed=0, n_test=1, nominal=False, distance=(3.0, 5.0))
    demos = generate(["synthetic:person=steady", "synthetic:person=weaver"], scenes, seed=0)
    out = tmp_path_factory.mktemp("clutter")
    demos.save(out)
    return out, scenes


def test_a_recorded_frame_holds_the_clearance_seen_with_its_plan(cluttered):
    d = Demonstrations.load(cluttered[0])
    c = d.arrays["clearance"]
    assert c.shape == (d.n_frames, 2)
    assert np.all((c >= 0) & (c <= CLEARANCE_MAX))
    assert c[:, 0].min() < 1.0  # something was near ahead at some point (the room is cluttered)
    # the same timing as the plan: frame 0 repeats frame 1 (both seen at the start pose)
    for e in d.episodes():
        np.testing.assert_array_equal(e.clearance[0], e.clearance[1])
        np.testing.assert_array_equal(e.plan[0], e.plan[1])
    # kept through select and windows (padded like the plan), and in the content hash
    sub = d.select(d.label == "weaver")
    assert "clearance" in sub.arrays
    w = sub.windows(5, 1, pad=4)
    np.testing.assert_array_equal(w.frames["clearance"][:4], np.repeat(sub.episode(0).clearance[:1], 4, 0))
    bare = without_clearance(d)
    assert bare.content_hash() != d.content_hash()
    assert bare.episode(0).clearance is None
    # a dataset without it (recorded before it, or imported) still loads and windows
    assert len(bare.windows(5, 1, pad=4)) == len(d.windows(5, 1, pad=4))


@pytest.mark.parametrize("dropout", [0.0, 0.3])
def test_a_clearance_driver_sees_in_the_loop_what_it_trained_on(cluttered, tmp_path, monkeypatch, dropout):
    """The loop's driver input, clearance included, is bit for bit the training sample of that step.

    With ``clearance_dropout`` the input has the seen flag too, 1 in the loop (the lidar is there).
    """
    from style_models.lord import features as F
    from style_models.lord.config import LordConfig
    from style_models.lord.train import train
    from style_models.lord.user import LordUser
    from style_models.recording import generate

    demos_dir, scenes = cluttered
    cfg = LordConfig.tiny(clearance=True, clearance_dropout=dropout, stage1_epochs=2, stage2_epochs=2,
                          driver_epochs=2)
    train(demos_dir, tmp_path / "m", cfg, stream=None)
    seen = []
    features = LordUser.features

    def keep(self, obs):
        x = features(self, obs)
        seen.append(x[0].copy())
        return x

    monkeypatch.setattr(LordUser, "features", keep)
    rec = generate([("lord:weaver", {"model": str(tmp_path / "m")})], scenes[:1], seed=3)
    ep = rec.episode(0)
    w = rec.windows(cfg.history + 1, 1, form="paper", pad=cfg.history)
    opt = dropout > 0
    x, _, _ = F.driver_samples(w, clearance=True, optional=opt)
    assert x.shape[1] == F.driver_width(cfg.history, True, opt) == len(seen[0])
    assert x.shape[1] == F.driver_width(cfg.history) + 2 + opt
    n = len(ep) - 1  # steps the dataset kept (the rest at the end is trimmed)
    np.testing.assert_array_equal(x[:n], np.stack(seen[:n]))
    end = F.SEEN_COL if opt else F.GOAL_DISTANCE_COL
    if opt:
        assert np.all(x[:, F.SEEN_COL] == 1.0)
    cols = x[:n, end - F.CLEARANCE: end]
    np.testing.assert_array_equal(cols, ep.clearance[1 : n + 1].astype(np.float32))
    assert cols[:, 0].min() < CLEARANCE_MAX  # it saw something ahead


def test_a_clearance_driver_refuses_demonstrations_recorded_without_it(cluttered, tmp_path):
    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    without_clearance(Demonstrations.load(cluttered[0])).save(tmp_path / "bare")
    for drop in (0.0, 0.3):  # with the dropout too: a driver trained without ever seeing the field
        with pytest.raises(DataError, match="no 'clearance' field.*needs it to train; record them again"):
            train(tmp_path / "bare", tmp_path / "m", LordConfig.tiny(clearance=True, clearance_dropout=drop),
                  stream=None)
    # without the input the same data trains
    card = train(tmp_path / "bare", tmp_path / "m2", LordConfig.tiny(stage1_epochs=1, stage2_epochs=1,
                                                                      driver_epochs=1), stream=None)
    assert card["persons"]


def test_a_clearance_optional_driver_fits_a_code_from_demonstrations_without_it(cluttered, tmp_path):
    """``clearance_dropout``: one model for demonstrations with and without the field."""
    from style_models.lord import features as F
    from style_models.lord.checkpoint import load_model
    from style_models.lord.config import LordConfig
    from style_models.lord.train import train
    from style_models.lord.user import embed_demos

    d = Demonstrations.load(cluttered[0])
    bare = without_clearance(d.select(d.label == "weaver"))
    with pytest.raises(ValueError, match="clearance_dropout 0.3 hides an input the driver does not have"):
        LordConfig.tiny(clearance_dropout=0.3)
    kw = dict(stage1_epochs=2, stage2_epochs=2, driver_epochs=2)
    train(cluttered[0], tmp_path / "req", LordConfig.tiny(clearance=True, **kw), stream=None)
    train(cluttered[0], tmp_path / "opt", LordConfig.tiny(clearance=True, clearance_dropout=0.3, **kw),
          stream=None)
    req, rcard = load_model(tmp_path / "req")
    with pytest.raises(DataError, match="no 'clearance' field.*clearance_dropout > 0"):
        embed_demos(req, rcard, bare, k=2, steps=3)
    opt, ocard = load_model(tmp_path / "opt")
    # the seen flag is standardised to +1 (seen) / -1 (hidden), whatever the data
    assert float(opt.drv_mu[F.SEEN_COL]) == 0.5 and float(opt.drv_sd[F.SEEN_COL]) == 0.5
    code = embed_demos(opt, ocard, bare, k=2, steps=3)
    assert code.shape == (opt.cfg.style_dim,) and np.isfinite(code).all()
    # the samples of a dataset without the field are hidden ones: zeros, flag 0
    w = bare.windows(opt.cfg.history + 1, 1, form="paper", pad=opt.cfg.history)
    x, _, _ = F.driver_samples(w, clearance=True, optional=True)
    assert np.all(x[:, F.SEEN_COL - F.CLEARANCE: F.SEEN_COL + 1] == 0.0)
    seen_code = embed_demos(opt, ocard, d.select(d.label == "weaver"), k=2, steps=3)
    assert not np.array_equal(seen_code, code)  # the clearance, where there is one, is used


def test_training_hides_the_clearance_of_the_dropout_fraction():
    from style_models.lord import features as F
    from style_models.lord.train import hide_clearance

    width = F.driver_width(10, True, True)
    x = torch.ones(4000, width)
    hide = hide_clearance(x, 0.3, torch.Generator().manual_seed(0))
    assert 0.27 < float(hide.float().mean()) < 0.33
    block = slice(width + F.SEEN_COL - F.CLEARANCE, width + F.SEEN_COL + 1)
    assert torch.all(x[hide][:, block] == 0.0) and torch.all(x[~hide][:, block] == 1.0)
    others = torch.ones(width, dtype=torch.bool)
    others[block] = False
    assert torch.all(x[:, others] == 1.0)  # nothing else touched


def test_a_laserscans_missing_returns_are_nothing_hit_whatever_its_range():
    """A short-range scanner's no-returns (inf, NaN, range_max) are not obstacles at range_max."""
    from types import SimpleNamespace

    from style_models.importers import _scan_clearance

    n = 72
    prof = K.ChairProfile()
    r = np.full(n, np.inf)
    r[:4] = np.nan, 2.0, 0.01, 1.0  # NaN, at range_max, below range_min, a hit behind (angle -pi)
    msg = SimpleNamespace(ranges=r, angle_min=-math.pi, angle_increment=2 * math.pi / n, range_min=0.05,
                          range_max=2.0)
    c = _scan_clearance(msg, (0.0, 0.0), prof)
    assert c[0] == CLEARANCE_MAX  # nothing ahead: the short range is not a wall at 2 m
    assert c[1] == pytest.approx(1.0 - 0.5 * prof.width)  # the one real return
    nothing = SimpleNamespace(**{**vars(msg), "ranges": np.full(n, np.inf)})
    assert _scan_clearance(nothing, (0.0, 0.0), prof).tolist() == [CLEARANCE_MAX, CLEARANCE_MAX]
