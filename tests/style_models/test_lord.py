"""The LORD style model on a tiny configuration: a few short recorded episodes, seconds of training."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import sm_kinematic as K  # noqa: E402

from harness.errors import ConfigError, DataError  # noqa: E402
from harness.registry import make_user  # noqa: E402
from style_models.lord import features as F  # noqa: E402
from style_models.lord.checkpoint import load_model  # noqa: E402
from style_models.lord.config import LordConfig  # noqa: E402
from style_models.lord.train import train  # noqa: E402
from style_models.lord.user import LordUser, embed_demos, person_code  # noqa: E402

PERSONS = ("steady", "weaver", "tremor")
PATH = K.straight(14.0)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def demos_dir(tmp_path_factory):
    """Three persons x eight short scenes in an open room, recorded in pybullet (seconds)."""
    from style_models.recording import draw_scenes, generate

    scenes = draw_scenes(["open_room"], 8, seed=0, n_test=1, nominal=False, distance=(3.0, 6.0))
    demos = generate([f"synthetic:person={p}" for p in PERSONS], scenes, seed=0)
    out = tmp_path_factory.mktemp("demos")
    demos.save(out)
    return out


@pytest.fixture(scope="module")
def trained(demos_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("lord")
    card = train(demos_dir, out, LordConfig.tiny(), stream=None)
    model, loaded = load_model(out)
    return out, model, card


def rollout(user, seed=0, seconds=30.0):
    return K.run(user, PATH, seconds=seconds, seed=seed)


def turn_wobble(r) -> float:
    """RMS of the turn-rate command [rad/s]."""
    return float(np.sqrt(np.mean(r["cmd"][:, 1] ** 2)))


def lateral_rms(r) -> float:
    """RMS distance [m] of the chair from the straight path."""
    return float(np.sqrt(np.mean((r["pose"][:, 1] - PATH[0, 1]) ** 2)))


# --------------------------------------------------------------------------- features


def test_driver_features_put_each_part_in_the_last_poses_frame_bit_for_bit():
    """The one-call transform of driver_features gives the bits of one ``to_frame`` per part."""
    from style_models.windows import to_frame

    rng = np.random.default_rng(3)
    B, H = 5, 7
    pose, vel, joy = rng.normal(size=(B, H, 3)) * 4, rng.normal(size=(B, H, 2)), rng.uniform(-1, 1, (B, H, 2))
    plan, preview = rng.normal(size=(B, H, 10, 2)) * 4, rng.normal(size=(B, 8, 2)) * 4
    goal = rng.normal(size=(B, 3))
    x = F.driver_features(pose, vel, joy, plan, preview, goal)
    a = pose[:, -1]
    rows = x[:, : H * F.ROW].reshape(B, H, F.ROW)
    assert np.array_equal(rows[..., :2], to_frame(pose[..., :2], a).astype(np.float32))
    ends = to_frame(plan[:, :, [0, -1]].reshape(B, 2 * H, 2), a).reshape(B, H, 4)
    assert np.array_equal(rows[..., -4:], ends.astype(np.float32))
    now = x[:, H * F.ROW :]
    assert np.array_equal(now[:, :20], to_frame(plan[:, -1], a).reshape(B, 20).astype(np.float32))
    assert np.array_equal(now[:, 20:36], to_frame(preview, a).reshape(B, 16).astype(np.float32))
    g = to_frame(goal[:, None, :2], a)[:, 0]
    assert np.array_equal(now[:, 36], np.minimum(np.hypot(g[:, 0], g[:, 1]), 5.0).astype(np.float32))


def test_the_loops_history_starts_at_rest_and_keeps_the_last_steps_in_order():
    """``_History``: padded at rest at the start pose, then the last ``n`` steps, theta unwrapped."""
    from style_models.lord.user import _History

    n = 4
    thetas = [3.0, 3.1, -3.1, -3.0, 3.12, -3.13]  # crosses +-pi three times
    obs = [K.observation((1.0 + 0.1 * k, 4.0 + 0.01 * k, th), PATH, step=k, velocity=(0.1 * k, -0.2 * k))
           for k, th in enumerate(thetas)]
    h = _History(n)
    h.push(obs[0])
    assert np.array_equal(h.pose, np.repeat(np.array(obs[0].pose)[None], n, 0))
    assert np.array_equal(h.vel, np.zeros((n, 2))) and np.array_equal(h.joy, np.zeros((n, 2)))
    assert np.array_equal(h.plan, np.repeat(obs[0].plan[None], n, 0))
    joys = [np.array([0.1 * k, -0.05 * k]) for k in range(1, len(obs))]
    for o, j in zip(obs[1:], joys, strict=True):
        h.last_joy = j
        h.push(o)
    last = range(len(obs) - n, len(obs))
    assert np.array_equal(h.pose[:, :2], np.array([obs[k].pose[:2] for k in last]))
    unwrapped = [2 * math.pi - 3.1, 2 * math.pi - 3.0, 3.12, 2 * math.pi - 3.13]
    assert np.allclose(h.pose[:, 2], unwrapped, atol=1e-12)
    assert np.all(np.abs(np.diff(h.pose[:, 2])) < math.pi)  # continuous
    assert np.array_equal(h.vel, np.array([obs[k].velocity for k in last]))
    assert np.array_equal(h.joy, np.array([joys[k - 1] for k in last]))  # the deflection chosen before
    assert np.array_equal(h.plan, np.array([obs[k].plan for k in last]))
    b = h.batch()
    assert [a.shape for a in b] == [(1, n, 3), (1, n, 2), (1, n, 2), (1, n, 10, 2)]


def test_paper_window_matches_the_dataset_windows(demos_dir):
    from style_models.demos import Demonstrations

    d = Demonstrations.load(demos_dir)
    w = d.windows(16, 1, form="canonical", pad=15)
    idx = np.array([0, 20, len(w) - 1])
    ref = F.style_windows(w, idx)
    ix = w.starts[idx][:, None] + np.arange(16)
    f = w.frames
    got = F.paper_window(f["pose"][ix], f["plan"][ix], f["joystick"][ix])
    np.testing.assert_allclose(got, ref, atol=1e-5)


def test_head_likelihood_holds_releases_censors_and_samples_what_it_scores():
    import torch

    from style_models.lord import head

    M = 2
    prev = np.array([[0.3, 0.3], [0.2, 0.9]])
    # per axis: logits (hold, release, two components), component means, raw scales
    out = np.zeros((2, 2, head.width(M)))
    logits = np.array([0.0, -1.0, 2.0, -2.0])
    out[..., :4] = logits
    out[..., 4:6] = np.arctanh((prev[..., None] + np.array([0.1, -0.5])) / head.MU_RANGE)
    out[..., 6:8] = -8.0  # sigma ~ SIGMA_MIN
    P = np.exp(logits) / np.exp(logits).sum()
    t = torch.from_numpy
    nll = head.nll(t(out), t(prev), t(prev), M).numpy()
    np.testing.assert_allclose(nll, -np.log(P[0]), rtol=1e-6)  # held exactly: the hold class
    released = head.nll(t(out), t(np.zeros((2, 2))), t(prev), M).numpy()
    np.testing.assert_allclose(released, -np.log(P[1]), rtol=1e-6)  # let go: the release class
    moved = prev + 0.1  # at component 1's mean: its density is very high
    assert np.all(head.nll(t(out), t(moved), t(prev), M).numpy() < nll)
    far = prev + 0.05  # 0.05 from component 1's mean at sigma ~2e-3: very unlikely
    assert np.all(head.nll(t(out), t(far), t(prev), M).numpy() > nll + 100)
    # at the stop of the stick: the mass beyond +1 (component 1 centred at 1.0 -> half of it)
    edge = head.nll(t(out[1:, 1:]), t(np.array([[1.0]])), t(np.array([[0.9]])), M).item()
    assert edge == pytest.approx(-np.log(P[2] * 0.5), rel=1e-3)
    # sampling: the same generator state gives the same draw; the shares follow the classes
    a = head.sample(out[0], prev[0], np.random.default_rng(3), M)
    b = head.sample(out[0], prev[0], np.random.default_rng(3), M)
    assert np.array_equal(a, b)
    rng = np.random.default_rng(0)
    draws = np.array([head.sample(out[0], prev[0], rng, M) for _ in range(4000)])
    assert np.all(np.abs(draws) <= 1.0)
    assert np.mean(draws[:, 0] == prev[0, 0]) == pytest.approx(P[0], abs=0.03)
    assert np.mean(draws[:, 0] == 0.0) == pytest.approx(P[1], abs=0.03)
    assert np.mean(np.abs(draws[:, 0] - 0.4) < 0.01) == pytest.approx(P[2], abs=0.03)
    np.testing.assert_allclose(head.mean(out, prev, M)[0], draws.mean(0), atol=0.03)
    # a hotter head spreads the draws, a colder one concentrates them
    cold = np.array([head.sample(out[0], prev[0], rng, M, temperature=0.1) for _ in range(500)])
    assert np.mean(np.abs(cold[:, 0] - 0.4) < 0.01) > 0.95
    # the sigma floor is the spread of a component at the floor: a smooth person's jitter
    only = out[0].copy()
    only[:, :4] = [-50.0, -50.0, 50.0, -50.0]  # component 1 only
    for floor in (2e-3, 2e-4):
        d = np.array([head.sample(only, prev[0], rng, M, sigma_min=floor) for _ in range(2000)])
        assert d[:, 0].std() == pytest.approx(floor, rel=0.1)


def test_a_sampled_deflection_is_the_class_and_draw_its_four_numbers_say():
    """``head.sample`` against the rule written out per axis: the class whose cumulative mass first
    reaches the uniform draw (hold, release or a component), then that component's mean + T sigma z."""
    from style_models.lord import head

    M = 3
    rs = np.random.default_rng(11)
    for T in (1.0, 0.4):
        for n in range(300):
            out = rs.normal(size=(2, head.width(M))) * 3
            prev = rs.uniform(-1, 1, 2)
            seed = int(rs.integers(1 << 30))
            got = head.sample(out, prev, np.random.default_rng(seed), M, T)
            g = np.random.default_rng(seed)
            r, z = g.random(2), g.standard_normal(2)
            logits, mu, sigma = head.parts(out, M)
            want = np.empty(2)
            for a in range(2):
                p = np.exp(logits[a] / T - (logits[a] / T).max())
                cum = np.cumsum(p) / p.sum()
                k = min(int(np.argmax(cum >= r[a])), M + 1)
                want[a] = prev[a] if k == 0 else 0.0 if k == 1 else mu[a, k - 2] + T * sigma[a, k - 2] * z[a]
            np.testing.assert_allclose(got, np.clip(want, -1, 1), rtol=0, atol=1e-12, err_msg=f"{T} {n}")
            # a speed floor (a user's speed_floor) lifts the speed axis alone, the same draws
            floored = head.sample(out, prev, np.random.default_rng(seed), M, T, floor=0.0)
            np.testing.assert_array_equal(floored, [max(got[0], 0.0), got[1]])


def test_joint_sampling_holds_and_lets_go_of_both_axes_together_and_keeps_each_axis_own_classes():
    """A laggy hand holds the stick, not one axis: drawn apart, holds of 0.8 and 0.7 hold one axis and
    move the other in 38% of the steps; drawn jointly (release first, then hold) in 10%, the gap
    between the two. Both let go together as often as the rarer release, each axis keeps its hold,
    release and component shares, and two moving axes pick their components apart."""
    from style_models.lord import head

    M = 2
    shares = np.array([[0.80, 0.10, 0.06, 0.04], [0.70, 0.17, 0.08, 0.05]])  # hold, release, two components
    means = np.array([[0.5, -0.4], [0.3, 0.9]])
    out = np.zeros((2, head.width(M)))
    out[:, : M + 2] = np.log(shares)
    out[:, M + 2 : 2 * M + 2] = np.arctanh(means / head.MU_RANGE)
    out[:, 2 * M + 2 :] = -8.0  # sigma ~ the floor: a draw lands on its component's mean
    prev = np.array([0.2, -0.6])

    def draw(joint: bool) -> np.ndarray:
        rng = np.random.default_rng(5)
        return np.array([head.sample(out, prev, rng, M, joint=joint) for _ in range(20000)])

    def classes(d: np.ndarray) -> np.ndarray:
        """(n, 2) class per axis: 0 hold, 1 release, 2 + m component m."""
        k = np.full(d.shape, -1)
        for a in range(2):
            k[d[:, a] == prev[a], a] = 0
            k[d[:, a] == 0.0, a] = 1
            for m in range(M):
                k[np.abs(d[:, a] - means[a, m]) < 0.01, a] = 2 + m
        assert np.all(k >= 0)
        return k

    apart, joint = classes(draw(False)), classes(draw(True))
    def held(k: np.ndarray) -> tuple[float, float]:
        """Shares of steps holding both axes, and one only."""
        h = k == 0
        return float(np.mean(h[:, 0] & h[:, 1])), float(np.mean(h[:, 0] != h[:, 1]))

    assert held(apart)[1] == pytest.approx(0.8 * 0.3 + 0.2 * 0.7, abs=0.015)  # what the loop showed
    both, one = held(joint)
    assert both == pytest.approx(0.70, abs=0.015) and one == pytest.approx(0.10, abs=0.015)
    def let_go(k: np.ndarray) -> float:
        return float(np.mean((k[:, 0] == 1) & (k[:, 1] == 1)))

    assert let_go(joint) == pytest.approx(0.10, abs=0.01) and let_go(apart) < 0.03  # min(0.10, 0.17); 0.017
    for a in range(2):  # each axis's own shares, as the head scored them
        got = np.bincount(joint[:, a], minlength=M + 2) / len(joint)
        np.testing.assert_allclose(got, shares[a], atol=0.012)
    moving = (joint[:, 0] >= 2) & (joint[:, 1] >= 2)
    pair = joint[moving] - 2
    table = np.array([[np.mean((pair[:, 0] == i) & (pair[:, 1] == j)) for j in range(M)] for i in range(M)])
    np.testing.assert_allclose(table, np.outer(table.sum(1), table.sum(0)), atol=0.04)  # independent


# --------------------------------------------------------------------------- training


def test_stage1_loss_falls_and_content_codes_outgrow_their_noise(trained):
    _, _, card = trained
    s1 = card["losses"]["stage1"]
    assert s1[-1]["recon"] < 0.5 * s1[0]["recon"], [r["recon"] for r in s1]
    noise = card["config"]["content_noise"]
    assert s1[-1]["content_std"] > noise, f"content codes' std {s1[-1]['content_std']:.2f} <= noise {noise}"
    assert card["evaluation"]["content_code_std"] > noise
    assert card["losses"]["driver"][-1]["nll"] < card["losses"]["driver"][0]["nll"]


def test_style_encoder_recovers_training_persons(trained):
    _, _, card = trained
    tf = card["evaluation"]["teacher_forced_train"]
    rec, pooled = tf["style_encoder_recovery"], tf["style_encoder_recovery_pooled"]
    assert set(rec) == set(PERSONS)
    # every training episode's pooled code is nearest its person's; single windows mostly are
    # (a tremor that pauses looks steady for a window)
    assert min(pooled.values()) == 1.0, pooled
    assert np.mean(list(rec.values())) > 0.7 and min(rec.values()) > 0.5, rec


def test_model_card_holds_config_hash_persons_losses_time(trained, demos_dir):
    out, _, card = trained
    on_disk = json.loads((out / "model.json").read_text())
    assert on_disk["schema"] == "sctest.lord/1"
    assert on_disk["persons"] == list(PERSONS)
    assert on_disk["dataset"]["content_hash"] == json.loads((demos_dir / "manifest.json").read_text())["content_hash"]
    assert on_disk["config"] == LordConfig.tiny().model_dump()
    assert on_disk["training_time_s"] > 0 and "one_step" in on_disk["evaluation"]["teacher_forced"]
    state = torch.load(out / "model.pt", weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    assert not (out / "train_state.pt").exists()


def _without_seconds(losses):
    """A card's per-stage losses without their timings (what a repeated run must give again)."""
    return {s: [{k: v for k, v in r.items() if k != "seconds"} for r in rs] for s, rs in losses.items()}


def test_interrupted_training_resumes_to_the_same_numbers(demos_dir, tmp_path):
    cfg = LordConfig.tiny(stage1_epochs=4, stage2_epochs=3, driver_epochs=3)
    a, b = tmp_path / "a", tmp_path / "b"
    train(demos_dir, a, cfg, stream=None, evaluate=False)
    assert train(demos_dir, b, cfg, stream=None, evaluate=False, max_epochs=5) is None
    assert (b / "train_state.pt").exists()
    train(demos_dir, b, cfg, stream=None, evaluate=False)
    sa = torch.load(a / "model.pt", weights_only=True)
    sb = torch.load(b / "model.pt", weights_only=True)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    la = json.loads((a / "model.json").read_text())["losses"]
    lb = json.loads((b / "model.json").read_text())["losses"]
    assert _without_seconds(la) == _without_seconds(lb)


def test_stage2_beside_the_driver_gives_the_same_model_also_when_interrupted(demos_dir, tmp_path):
    """jobs > 1: Stage 2 in a thread beside the driver's epochs; the same bits as stage after stage."""
    # the driver moves the codes (driver_code_lr), Stage 2 must regress them as Stage 1 left them
    cfg = LordConfig.tiny(stage1_epochs=3, stage2_epochs=40, driver_epochs=4, code_encoder_epochs=2,
                          driver_code_lr=1.0)
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    lines: list[str] = []

    class Stream:
        def write(self, text):
            lines.append(text)

        def flush(self):
            pass

    train(demos_dir, a, cfg, stream=None, evaluate=False)
    assert train(demos_dir, b, cfg, stream=Stream(), evaluate=False, jobs=2)["training_jobs"] == 2
    assert any("stage2 40/40 (beside the driver)" in x for x in lines)
    # stopped after the first driver epoch, while Stage 2 (40 epochs) is still running beside it
    stop = cfg.stage1_epochs + 1
    assert train(demos_dir, c, cfg, stream=None, evaluate=False, max_epochs=stop, jobs=2) is None
    state = json.loads((c / "train_state.json").read_text())
    assert state["stage2_beside"] and state["losses"]["stage2"] == [] and len(state["losses"]["driver"]) == 1
    train(demos_dir, c, cfg, stream=None, evaluate=False, jobs=2)
    sa = torch.load(a / "model.pt", weights_only=True)
    la = _without_seconds(json.loads((a / "model.json").read_text())["losses"])
    for other in (b, c):
        so = torch.load(other / "model.pt", weights_only=True)
        for k in sa:
            assert torch.equal(sa[k], so[k]), (other.name, k)
        assert _without_seconds(json.loads((other / "model.json").read_text())["losses"]) == la, other.name


def test_rest_padding_shows_the_driver_a_history_all_at_rest_and_leaves_the_rest_alone(demos_dir):
    from style_models.demos import Demonstrations
    from style_models.lord.train import Data, pad_rest
    from style_models.recording import REST_V, REST_W

    d = Demonstrations.load(demos_dir)
    before = d.content_hash()
    p = pad_rest(d, 1.0)  # 10 frames at 10 Hz
    assert d.content_hash() == before  # a new dataset: the demonstrations are not touched
    padded = 0
    for i in range(len(d)):
        a, b = d.episode(i), p.episode(i)
        if a.split == "train" and a.end_reason == "goal":
            padded += 1
            assert len(b) == len(a) + 10
            np.testing.assert_array_equal(b.pose[len(a):], np.repeat(a.pose[-1:], 10, axis=0))
            assert not b.joystick[len(a):].any() and not b.velocity[len(a):].any()
            np.testing.assert_allclose(np.diff(b.t), d.dt)
        else:  # held out, or not at the goal: as recorded
            assert len(b) == len(a) and np.array_equal(b.pose, a.pose)
    assert padded >= 10
    cfg = LordConfig.tiny()
    plain, more = Data(d, cfg), Data(d, cfg.model_copy(update={"rest_pad": 1.0}))
    assert len(more.x) == len(plain.x) + 10 * padded  # one driver sample per frame, persons as trained

    def still(data):
        """Samples whose whole history is at rest with the stick released, and whose target stays 0."""
        h = data.x[:, : cfg.history * F.ROW].reshape(len(data.x), cfg.history, F.ROW)
        v, w = h[..., F.SPEED_COLS[0]].abs().amax(1), h[..., F.SPEED_COLS[1]].abs().amax(1)
        stick = h[..., list(F.JOY_COLS)].abs().amax((1, 2))
        return int(((v < REST_V) & (w < REST_W) & (stick == 0) & (data.target.abs().amax(1) == 0)).sum())

    # a recording keeps 1 s of rest (about one such sample an episode at the tiny history of 10 steps);
    # each padded second gives one a frame
    assert still(more) >= still(plain) + 9 * padded


def test_a_state_from_another_config_is_refused(demos_dir, tmp_path):
    cfg = LordConfig.tiny(stage1_epochs=2, stage2_epochs=1, driver_epochs=1)
    train(demos_dir, tmp_path, cfg, stream=None, evaluate=False, max_epochs=1)
    with pytest.raises(DataError, match="another dataset or configuration"):
        train(demos_dir, tmp_path, cfg.model_copy(update={"seed": 5}), stream=None, evaluate=False)


# --------------------------------------------------------------------------- checkpoints


def test_checkpoint_round_trip_gives_identical_predictions(trained, tmp_path):
    out, model, card = trained
    from style_models.lord.checkpoint import save_model

    save_model(model, {k: v for k, v in card.items() if k != "schema"}, tmp_path)
    m2, c2 = load_model(tmp_path)
    code = person_code(model, card, "weaver", "t")
    r1 = rollout(LordUser(model, card, code), seed=3, seconds=8)
    r2 = rollout(LordUser(m2, c2, person_code(m2, c2, "weaver", "t")), seed=3, seconds=8)
    np.testing.assert_array_equal(r1["cmd"], r2["cmd"])
    r3 = rollout(LordUser(m2, c2, code), seed=4, seconds=8)
    assert not np.array_equal(r1["cmd"], r3["cmd"])  # and the seed matters


@pytest.mark.parametrize("damage, match", [
    ("truncate", "not a readable weights file"),
    ("garbage", "not a readable weights file"),
    ("shape", "has shape"),
    ("missing", "no weights file"),
    ("card", "malformed model card"),
    ("schema", "schema"),
    ("nan", "NaN"),
])
def test_a_damaged_checkpoint_fails_with_a_clear_message(trained, tmp_path, damage, match):
    import shutil

    out, _, _ = trained
    d = tmp_path / "m"
    shutil.copytree(out, d)
    w, c = d / "model.pt", d / "model.json"
    if damage == "truncate":
        w.write_bytes(w.read_bytes()[:200])
    elif damage == "garbage":
        w.write_bytes(b"not a checkpoint")
    elif damage == "shape":
        card = json.loads(c.read_text())
        card["config"]["history"] += 1
        c.write_text(json.dumps(card))
    elif damage == "missing":
        w.unlink()
    elif damage == "card":
        c.write_text("{ not json")
    elif damage == "schema":
        card = json.loads(c.read_text())
        card["schema"] = "other/9"
        c.write_text(json.dumps(card))
    elif damage == "nan":
        s = torch.load(w, weights_only=True)
        s["styles"][0, 0] = float("nan")
        torch.save(s, w)
    with pytest.raises(DataError, match=match) as e:
        load_model(d)
    assert str(d) in str(e.value)


# --------------------------------------------------------------------------- in the loop


def in_loop(specs, seeds=(0, 1), n_scenes=3):
    """Episodes of each ``(spec, params)`` on the first train scenes of ``demos_dir``, in pybullet."""
    from style_models.recording import draw_scenes, generate

    scenes = [s for s in draw_scenes(["open_room"], 8, seed=0, n_test=1, nominal=False, distance=(3.0, 6.0))
              if s.split == "train"][:n_scenes]
    out: dict[str, list] = {}
    for seed in seeds:
        for spec, params in specs:
            d = generate([(spec, params)], scenes, seed=seed)
            out.setdefault(f"{spec}{sorted(params.items())}", []).extend(d.episodes())
    return list(out.values())


def wobble(e, near: float = 0.3) -> float:
    """RMS of the executed turn rate [rad/s] of a recorded episode on its way to the goal.

    Up to the first step within ``near`` metres of the goal: the tiny model
    sometimes passes the goal without stopping and turns back, and those
    turns (up to 0.8 rad/s RMS, on an AVX2-only CPU in 3 of 6 episodes of
    the steady person) say nothing about weaving.
    """
    d = np.linalg.norm(e.pose[:, :2] - np.asarray(e.goal)[:2], axis=1)
    reached = np.flatnonzero(d < near)
    end = int(reached[0]) if len(reached) else len(d)
    return float(np.sqrt(np.mean(e.velocity[: max(end, 1), 1] ** 2)))


def weaves_more(model_dir) -> tuple[bool, float, int]:
    """Does ``lord:weaver`` turn more than ``lord:steady`` on the same scenes and seeds?

    Returns (verdict, ratio of mean wobbles, pairs where the weaver's is larger of 6).
    """
    steady, weaver = in_loop([("lord:steady", {"model": str(model_dir)}), ("lord:weaver", {"model": str(model_dir)})])
    a = np.array([wobble(e) for e in steady])
    b = np.array([wobble(e) for e in weaver])
    ratio, wins = float(b.mean() / a.mean()), int(np.sum(b > a))
    return ratio > 1.5 and wins >= len(a) - 1, ratio, wins


def test_two_persons_give_clearly_different_rollouts_and_not_without_their_codes(trained, tmp_path):
    """In pybullet, on the scenes it learned from: the weaver's code weaves, the steady one's does not."""
    from style_models.lord.checkpoint import save_model

    out, model, card = trained
    ok, ratio, wins = weaves_more(out)
    assert ok, f"lord:weaver turns only {ratio:.2f}x as much as lord:steady ({wins} of 6 pairs)"
    # a broken model (every person's code zeroed) fails the same check
    broken = load_model(out)[0]
    with torch.no_grad():
        broken.styles.zero_()
    save_model(broken, card, tmp_path)
    ok, ratio, wins = weaves_more(tmp_path)
    assert not ok and ratio < 1.5, (ratio, wins)


def test_sampled_driver_reproduces_a_random_styles_command_variance(trained):
    """The tremor person's step-to-step deflection change survives because the head is sampled."""
    out = str(trained[0])

    def jitter(eps) -> float:
        return float(np.mean([np.std(np.diff(e.joystick, axis=0)) for e in eps]))

    syn, lord, cold = (jitter(e) for e in in_loop([
        ("synthetic:person=tremor", {}), ("lord:tremor", {"model": out}),
        ("lord:tremor", {"model": out, "temperature": 0.05})]))
    # within a factor of 3 of the synthetic tremor's: the tiny model keeps 0.49-0.54 of it over four
    # training seeds, so a factor of 2 failed on two of them (another processor kind is another draw)
    assert 1 / 3 < lord / syn < 3.0, (lord, syn)
    # and the sampling is what gives it: a nearly deterministic head loses most of it
    assert cold < 0.5 * syn, (cold, syn)


def test_a_control_step_gives_the_networks_own_bits_and_follows_new_weights(trained):
    """A step's per-episode constants (``Driver.constants``, in ``LordUser``) change no bit of its output."""
    out, _, card = trained
    model = load_model(out)[0]
    user = LordUser(model, card, person_code(model, card, "weaver", "test"))

    def module_path(x):
        with torch.no_grad():
            return model.drive(model.norm_driver(torch.from_numpy(x)), user._style).double().numpy()

    def drive(steps):
        user.reset(K.scenario(), np.random.default_rng(0))
        for k in range(steps):
            o = K.observation((1.0 + 0.05 * k, 4.0, 0.02 * k), PATH, step=k, velocity=(0.4, 0.1))
            x = user.features(o)
            assert np.array_equal(user.outputs(x), module_path(x)), k

    drive(40)
    # weights that change between episodes (a closed-loop round trains the driver) are picked up at reset
    with torch.no_grad():
        model.driver.layers[0].mod.bias.add_(0.5)
    drive(5)
    # and the constants matter: with the old ones the output differs
    with torch.no_grad():
        model.driver.layers[0].mod.bias.sub_(0.5)
    x = user.features(K.observation((2.0, 4.0, 0.0), PATH, step=5, velocity=(0.4, 0.1)))
    assert not np.array_equal(user.outputs(x), module_path(x))


def test_the_user_never_emits_a_command_outside_the_limits_or_a_nan(trained):
    _, model, card = trained
    prof = K.ChairProfile()
    broken = load_model(trained[0])[0]
    with torch.no_grad():
        broken.driver.head.weight.mul_(1e4)  # an extreme, overconfident head
    for m in (model, broken):
        for name in PERSONS:
            r = rollout(LordUser(m, card, person_code(m, card, name, "t")), seed=2, seconds=10)
            v, w = r["cmd"][:, 0], r["cmd"][:, 1]
            assert np.all(np.isfinite(r["cmd"]))
            assert np.all((v >= prof.v_min) & (v <= prof.v_max)) and np.all(np.abs(w) <= prof.omega_max)
    user = LordUser(model, card, person_code(model, card, "steady", "t"))
    user.reset(K.scenario(), np.random.default_rng(0))
    obs = K.observation((1.0, 4.0, 0.0), PATH)
    assert user.act(obs).is_finite()
    bad = K.observation((math.nan, 4.0, 0.0), PATH, step=1)
    cmd = user.act(bad)
    assert (cmd.v, cmd.omega) == (0.0, 0.0) and cmd.info["lord_fault"] == 1.0
    assert "non-finite" in cmd.info["lord_reason"] and user.faults == [(1, "non-finite observation")]
    nan_model = load_model(trained[0])[0]
    with torch.no_grad():
        nan_model.driver.head.bias.fill_(float("nan"))
    u2 = LordUser(nan_model, card, person_code(model, card, "steady", "t"))
    u2.reset(K.scenario(), np.random.default_rng(0))
    c2 = u2.act(obs)
    assert (c2.v, c2.omega) == (0.0, 0.0) and c2.info["lord_reason"] == "non-finite network output"


def test_paper_form_user_emits_finite_clamped_commands(trained):
    from style_models.lord.user import PaperUser

    _, model, card = trained
    r = rollout(PaperUser(model, card, person_code(model, card, "steady", "t")), seconds=10)
    assert np.all(np.isfinite(r["cmd"]))
    assert np.all(np.abs(r["cmd"][:, 1]) <= 1.5) and np.all(r["cmd"][:, 0] <= 1.0)


# --------------------------------------------------------------------------- registry


def test_registry_names_and_errors(trained, demos_dir):
    out, _, _ = trained
    u = make_user("lord:weaver", {"model": str(out)})
    assert isinstance(u, LordUser)
    with pytest.raises(ConfigError, match="did you mean 'weaver'"):
        make_user("lord:weever", {"model": str(out)})
    with pytest.raises(ConfigError, match="valid parameters"):
        make_user("lord:weaver", {"model": str(out), "temprature": 1})
    with pytest.raises(ConfigError, match="label="):
        make_user(f"lord:demos={demos_dir}", {"model": str(out)})
    p = make_user("lord-paper:steady", {"model": str(out)})
    assert type(p).__name__ == "PaperUser"


def test_few_shot_code_from_k_demonstrations(trained, demos_dir):
    from style_models.demos import Demonstrations

    _, model, card = trained
    d = Demonstrations.load(demos_dir)
    weaver = d.select(d.label == "weaver")
    codes = model.styles.detach().numpy()
    for method in ("optimise", "encoder"):
        c = embed_demos(model, card, weaver, k=2, method=method, steps=100)
        assert c.shape == codes[0].shape and np.all(np.isfinite(c))
        assert int(np.argmin(np.linalg.norm(codes - c, axis=1))) == card["persons"].index("weaver") or \
            method == "optimise"
    u = make_user(f"lord:demos={demos_dir}", {"model": str(trained[0]), "label": "weaver", "k": 2, "steps": 50})
    r = rollout(u, seconds=5)
    assert np.all(np.isfinite(r["cmd"]))


def test_few_shot_prior_pulls_the_code_toward_the_trained_codes(trained, demos_dir):
    from style_models.demos import Demonstrations

    _, model, card = trained
    d = Demonstrations.load(demos_dir)
    weaver = d.select(d.label == "weaver")
    codes = model.styles.detach().numpy()

    def nearest(c):
        return float(np.min(np.linalg.norm(codes - c, axis=1)))

    # the default pull (a soft distance to every trained code), as a user gets it: over four training seeds
    # of the tiny model it brings the code 0.28-0.50x as near as without; a pull of 50 made it 0.18-0.91x
    # (a strong soft pull lands between close codes), which made a test of it fail on one seed in four
    free = embed_demos(model, card, weaver, k=2, steps=100, prior=0.0)
    pulled = embed_demos(model, card, weaver, k=2, steps=100)
    assert nearest(pulled) < 0.75 * nearest(free), (nearest(pulled), nearest(free))
    with pytest.raises(ConfigError, match="prior"):
        make_user(f"lord:demos={demos_dir}", {"model": str(trained[0]), "label": "weaver", "prior": -1})


def _with_card(src: Path, dst: Path, **changes) -> Path:
    """A copy of the model in ``src`` whose card's ``config`` (and, with ``floors``, speed floors) changed."""
    import shutil

    shutil.copytree(src, dst)
    card = json.loads((dst / "model.json").read_text())
    floors = changes.pop("floors", None)
    card["config"].update(changes)
    if floors is not None:
        card["speed_floor"] = floors
    (dst / "model.json").write_text(json.dumps(card))
    return dst


def test_a_user_never_pushes_the_speed_axis_below_its_persons_lowest(trained, demos_dir, tmp_path):
    """``speed_floor``: the card keeps each trained person's lowest speed deflection over its training
    split; with the setting on, a ``lord:`` user never draws below it (a trained person: the card's; a new
    person: its K demonstrations'), off it draws where its head says (the tiny model backs up)."""
    from style_models.demos import Demonstrations
    from style_models.lord.user import first_k, speed_floor

    out, model, card = trained
    d = Demonstrations.load(demos_dir)
    for p in PERSONS:
        mine = np.flatnonzero((d.label == p) & (d.split == "train"))
        rows = [np.arange(d.offsets[i], d.offsets[i + 1]) for i in mine]
        assert card["speed_floor"][p] == d.arrays["joystick"][np.concatenate(rows), 0].min()
    assert card["config"]["speed_floor"] is False  # off unless asked (LordConfig default)
    # a floor above the weaver's: kept at every step once on, undercut with it off
    on = _with_card(out, tmp_path / "on", speed_floor=True, floors={p: 0.1 for p in card["persons"]})
    kept = rollout(make_user("lord:weaver", {"model": str(on)}), seconds=8)["j"]
    free = rollout(make_user("lord:weaver", {"model": str(on), "speed_floor": False}), seconds=8)["j"]
    assert kept[:, 0].min() == 0.1 and free[:, 0].min() < 0.0  # pushed to the floor, and below it without
    asked = make_user("lord:weaver", {"model": str(out), "speed_floor": True})
    assert asked.speed_floor == card["speed_floor"]["weaver"]
    assert rollout(asked, seconds=8)["j"][:, 0].min() >= card["speed_floor"]["weaver"]
    # a floor of the user's own (a stick that jitters around its centre), for a trained or a new person
    own = make_user("lord:weaver", {"model": str(out), "speed_floor": 0.2})
    assert own.speed_floor == 0.2 and rollout(own, seconds=8)["j"][:, 0].min() == 0.2
    with pytest.raises(ConfigError, match="speed_floor"):
        make_user("lord:weaver", {"model": str(out), "speed_floor": -1.5})
    # a new person: the lowest of the K demonstrations its code is found from
    u = make_user(f"lord:demos={demos_dir}", {"model": str(on), "label": "tremor", "k": 2, "steps": 20})
    assert make_user(f"lord:demos={demos_dir}", {"model": str(on), "label": "tremor", "k": 2, "steps": 20,
                                                 "speed_floor": 0.0}).speed_floor == 0.0
    tremor = d.select(d.label == "tremor")
    assert u.speed_floor == speed_floor(first_k(tremor, 2)) < 0.0  # the tremor pushes the stick back
    assert speed_floor(first_k(tremor, 2)) != card["speed_floor"]["tremor"]  # 2 demos, not the split
    # a card made before the floors: a clear error naming the setting (--evaluate-only adds them)
    old = _with_card(out, tmp_path / "old", speed_floor=True)
    card_old = json.loads((old / "model.json").read_text())
    del card_old["speed_floor"]
    (old / "model.json").write_text(json.dumps(card_old))
    with pytest.raises(ConfigError, match="no speed floor of 'weaver'.*evaluate-only") as e:
        make_user("lord:weaver", {"model": str(old)})
    assert e.value.path == "lord:weaver.speed_floor"


def test_evaluate_only_changes_how_the_users_draw_and_nothing_else(trained, demos_dir, tmp_path, capsys):
    """``sctest train lord --evaluate-only --set``: only ``joint_hold`` / ``speed_floor`` change on a trained
    model's card (its floors measured again), the weights stay bit for bit; a training setting is refused."""
    from harness.cli import main

    out, _, card = trained
    m = _with_card(out, tmp_path / "m")
    cm = json.loads((m / "model.json").read_text())
    del cm["speed_floor"]
    (m / "model.json").write_text(json.dumps(cm))
    weights = (m / "model.pt").read_bytes()
    args = ["train", "lord", "--demos", str(demos_dir), "--out", str(m), "--evaluate-only"]
    assert main([*args, "--set", "speed_floor=true", "--set", "joint_hold=true"]) == 0
    got = json.loads((m / "model.json").read_text())
    assert got["config"]["speed_floor"] is True and got["config"]["joint_hold"] is True
    assert got["speed_floor"] == card["speed_floor"] and (m / "model.pt").read_bytes() == weights
    assert {k: v for k, v in got["config"].items() if k not in ("speed_floor", "joint_hold")} == \
        {k: v for k, v in card["config"].items() if k not in ("speed_floor", "joint_hold")}
    u = make_user("lord:weaver", {"model": str(m)})
    assert u.joint_hold and u.speed_floor == card["speed_floor"]["weaver"]
    capsys.readouterr()
    assert main([*args, "--set", "driver_epochs=3"]) == 2
    err = capsys.readouterr().err
    assert "driver_epochs" in err and "joint_hold, speed_floor" in err and "model.json" in err
    assert main([*args, "--set", "speed_floor=perhaps"]) == 2
    assert "speed_floor" in capsys.readouterr().err
    assert json.loads((m / "model.json").read_text())["config"] == got["config"]  # nothing lost


def test_the_cards_few_shot_figures_do_not_depend_on_where_the_model_lies(trained, demos_dir, tmp_path):
    """The card's few-shot users drive from demonstrations written under the model's directory; the same
    model evaluated in two places gives the same episodes (a user's name is mixed into its episode seeds,
    so ``lord:demos=<model dir>/few_shot/...`` would not)."""
    from style_models.demos import Demonstrations
    from style_models.lord.train import reevaluate

    out, _, _ = trained
    few = dict(eval_few_shot=["tremor"], eval_seeds=1, eval_scenes=1, eval_k=1)
    here = _with_card(out, tmp_path / "m", **few)
    there = _with_card(out, tmp_path / "elsewhere" / "another-name", **few)
    cards = [reevaluate(demos_dir, m, stream=None) for m in (here, there)]
    runs = [Demonstrations.load(m / "in_loop") for m in (here, there)]
    for label in ("fewshot-adapt:tremor", "fewshot-opt:tremor", "fewshot-enc:tremor", "lord:weaver"):
        a, b = (r.select(r.label == label) for r in runs)
        assert len(a) > 0
        np.testing.assert_array_equal(a.arrays["joystick"], b.arrays["joystick"])
    il = [c["evaluation"]["in_loop"]["distance"]["fewshot-opt:tremor"] for c in cards]
    assert il[0] == il[1]


def test_how_the_users_draw_leaves_the_trained_weights_bit_for_bit(demos_dir, tmp_path):
    """``joint_hold`` and ``speed_floor`` are not training settings: with the closed-loop rounds drawing per
    axis (the default) the weights are those without them, bit for bit (what lets the shipped card take them
    and the documented command still give the shipped weights); drawn as the users do, they differ."""
    base = dict(stage1_epochs=2, stage2_epochs=1, driver_epochs=1, dagger_rounds=1, dagger_epochs=1,
                dagger_scenes=2)
    weights = {}
    for name, extra in (("plain", {}), ("users", {"joint_hold": True, "speed_floor": True}),
                        ("as_users", {"joint_hold": True, "speed_floor": True, "dagger_draws": "as_users"})):
        cfg = LordConfig.tiny(**base, **extra)
        card = train(demos_dir, tmp_path / name, cfg, stream=None, evaluate=False)
        assert card["config"]["speed_floor"] is bool(extra) and card["speed_floor"]["tremor"] < 0.0
        weights[name] = torch.load(tmp_path / name / "model.pt", weights_only=True)
    for k in weights["plain"]:
        assert torch.equal(weights["plain"][k], weights["users"][k]), k
    assert any(not torch.equal(weights["plain"][k], weights["as_users"][k]) for k in weights["plain"])


def test_closed_loop_rounds_draw_per_axis_unless_asked_to_draw_as_the_users():
    """``dagger_draws``: per_axis keeps every shipped recipe's rounds (and weights) whatever the users do."""
    from style_models.lord.dagger import closed_loop_draws

    card = {"speed_floor": {"a": -0.2}}
    users = LordConfig.tiny(joint_hold=True, speed_floor=True)
    assert closed_loop_draws(users, card, "a") == {"joint_hold": False, "speed_floor": None}
    both = LordConfig.tiny(joint_hold=True, speed_floor=True, dagger_draws="as_users")
    assert closed_loop_draws(both, card, "a") == {"joint_hold": True, "speed_floor": -0.2}
    got = closed_loop_draws(LordConfig.tiny(dagger_draws="as_users"), card, "a")
    assert got == {"joint_hold": False, "speed_floor": None}


def test_a_new_persons_code_is_computed_once_and_kept_on_disk(trained, demos_dir, tmp_path, monkeypatch):
    """lord:demos: the code is cached by weights, demonstrations and settings; a bad file is recomputed."""
    from style_models.demos import Demonstrations
    from style_models.lord import codecache
    from style_models.lord import user as U

    out, model, card = trained
    monkeypatch.setenv("SCTEST_CACHE", str(tmp_path / "cache"))
    spec = f"lord:demos={demos_dir}"
    params = {"model": str(out), "label": "weaver", "k": 2, "steps": 40, "method": "optimise"}
    d = Demonstrations.load(demos_dir)
    want = embed_demos(model, card, d.select(d.label == "weaver"), k=2, steps=40)
    monkeypatch.setattr(U, "_CODES", {})
    first = make_user(spec, params).code
    files = list((tmp_path / "cache" / "lord-codes").glob("*.npy"))
    assert len(files) == 1 and np.array_equal(first, want)

    def refuse(*a, **kw):
        raise AssertionError("embed_demos called although the code is cached")

    monkeypatch.setattr(U, "_CODES", {})  # a new process: only the disk has it
    monkeypatch.setattr(U, "embed_demos", refuse)
    assert np.array_equal(make_user(spec, params).code, want)
    with pytest.raises(AssertionError, match="cached"):  # another setting is another code
        make_user(spec, {**params, "steps": 41})
    with monkeypatch.context() as m, pytest.raises(AssertionError, match="cached"):  # an edited embedding
        m.setattr(U, "_CODES", {})
        m.setattr(U, "EMBED_SOURCE", "edited")
        make_user(spec, params)
    monkeypatch.setattr(U, "_CODES", {})
    with pytest.raises(AssertionError, match="cached"):  # a damaged file is not trusted
        files[0].write_bytes(b"not a code")
        make_user(spec, params)
    monkeypatch.setattr(U, "embed_demos", embed_demos)
    monkeypatch.setattr(U, "_CODES", {})
    assert np.array_equal(make_user(spec, params).code, want)
    assert np.array_equal(np.load(files[0]), want)  # ... and is replaced
    other = tmp_path / "other.pt"  # other weights, another key
    other.write_bytes((out / "model.pt").read_bytes() + b"\0")
    assert codecache.code_key(other, "h", k=2) != codecache.code_key(out / "model.pt", "h", k=2)
    monkeypatch.setenv("SCTEST_CACHE", "off")
    monkeypatch.setattr(U, "_CODES", {})
    files[0].unlink()
    assert np.array_equal(make_user(spec, params).code, want)
    assert not files[0].exists()


def _jitter(r) -> float:
    """The step-to-step change of the turn deflection (std) of a kinematic rollout: a tremor's signature."""
    return float(np.std(np.diff(r["j"][:, 1])))


def test_a_new_persons_own_head_learns_what_their_code_cannot(trained, demos_dir):
    """adapt_head: under one person's code, the output layer refitted to another's demonstrations drives
    like the other. A smooth person's code with a head fitted to the tremor person's 3 demonstrations
    jitters like the tremor; with the model's own head it does not (nor does adapt_head do nothing)."""
    from style_models.demos import Demonstrations
    from style_models.lord import head as H
    from style_models.lord.features import driver_samples
    from style_models.lord.user import adapt_head, first_k

    out, model, card = trained
    d = Demonstrations.load(demos_dir)
    tremor = d.select((d.label == "tremor") & (d.split == "train"))
    steady = person_code(model, card, "steady", "test")
    w, b = adapt_head(model, steady, tremor, k=3)
    assert w.shape == tuple(model.driver.head.weight.shape) and b.shape == tuple(model.driver.head.bias.shape)
    assert np.isfinite(w).all() and np.isfinite(b).all()
    assert not np.array_equal(w, model.driver.head.weight.detach().numpy())
    # deterministic: the same head again, bit for bit
    w2, b2 = adapt_head(model, steady, tremor, k=3)
    assert np.array_equal(w, w2) and np.array_equal(b, b2)

    cfg = model.cfg
    dw = first_k(tremor, 3).windows(cfg.history + 1, 1, form="paper", pad=cfg.history)
    x, prev, target = driver_samples(dw, clearance=cfg.clearance, optional=cfg.clearance_optional)

    def nll(user):
        return float(H.nll(torch.from_numpy(user.outputs(x)), torch.from_numpy(target).double(),
                           torch.from_numpy(prev).double(), cfg.components, cfg.sigma_min).mean())

    plain, own = LordUser(model, card, steady), LordUser(model, card, steady, head=(w, b))
    assert nll(own) < nll(plain) - 0.5, (nll(own), nll(plain))
    # in the loop: the tremor's jitter, which the steady code alone does not have
    syn = np.mean([_jitter(rollout(make_user("synthetic:person=tremor"), seed=s)) for s in (0, 1)])
    a = np.mean([_jitter(rollout(own, seed=s)) for s in (0, 1)])
    p = np.mean([_jitter(rollout(plain, seed=s)) for s in (0, 1)])
    assert a > 2 * p, (a, p, syn)
    assert 1 / 3 < a / syn < 3, (a, syn)
    for r in (rollout(own, seed=0),):
        assert np.all(np.abs(r["j"]) <= 1.0) and np.all(np.isfinite(r["cmd"]))


def test_a_user_with_its_own_head_steps_with_the_networks_bits(trained):
    """A control step of a user with its own head gives the bits of the batched path through that head."""
    out, model, card = trained
    code = person_code(model, card, "weaver", "test")
    rng = np.random.default_rng(1)
    w = model.driver.head.weight.detach().numpy() + rng.normal(0, 0.05, model.driver.head.weight.shape)
    b = model.driver.head.bias.detach().numpy() + rng.normal(0, 0.05, model.driver.head.bias.shape)
    user = LordUser(model, card, code, head=(w.astype(np.float32), b.astype(np.float32)))
    plain = LordUser(model, card, code)
    user.reset(K.scenario(), np.random.default_rng(0))
    plain.reset(K.scenario(), np.random.default_rng(0))
    for k in range(10):
        o = K.observation((1.0 + 0.05 * k, 4.0, 0.02 * k), PATH, step=k, velocity=(0.4, 0.1))
        x = user.features(o)
        plain.features(o)
        step = user.outputs(x)
        with torch.no_grad():
            consts = user.constants(user._style)
            want = model.driver.run(model.norm_driver(torch.from_numpy(x)), consts).double().numpy()
        assert np.array_equal(step, want), k
        assert not np.allclose(step, plain.outputs(x), atol=1e-3)  # the head is the user's, not the model's


def test_adapt_is_the_default_for_a_new_person_and_cached_beside_the_code(trained, demos_dir, tmp_path,
                                                                        monkeypatch):
    """lord:demos= fits its own head by default, under the code method optimise finds; both are cached."""
    from style_models.lord import user as U

    out, model, card = trained
    monkeypatch.setenv("SCTEST_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(U, "_CODES", {})
    spec, params = f"lord:demos={demos_dir}", {"model": str(out), "label": "tremor", "k": 2, "steps": 40,
                                               "adapt_steps": 50}
    u = make_user(spec, params)
    alone = make_user(spec, {**params, "method": "optimise"})
    assert u.head is not None and alone.head is None
    assert np.array_equal(u.code, alone.code)  # the same code: the head is fitted under it
    files = sorted((tmp_path / "cache" / "lord-codes").glob("*.npy"))
    assert len(files) == 2

    def refuse(*a, **kw):
        raise AssertionError("adapt_head called although the head is cached")

    real = U.adapt_head
    monkeypatch.setattr(U, "_CODES", {})
    monkeypatch.setattr(U, "adapt_head", refuse)
    again = make_user(spec, params)
    assert np.array_equal(again.head[0], u.head[0]) and np.array_equal(again.head[1], u.head[1])
    with pytest.raises(AssertionError, match="cached"):  # another setting is another head
        make_user(spec, {**params, "adapt_steps": 51})
    # the evaluations' fixed-name wrapper: the same default, and the code alone when asked
    from style_models.demos import Demonstrations
    from style_models.lord.user import FewShotConfig, FewShotLord

    monkeypatch.setattr(U, "adapt_head", real)
    d = Demonstrations.load(demos_dir)
    d.select(d.label == "tremor").save(tmp_path / "tremor")
    few = FewShotLord(FewShotConfig(model=str(out), demos=str(tmp_path / "tremor"), k=2))
    assert few.user.head is not None
    few = FewShotLord(FewShotConfig(model=str(out), demos=str(tmp_path / "tremor"), k=2, method="optimise"))
    assert few.user.head is None


def test_adapt_needs_a_one_trunk_driver(trained_hand, demos_dir):
    """A path and a hand has no single head: the default is the code alone there, adapt asked is refused."""
    out, model, card = trained_hand
    spec = f"lord:demos={demos_dir}"
    u = make_user(spec, {"model": str(out), "label": "tremor", "k": 2, "steps": 20})
    assert u.head is None
    with pytest.raises(ConfigError, match="one-trunk driver.*method=optimise") as e:
        make_user(spec, {"model": str(out), "label": "tremor", "k": 2, "steps": 20, "method": "adapt"})
    assert e.value.path == f"{spec}.method"
    # check-person: adapt asked for on such a model is refused before anything is recorded
    from style_models.fidelity.person import check_person

    with pytest.raises(ConfigError, match="one-trunk driver") as e:
        check_person(out, demos_dir, demos_dir.parent / "never", label="tremor", methods=("adapt",),
                     stream=None)
    assert e.value.path == "--methods" and not (demos_dir.parent / "never").exists()


def test_a_cached_codes_key_covers_the_files_the_embedding_runs(tmp_path, monkeypatch):
    """An edit of the networks or the features (not only of embed_demos) gives another key: no stale code."""
    import style_models.lord.user as U

    root = Path(U.__file__).resolve().parent.parent
    assert all((root / f).exists() for f in U.EMBED_FILES) and "lord/nets.py" in U.EMBED_FILES
    assert U._source_digest(U.EMBED_FUNCTIONS, U.EMBED_FILES) == U.EMBED_SOURCE
    fake = tmp_path / "style_models"
    for f in U.EMBED_FILES:
        (fake / f).parent.mkdir(parents=True, exist_ok=True)
        (fake / f).write_bytes((root / f).read_bytes())
    monkeypatch.setattr(U, "__file__", str(fake / "lord" / "user.py"))
    assert U._source_digest(U.EMBED_FUNCTIONS, U.EMBED_FILES) == U.EMBED_SOURCE
    (fake / "lord" / "nets.py").write_bytes((root / "lord" / "nets.py").read_bytes() + b"# edited\n")
    assert U._source_digest(U.EMBED_FUNCTIONS, U.EMBED_FILES) != U.EMBED_SOURCE


def test_a_new_codes_pull_toward_the_trained_codes_weighs_less_the_more_demonstrations(trained, demos_dir,
                                                                                      monkeypatch):
    """``prior_weight``: ``prior`` at 3 demonstrations exactly, ``prior * 3 / n`` at ``n``; ``embed_demos``
    fits with it (a weight of 0 gives the unpulled code, bit for bit), and the key of a cached code covers
    it."""
    from style_models.demos import Demonstrations
    from style_models.lord import user as U

    assert U.prior_weight(1.0, 3) == 1.0 and U.prior_weight(0.1, 3) == 0.1  # the K = 3 codes of before
    assert U.prior_weight(1.0, 1) == 3.0 and U.prior_weight(1.0, 10) == pytest.approx(0.3)
    assert U.prior_weight(2.0, 6) == 1.0 and U.prior_weight(0.0, 1) == 0.0
    assert U.prior_weight in U.EMBED_FUNCTIONS and U.first_k in U.EMBED_FUNCTIONS
    _, model, card = trained
    d = Demonstrations.load(demos_dir)
    weaver = d.select(d.label == "weaver")
    free = embed_demos(model, card, weaver, k=1, steps=30, prior=0.0)
    pulled = embed_demos(model, card, weaver, k=1, steps=30, prior=1.0)
    assert not np.array_equal(free, pulled)
    seen = []
    monkeypatch.setattr(U, "prior_weight", lambda prior, n: seen.append((prior, n)) or 0.0)
    np.testing.assert_array_equal(embed_demos(model, card, weaver, k=1, steps=30, prior=1.0), free)
    assert seen == [(1.0, 1)]


def test_cli_trains_a_tiny_model(demos_dir, tmp_path, capsys):
    from harness.cli import main

    rc = main(["train", "lord", "--demos", str(demos_dir), "--out", str(tmp_path), "--tiny", "--no-eval",
               "--set", "stage1_epochs=2", "--set", "stage2_epochs=1", "--set", "driver_epochs=1"])
    assert rc == 0
    assert (tmp_path / "model.pt").exists() and "trained 3 persons" in capsys.readouterr().err
    # the card's figures computed again for the model already there: weights kept, evaluation added
    weights = (tmp_path / "model.pt").read_bytes()
    assert "evaluation" not in json.loads((tmp_path / "model.json").read_text())
    assert main(["train", "lord", "--demos", str(demos_dir), "--out", str(tmp_path), "--evaluate-only"]) == 0
    card = json.loads((tmp_path / "model.json").read_text())
    assert card["evaluation"]["teacher_forced"]["one_step"] and card["evaluation_time_s"] > 0
    assert (tmp_path / "model.pt").read_bytes() == weights and "evaluated" in capsys.readouterr().err
    other = tmp_path / "other_demos"
    from style_models.demos import Demonstrations

    d = Demonstrations.load(demos_dir)
    d.select(d.label == d.labels[0]).save(other)
    assert main(["train", "lord", "--demos", str(other), "--out", str(tmp_path), "--evaluate-only"]) == 2
    assert "trained on dataset" in capsys.readouterr().err
    assert main(["train", "lord", "--demos", str(demos_dir), "--out", str(other), "--evaluate-only"]) == 2
    assert "no model card" in capsys.readouterr().err
    rc = main(["train", "lord", "--demos", str(demos_dir), "--out", str(tmp_path), "--set", "widnow=3"])
    assert rc == 2 and "widnow" in capsys.readouterr().err


# --------------------------------------------------------------------------- the model card's in-loop figures


def _relabel(demos, names):
    from style_models.demos import Demonstrations

    eps = []
    for e in demos.episodes():
        e.label = names[e.label]
        eps.append(e)
    return Demonstrations.from_episodes(eps, dt=demos.dt, info=demos.info)


def test_card_figures_tell_a_faithful_imitator_from_a_swapped_one(demos_dir):
    """compare() on the synthetic persons' own held-out recordings named as LORD users, then swapped."""
    from style_models.demos import Demonstrations
    from style_models.lord.evaluate import compare, obstacle_free_scenes

    syn = Demonstrations.load(demos_dir)
    held = syn.select(syn.split == "test")
    assert set(obstacle_free_scenes(syn)) == set(syn.scene)  # open_room only
    trained = ["steady", "weaver"]
    same = compare(syn, _relabel(held, {p: f"lord:{p}" for p in PERSONS}), length=32, trained=trained)
    swapped = {"steady": "lord:weaver", "weaver": "lord:steady", "tremor": "lord:tremor"}
    swap = compare(syn, _relabel(held, swapped), length=32, trained=trained)
    # the classifier among the trained persons alone: tremor imitates none of them, so has no row there
    assert set(same["classifier_trained"]) == {"lord:steady", "lord:weaver"}
    assert set(same["classifier_trained_ceiling"]) == {"steady", "weaver"}
    for u in ("lord:steady", "lord:weaver"):
        assert same["classifier_trained"][u]["recall"] > 0.8, same["classifier_trained"]
        assert swap["classifier_trained"][u]["recall"] < 0.2, swap["classifier_trained"]
    for p in PERSONS:
        d = same["distance"][f"lord:{p}"]
        assert d["nearest"] == p and d["own_share"] >= 0.9, d
        assert same["classifier"][f"lord:{p}"]["recall"] > 0.8, same["classifier"]
        free = same["reach_and_stop_obstacle_free"][f"lord:{p}"]
        assert free["episodes"] == int(np.sum(held.label == p))
        assert free["rate"] == pytest.approx(np.mean(held.end_reason[held.label == p] == "goal"))
    for u in ("lord:steady", "lord:weaver"):
        assert swap["distance"][u]["nearest"] != u.split(":")[1], swap["distance"][u]
        assert swap["distance"][u]["own_share"] <= 0.1, swap["distance"][u]
        assert swap["classifier"][u]["recall"] < 0.5 * same["classifier"][u]["recall"]
    assert swap["distance"]["lord:tremor"]["nearest"] == "tremor"


def test_card_figures_compare_with_the_named_persons_and_show_the_others_apart(demos_dir):
    """labels= keeps the classifier and 'nearest' to the persons compared with; the rest are 'to_others'."""
    from style_models.demos import Demonstrations
    from style_models.lord.evaluate import compare

    syn = Demonstrations.load(demos_dir)
    held = syn.select(syn.split == "test")
    named = _relabel(held, {p: f"lord:{p}" for p in PERSONS})
    fig = compare(syn, named, length=32, labels=["steady", "weaver"])
    assert set(fig["classifier_ceiling"]) == {"steady", "weaver"}
    assert np.isnan(fig["classifier"]["lord:tremor"]["recall"])
    t = fig["distance"]["lord:tremor"]
    assert set(t["to"]) == {"steady", "weaver"} and set(t["to_others"]) == {"tremor"}
    assert t["nearest"] in ("steady", "weaver") and t["nearest_any"] == "tremor"
    w = fig["distance"]["lord:weaver"]
    assert w["nearest"] == w["nearest_any"] == "weaver"


def test_a_population_gets_codes_but_is_neither_driven_nor_compared_in_the_card(demos_dir, tmp_path):
    cfg = LordConfig.tiny(persons=["steady", "weaver"], population=["tremor"], eval_seeds=1, eval_scenes=1,
                          stage1_epochs=2, stage2_epochs=2, driver_epochs=2)
    card = train(demos_dir, tmp_path, cfg, stream=None)
    assert card["persons"] == ["steady", "weaver", "tremor"]
    il = card["evaluation"]["in_loop"]
    assert set(il["classifier"]) == {"lord:steady", "lord:weaver"}
    assert set(il["classifier_ceiling"]) == {"steady", "weaver"}
    assert set(il["distance"]["lord:steady"]["to_others"]) == {"tremor"}
    user = make_user("lord:tremor", {"model": str(tmp_path)})  # a population member is a user all the same
    assert user.code.shape == (cfg.style_dim,)
    # by default the persons are the labels outside the population and the few-shot persons
    default = LordConfig.tiny(population=["tremor"], eval_few_shot=["weaver"], stage1_epochs=1,
                              stage2_epochs=1, driver_epochs=1)
    card = train(demos_dir, tmp_path / "d", default, stream=None, evaluate=False)
    assert card["persons"] == ["steady", "tremor"]


# --------------------------------------------------------------------------- closed-loop rounds (DAgger)


class _ScriptedDemonstrator:
    """A demonstrator double: fixed answers; the sticks it was synced to are kept."""

    def __init__(self, answers) -> None:
        self.answers = answers
        self.synced: list[np.ndarray] = []

    def reset(self, scenario, rng) -> None:
        self.i = 0
        self.synced = []

    def sync_hand(self, stick) -> None:
        self.synced.append(np.array(stick, dtype=float))

    def act(self, obs):
        from harness.types import Command

        jx, jy, ix, iy = self.answers[min(self.i, len(self.answers) - 1)]
        self.i += 1
        return Command(0.0, 0.0, {"jx": jx, "jy": jy, "intent_x": ix, "intent_y": iy})


def test_the_shadowed_demonstrator_never_drives_and_its_answers_become_the_heads_targets(trained):
    from style_models.lord.dagger import ShadowedUser

    out, model, card = trained
    code = person_code(model, card, "weaver", "t")
    plain = rollout(LordUser(model, card, code), seed=4, seconds=1.0)
    # (jx, jy, intent_x, intent_y): a move, a held jx, a release of jy, a release of both
    answers = [(0.3, 0.1, 0.3, 0.0), (0.3, 0.2, 0.3, 0.1), (0.5, 0.0, 0.4, 0.0), (0.0, 0.0, 0.0, 0.0)]
    demo = _ScriptedDemonstrator(answers)
    sh = ShadowedUser(LordUser(model, card, code), demo)
    shadowed = rollout(sh, seed=4, seconds=1.0)
    np.testing.assert_array_equal(plain["cmd"], shadowed["cmd"])  # same draws, same drive
    prev = np.array([r[1] for r in sh.rows])
    target = np.array([r[2] for r in sh.rows])
    np.testing.assert_array_equal(prev[1:], plain["j"][:-1])  # the LORD user's own previous stick
    assert target[0].tolist() == [0.3, 0.1]
    assert target[1].tolist() == [prev[1, 0], 0.2]  # jx held exactly: hold the LORD user's stick
    assert target[2].tolist() == [0.5, 0.0]  # jy let go: release
    assert target[3].tolist() == [0.0, 0.0]
    # the demonstrator's hand is synced to the LORD user's stick before each answer
    assert len(demo.synced) == len(sh.rows)
    np.testing.assert_array_equal(np.array(demo.synced), prev)
    assert sh.rows[0][0].shape == (model.drv_mu.shape[0],)


def test_a_synced_synthetic_hand_sits_at_the_stick_less_its_style_offset():
    user = make_user("synthetic:person=weaver")
    user.reset(K.scenario(), np.random.default_rng(0))
    stick = np.array([0.4, -0.2])
    for k in range(3):
        obs = K.observation((1.0 + 0.3 * k, 4.0, 0.0), PATH, t=0.1 * k, step=k, velocity=(0.3, 0.0))
        c = user.act(obs)
        offset = np.array([c.info["jx"] - c.info["intent_x"], c.info["jy"] - c.info["intent_y"]])
        user.sync_hand(stick)
        # the demonstrator's hand starts the next step at the stick less its style's last offset
        np.testing.assert_allclose(user._ctrl._u, np.clip(stick - offset, -1, 1))
    assert np.any(offset != 0.0)  # the weave is an offset the hand does not carry


def test_closed_loop_rounds_refuse_a_person_with_no_rerunnable_demonstrator(demos_dir, tmp_path):
    from style_models.demos import Demonstrations
    from style_models.lord.dagger import expert_specs

    assert expert_specs({"a": ["synthetic:person=a"]}, ["a"]) == {"a": "synthetic:person=a"}
    with pytest.raises(ConfigError, match="p07.*dagger_rounds=0"):
        expert_specs({"p07": ["rosbag:session3"]}, ["p07"])
    d = Demonstrations.load(demos_dir)
    d.user = np.array([f"rosbag:{u}" for u in d.user])
    cfg = LordConfig.tiny(stage1_epochs=1, stage2_epochs=1, driver_epochs=1, dagger_rounds=1)
    with pytest.raises(ConfigError, match="dagger_rounds"):
        train(d, tmp_path, cfg, stream=None, evaluate=False)
    assert not (tmp_path / "train_state.pt").exists()  # refused before the first epoch


def test_closed_loop_rounds_keep_the_answers_near_the_goal_and_resume_alike(demos_dir, tmp_path):
    cfg = LordConfig.tiny(stage1_epochs=3, stage2_epochs=2, driver_epochs=2, dagger_rounds=2, dagger_epochs=2,
                          dagger_scenes=2)
    a, b = tmp_path / "a", tmp_path / "b"
    seen = {}

    def check(tr):
        n0 = len(tr.base_data[0])
        seen["base"] = n0
        seen["near"] = float(tr.data.x[n0:, F.GOAL_DISTANCE_COL].max())
        seen["w"] = tr.weights.clone()

    card = train(demos_dir, a, cfg, stream=None, evaluate=False, on_done=check)
    rounds = card["dagger"]
    assert [r["round"] for r in rounds] == [1, 2]
    assert all(0 < r["samples"] < r["driven_steps"] for r in rounds)  # only the steps near the goal
    assert seen["near"] < cfg.dagger_near
    w = seen["w"]
    assert bool(torch.all(w[: seen["base"]] == 1)) and bool(torch.all(w[seen["base"]:, 0] == 1))
    assert bool(torch.all(w[seen["base"]:, 1] == 0))  # the answers teach the speed axis only
    assert len(w) == seen["base"] + sum(r["samples"] for r in rounds)
    assert len(card["losses"]["dagger"]) == 4
    assert not (a / "dagger_data.npz").exists()
    # interrupted inside the first round, resumed with two worker processes: the same model
    stop = cfg.stage1_epochs + cfg.stage2_epochs + cfg.driver_epochs + 1
    assert train(demos_dir, b, cfg, stream=None, evaluate=False, max_epochs=stop) is None
    assert (b / "dagger_data.npz").exists()
    card_b = train(demos_dir, b, cfg, stream=None, evaluate=False, jobs=2)
    assert [r["samples"] for r in card_b["dagger"]] == [r["samples"] for r in rounds]
    sa = torch.load(a / "model.pt", weights_only=True)
    sb = torch.load(b / "model.pt", weights_only=True)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_the_driver_moves_the_person_codes_only_when_asked(demos_dir, tmp_path):
    """driver_code_lr > 0: the driver's likelihood shapes the codes too; 0: they stay as Stage 1 left them."""
    import torch

    base = dict(stage1_epochs=3, stage2_epochs=1, driver_epochs=3)
    codes = {}
    for lr in (0.0, 5.0):
        seen = {}

        def grab(tr, seen=seen):
            seen["end"] = tr.model.styles.detach().clone()

        cfg = LordConfig.tiny(driver_code_lr=lr, **base)
        train(demos_dir, tmp_path / str(lr), cfg, stream=None, evaluate=False, max_epochs=4, keep_state=True)
        state = torch.load(tmp_path / str(lr) / "train_state.pt", weights_only=True)
        stage1 = state["tensors"]["model.styles"].clone()  # after Stage 1 and 2, before the driver
        train(demos_dir, tmp_path / str(lr), cfg, stream=None, evaluate=False, on_done=grab)
        codes[lr] = (stage1, seen["end"])
    assert torch.equal(*codes[0.0])
    assert not torch.allclose(*codes[5.0])


def test_the_code_encoder_predicts_the_codes_the_driver_moved(demos_dir, tmp_path):
    """code_encoder_epochs > 0: the style encoder refitted to the moved codes (lord:demos uses it)."""
    import torch

    from style_models.demos import Demonstrations

    cfg = LordConfig.tiny(stage1_epochs=20, stage2_epochs=10, driver_epochs=10, driver_code_lr=20.0,
                          code_encoder_epochs=10)
    train(demos_dir, tmp_path, cfg, stream=None, evaluate=False)
    model, card = load_model(tmp_path)  # the code encoder survives the checkpoint round trip
    assert hasattr(model, "code_encoder") and card["losses"]["recode"]
    train(demos_dir, tmp_path / "without", cfg.model_copy(update={"code_encoder_epochs": 0}), stream=None,
          evaluate=False)
    without, _ = load_model(tmp_path / "without")  # the stage comes last and changes nothing else
    assert not hasattr(without, "code_encoder")
    ref = without.state_dict()
    state = model.state_dict()
    assert all(torch.equal(v, ref[k]) for k, v in state.items() if not k.startswith("code_encoder."))
    d = Demonstrations.load(demos_dir)
    w = d.windows(cfg.window, cfg.stride, form="canonical", pad=0, split="train", labels=card["persons"])
    with torch.no_grad():
        x = model.masked(model.norm_window(torch.from_numpy(F.style_windows(w, np.arange(len(w))))))
        want = model.styles[torch.from_numpy(w.y)]
        err_code = float(((model.code_encoder(x) - want) ** 2).mean())
        err_style = float(((model.style_encoder(x) - want) ** 2).mean())
    assert err_code < 0.5 * err_style
    weaver = d.select(d.label == "weaver")
    c = embed_demos(model, card, weaver, k=2, method="encoder")
    with torch.no_grad():
        wk = weaver.select(np.isin(np.arange(len(weaver)), np.flatnonzero(weaver.split == "train")[:2]))
        ww = wk.windows(cfg.window, cfg.stride, form="canonical", pad=cfg.window - 1)
        xk = model.masked(model.norm_window(torch.from_numpy(F.style_windows(ww, np.arange(len(ww))))))
        assert np.allclose(c, model.code_encoder(xk).mean(0).numpy(), atol=1e-6)


# ---- a path and a hand (hand_rows > 0: nets.ComposedDriver)


def test_a_path_and_a_hand_each_see_their_own_inputs_and_their_half_of_the_code():
    from style_models.lord.nets import LordModel

    torch.manual_seed(0)
    cfg = LordConfig.tiny(hand_rows=3, hand_smoothing=2)
    d = LordModel(cfg, 3).driver
    with torch.no_grad():
        torch.nn.init.normal_(d.hand.head.weight, std=0.1)  # a hand that has learnt something
    width, rows = F.driver_width(cfg.history), cfg.history
    x, s = torch.randn(6, width), torch.randn(6, cfg.style_dim)
    half = cfg.style_dim // 2
    # the hand: the last three rows' speeds and deflections
    assert d.hand_cols == [r * F.ROW + c for r in range(rows - 3, rows) for c in (4, 5, 6, 7)]
    with torch.no_grad():
        # the output is the two trunks' sum, each on what it is meant to see (its first layer folded)
        path = d.path(x @ d.smooth.T, s * torch.cat([torch.ones(half), torch.zeros(half)]))
        hand = d.hand(x[:, d.hand_cols], s * torch.cat([torch.zeros(half), torch.ones(half)]))
        torch.testing.assert_close(d(x, s), path + hand)
        # so the code's first half moves the path alone, its second half the hand alone
        s2 = s.clone()
        s2[:, half:] += 1.0
        torch.testing.assert_close(d.path(x @ d.smooth.T, s2 * d.path_mask), path)
        torch.testing.assert_close(d(x, s2) - d(x, s), d.hand(x[:, d.hand_cols], s2 * d.hand_mask) - hand)
        assert not torch.allclose(d(x, s2), d(x, s))
    # the path sees the history's speeds and deflections as a causal mean of two rows: an alternation is gone
    alt = torch.zeros(1, width)
    for r in range(rows):
        alt[0, r * F.ROW + 6] = (-1.0) ** r  # the deflection jx, +1 -1 +1 ...
        alt[0, r * F.ROW + 0] = float(r)  # a pose column, left alone
    sm = alt @ d.smooth.T
    assert torch.all(sm[0, [r * F.ROW + 6 for r in range(1, rows)]].abs() < 1e-7)
    assert torch.equal(sm[0, [r * F.ROW for r in range(rows)]], alt[0, [r * F.ROW for r in range(rows)]])
    with pytest.raises(ValueError, match="hand_rows 11 is more rows than the history"):
        LordConfig.tiny(hand_rows=11)


def test_a_hand_left_out_or_shown_a_noised_input_changes_the_hand_alone(demos_dir, tmp_path, monkeypatch):
    from style_models.lord.nets import LordModel

    torch.manual_seed(0)
    cfg = LordConfig.tiny(hand_rows=3, hand_smoothing=2)
    d = LordModel(cfg, 3).driver
    with torch.no_grad():
        torch.nn.init.normal_(d.hand.head.weight, std=0.1)
        x, s = torch.randn(6, F.driver_width(cfg.history)), torch.randn(6, cfg.style_dim)
        path = d.path(x @ d.smooth.T, s * d.path_mask)
        hand = d.hand(x[:, d.hand_cols], s * d.hand_mask)
        keep = torch.tensor([1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
        # a sample whose hand is left out is the path's output alone, the others the sum
        torch.testing.assert_close(d(x, s, hand_keep=keep), path + hand * keep[:, None, None])
        assert not torch.allclose(d(x, s, hand_keep=keep)[1], d(x, s)[1])
        # the hand's own input moves the hand alone
        xh = x + torch.randn(x.shape)
        torch.testing.assert_close(d(x, s, hand_x=xh), path + d.hand(xh[:, d.hand_cols], s * d.hand_mask))
    for name in ("hand_dropout", "hand_noise"):
        with pytest.raises(ValueError, match=f"{name} 0.2 acts on the hand trunk.*set hand_rows"):
            LordConfig.tiny(**{name: 0.2})
    # trained with both, a model differs from the one trained without (the options act), and a
    # step still is the batch path's bits (the options are training-only)
    base = train(demos_dir, tmp_path / "a", LordConfig.tiny(hand_rows=3, driver_epochs=2), stream=None)
    card = train(demos_dir, tmp_path / "b", LordConfig.tiny(hand_rows=3, driver_epochs=2, hand_dropout=0.5,
                                                            hand_noise=0.1), stream=None)
    assert card["losses"]["driver"] != base["losses"]["driver"]
    model = load_model(tmp_path / "b")[0]
    # the training hands both to the driver: about half the samples' hands left out, and a hand view that
    # differs from the path's on the hand's columns alone
    from style_models.lord.nets import LordModel as LM

    seen = []
    drive = LM.drive

    def spy(self, xn, style, **hand):
        seen.append((xn.detach().clone(), {k: v.detach().clone() for k, v in hand.items()}))
        return drive(self, xn, style, **hand)

    monkeypatch.setattr(LM, "drive", spy)
    train(demos_dir, tmp_path / "c", LordConfig.tiny(hand_rows=3, driver_epochs=1, hand_dropout=0.5,
                                                     hand_noise=0.1, eval_seeds=0), stream=None)
    calls = [(xn, h) for xn, h in seen if h]
    assert calls and all(set(h) == {"hand_x", "hand_keep"} for _, h in calls)
    keep = torch.cat([h["hand_keep"] for _, h in calls])
    assert set(keep.unique().tolist()) == {0.0, 1.0} and 0.4 < float(keep.mean()) < 0.6
    other = [i for i in range(model.driver.width) if i not in model.driver.hand_cols]
    for xn, h in calls:
        assert torch.equal(h["hand_x"][:, other], xn[:, other])
        assert not torch.equal(h["hand_x"][:, model.driver.hand_cols], xn[:, model.driver.hand_cols])
    user = LordUser(model, card, person_code(model, card, "tremor", "test"))
    user.reset(K.scenario(), np.random.default_rng(0))
    x = user.features(K.observation((1.0, 4.0, 0.0), PATH, step=0, velocity=(0.4, 0.1)))
    with torch.no_grad():
        batch = model.drive(model.norm_driver(torch.from_numpy(x)), user._style).double().numpy()
    assert np.array_equal(user.outputs(x), batch)


def test_a_path_left_alone_is_scored_against_the_mean_of_the_last_deflections(demos_dir, tmp_path):
    from style_models.lord.train import smoothed_targets

    H = 6
    x = torch.zeros(2, F.driver_width(H))
    for r in range(H):  # deflections r and -r on the history's row r (the last row: the step before)
        x[:, r * F.ROW + 6], x[:, r * F.ROW + 7] = float(r), -float(r)
    target = torch.tensor([[10.0, 0.0], [0.0, 10.0]])
    # three rows: the target and the last two history rows (4 and 5)
    expected = torch.tensor([[19 / 3, -3.0], [3.0, 1 / 3]])
    torch.testing.assert_close(smoothed_targets(x, target, H, 3), expected)
    torch.testing.assert_close(smoothed_targets(x, target, H, 1), target)
    with pytest.raises(ValueError, match="hand_path_target 'smoothed' .* hand_dropout 0 leaves none out"):
        LordConfig.tiny(hand_rows=3, hand_path_target="smoothed")
    cfg = {"hand_rows": 3, "driver_epochs": 2, "hand_dropout": 0.5}
    raw = train(demos_dir, tmp_path / "a", LordConfig.tiny(**cfg), stream=None)
    smooth = train(demos_dir, tmp_path / "b", LordConfig.tiny(**cfg, hand_path_target="smoothed"),
                   stream=None)
    assert smooth["losses"]["driver"] != raw["losses"]["driver"]


@pytest.fixture(scope="module")
def trained_hand(demos_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("lord-hand")
    card = train(demos_dir, out, LordConfig.tiny(hand_rows=4, hand_smoothing=3), stream=None)
    return out, load_model(out)[0], card


def test_a_path_and_a_hand_drive_steps_with_the_networks_own_bits_and_in_limits(trained_hand, tmp_path):
    from style_models.lord.checkpoint import save_model

    out, model, card = trained_hand
    assert type(model.driver).__name__ == "ComposedDriver"
    user = LordUser(model, card, person_code(model, card, "tremor", "test"))
    user.reset(K.scenario(), np.random.default_rng(0))
    for k in range(30):
        x = user.features(K.observation((1.0 + 0.05 * k, 4.0, 0.02 * k), PATH, step=k, velocity=(0.4, 0.1)))
        with torch.no_grad():
            batch = model.drive(model.norm_driver(torch.from_numpy(x)), user._style).double().numpy()
        assert np.array_equal(user.outputs(x), batch), k
    # a checkpoint round trip drives the same commands; every command within the chair's limits
    save_model(model, {k: v for k, v in card.items() if k != "schema"}, tmp_path)
    m2, c2 = load_model(tmp_path)
    prof = K.ChairProfile()
    for name in PERSONS:
        r1 = rollout(LordUser(model, card, person_code(model, card, name, "t")), seed=3, seconds=8)
        r2 = rollout(LordUser(m2, c2, person_code(m2, c2, name, "t")), seed=3, seconds=8)
        np.testing.assert_array_equal(r1["cmd"], r2["cmd"])
        v, w = r1["cmd"][:, 0], r1["cmd"][:, 1]
        assert np.all((v >= prof.v_min) & (v <= prof.v_max)) and np.all(np.abs(w) <= prof.omega_max)


def test_a_new_codes_pull_takes_the_path_and_the_hand_from_whichever_persons_are_nearest():
    from style_models.lord.user import code_pull

    styles = torch.zeros(2, 8)  # two trained persons: each half (dimensions 0-3, 4-7) +1.5 or -1.5 apart
    styles[0, [0, 4]] = 1.5
    styles[1, [0, 4]] = -1.5
    scale = float(styles.std()) ** 2 * styles.shape[1]
    path = torch.cat([torch.ones(4), torch.zeros(4)])
    chimera = torch.tensor([1.5, 0, 0, 0, -1.5, 0, 0, 0])  # the first person's path, the second's hand
    # with two halves the chimera is exactly as near the trained persons as a trained code is
    own, mixed = (float(code_pull(c, styles, scale, (path, 1.0 - path))) for c in (styles[0], chimera))
    assert abs(mixed - own) < 1e-6, (own, mixed)
    # with one code (every shipped model) it is far from both
    own, mixed = (float(code_pull(c, styles, scale, None)) for c in (styles[0], chimera))
    assert mixed < own - 1.0, (own, mixed)
