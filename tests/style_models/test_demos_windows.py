"""The dataset file format and the sliding windows over it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sm_data

from harness.errors import ConfigError, DataError
from style_models.demos import Demonstrations, Episode
from style_models.windows import Windows, paper_window_count


def test_save_load_round_trip_keeps_every_number(tmp_path) -> None:
    d = sm_data.dataset()
    man = d.save(tmp_path / "ds")
    back = Demonstrations.load(tmp_path / "ds")
    assert back.content_hash() == d.content_hash()
    for k, a in d.arrays.items():
        np.testing.assert_array_equal(back.arrays[k], a)
    assert back.label.tolist() == ["a", "b", "a"]
    assert back.split.tolist() == ["train", "train", "test"]
    assert back.meta == d.meta
    m = json.loads(man.read_text())
    assert m["content_hash"] == d.content_hash()
    assert m["episodes"] == 3 and m["frames"] == 250
    assert m["labels"]["a"] == {"episodes": 2, "frames": 150, "train_episodes": 1, "test_episodes": 1}
    assert m["scenes"] == {"train": ["s0", "s1"], "test": ["s2"]}
    assert not list((tmp_path / "ds").glob("*.tmp"))


def test_content_hash_changes_with_any_number() -> None:
    a, b = sm_data.dataset(), sm_data.dataset()
    assert a.content_hash() == b.content_hash()
    b.arrays["pose"][5, 0] += 1e-12
    assert a.content_hash() != b.content_hash()


def test_episode_views_and_select() -> None:
    d = sm_data.dataset()
    e = d.episode(1)
    assert len(e) == 100 and e.label == "b" and e.scene == "s1"
    assert np.shares_memory(e.pose, d.arrays["pose"])
    sub = d.select(d.label == "a")
    assert len(sub) == 2 and sub.n_frames == 150
    with pytest.raises(DataError, match="no episode"):
        d.select(np.zeros(3, bool))


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("pose", np.zeros((5, 2)), r"field 'pose' has shape \(5, 2\), expected \(5, 3\)"),
        ("t", np.array([0, 0.1, 0.1, 0.3, 0.4]), r"'t' is not increasing at frame 2"),
        ("plan", np.full((5, 10, 2), np.nan), r"'plan' is not finite at frame 0"),
        ("split", "validation", r"split 'validation' is not one of train, test"),
    ],
)
def test_malformed_episodes_are_refused(field, value, match) -> None:
    e = sm_data.episode(5)
    setattr(e, field, value)
    with pytest.raises(DataError, match=match):
        Demonstrations.from_episodes([e], dt=0.1)


def test_loading_a_malformed_file_names_the_file_and_field(tmp_path) -> None:
    with pytest.raises(DataError, match="no such dataset file"):
        Demonstrations.load(tmp_path / "nothing")
    np.savez(tmp_path / "demos.npz", frame_t=np.zeros(3))
    with pytest.raises(DataError, match=r"demos\.npz: missing field\(s\) frame_pose"):
        Demonstrations.load(tmp_path)
    (tmp_path / "demos.npz").write_text("not a zip")
    with pytest.raises(DataError, match="not a demonstrations file"):
        Demonstrations.load(tmp_path)


def test_window_counts_padded_and_unpadded() -> None:
    d = sm_data.dataset()
    X = 64
    padded = Windows(d, X, 1)
    assert len(padded) == sum(n - 1 for n in (80, 100, 70))
    plain = Windows(d, X, 1, form="paper", pad=0)
    assert len(plain) == sum(n - X + 1 for n in (80, 100, 70))
    assert paper_window_count([80, 100, 70], X) == sum(n - X for n in (80, 100, 70))
    strided = Windows(d, X, 4, form="paper", pad=0)
    assert len(strided) == sum(len(range(0, n - X + 1, 4)) for n in (80, 100, 70))
    assert Windows(d, X, 1, split="test").split_counts() == {"train": 0, "test": 69}
    assert set(Windows(d, X, 1, labels=["b"]).y.tolist()) == {0}


def test_paper_form_windows_are_views_with_23_numbers() -> None:
    d = sm_data.dataset()
    w = Windows(d, 64, 1, form="paper", pad=0)
    win = w[0]
    assert win.shape == (64, 23)
    assert np.shares_memory(win, w._flat)
    e = d.episode(0)
    np.testing.assert_array_equal(win[:, :3], e.pose[:64])
    np.testing.assert_array_equal(win[:, 3:], e.plan[:64].reshape(64, 20))


def test_padding_starts_from_rest() -> None:
    d = sm_data.dataset()
    w = Windows(d, 64, 1, form="paper")
    b = w.batch([0], extras=True)
    f = b["frames"][0]
    e = d.episode(0)
    # the first window ends at frame 1: 62 rest frames, frame 0, frame 1
    np.testing.assert_array_equal(f[:63, :3], np.repeat(e.pose[:1], 63, axis=0))
    np.testing.assert_array_equal(f[63, :3], e.pose[1])
    assert np.all(b["command"][0][:63] == 0) and np.all(b["velocity"][0][:63] == 0)


def test_canonical_form_is_invariant_to_moving_the_whole_scene() -> None:
    e = sm_data.episode(90, seed=4)
    moved = sm_data.episode(90, seed=4)
    a, c, s, tx, ty = 1.1, math.cos(1.1), math.sin(1.1), 3.0, -2.0

    def move(xy):
        return np.stack([c * xy[..., 0] - s * xy[..., 1] + tx, s * xy[..., 0] + c * xy[..., 1] + ty], -1)

    moved.pose = np.concatenate([move(e.pose[:, :2]), e.pose[:, 2:] + a], axis=1)
    moved.plan, moved.preview = move(e.plan), move(e.preview)
    moved.goal = np.array([*move(e.goal[:2]), e.goal[2] + a])
    w1 = Windows(Demonstrations.from_episodes([e], dt=0.1), 64, 1)
    w2 = Windows(Demonstrations.from_episodes([moved], dt=0.1), 64, 1)
    b1, b2 = w1.batch(np.arange(len(w1)), extras=True), w2.batch(np.arange(len(w2)), extras=True)
    for k in ("frames", "preview"):
        np.testing.assert_allclose(b1[k], b2[k], atol=1e-9)
    np.testing.assert_allclose(b1["goal"][:, :2], b2["goal"][:, :2], atol=1e-9)
    assert b1["frames"].shape[-1] == 24
    # the anchor (frame X-2) sits at the origin facing +x
    np.testing.assert_allclose(b1["frames"][:, -2, :4], np.tile([0, 0, 1, 0], (len(w1), 1)), atol=1e-12)


def test_window_arguments_are_validated() -> None:
    d = sm_data.dataset()
    for kw, match in [
        ({"length": 1}, "at least 2"),
        ({"stride": 0}, "stride"),
        ({"form": "abs"}, "form"),
        ({"pad": 70}, "pad"),
        ({"anchor": 64}, "anchor"),
    ]:
        with pytest.raises(ConfigError, match=match):
            Windows(d, **{"length": 64, **kw})


def test_windows_hold_no_copy_per_window() -> None:
    d = sm_data.dataset(lengths=(400,) * 10, labels=("a",) * 10, splits=("train",) * 10)
    w = Windows(d, 64, 1)
    held = sum(a.nbytes for a in w.frames.values())
    assert held < 2 * sum(a.nbytes for a in d.arrays.values())  # frames + padding, not 64 copies


def test_demonstrations_episode_fields_are_documented() -> None:
    e = Episode.__doc__ or ""
    for f in ("goal", "label", "scene", "split", "end_reason"):
        assert f in e


# --------------------------------------------------------------------------- merging datasets


def _part(labels, scenes, dt=0.1, info_scenes=None):
    eps = [sm_data.episode(60 + 5 * i, label=lab, scene=sc, seed=i, dt=dt)
           for i, (lab, sc) in enumerate(zip(labels, scenes, strict=True))]
    detail = info_scenes
    if detail is None:
        detail = [{"id": s, "split": "train"} for s in dict.fromkeys(scenes)]
    users = [{"label": lab} for lab in set(labels)]
    return Demonstrations.from_episodes(eps, dt=dt, info={"seed": 1, "scenes_detail": detail, "users": users})


def test_merging_keeps_every_episode_and_unites_the_scenes(tmp_path) -> None:
    from harness.cli import main as sctest

    a = _part(["p", "p"], ["s0", "s1"])
    b = _part(["q"], ["s2"])
    m = Demonstrations.concat([a, b], where=["A", "B"])
    assert m.labels == ["p", "q"] and len(m) == 3
    for i, e in enumerate([*a.episodes(), *b.episodes()]):
        np.testing.assert_array_equal(m.episode(i).pose, e.pose)
    assert [s["id"] for s in m.info["scenes_detail"]] == ["s0", "s1", "s2"]
    assert m.info["merged_from"] == ["A", "B"] and len(m.info["users"]) == 2
    a.save(tmp_path / "a")
    b.save(tmp_path / "b")
    args = ["demos", "merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m")]
    assert sctest(args) == 0
    back = Demonstrations.load(tmp_path / "m")
    assert back.content_hash() == m.content_hash()


@pytest.mark.parametrize("b, match", [
    (lambda: _part(["p"], ["s2"]), r"label 'p' is in both A and B"),
    (lambda: _part(["q"], ["s2"], dt=0.05), r"B: control period dt=0.05 s, but A has dt=0.1 s"),
    (lambda: _part(["q"], ["s0"], info_scenes=[{"id": "s0", "split": "test"}]),
     r"scene 's0' differs between A and B"),
])
def test_merging_refuses_what_would_mix_two_things(b, match) -> None:
    with pytest.raises(DataError, match=match):
        Demonstrations.concat([_part(["p"], ["s0"]), b()], where=["A", "B"])


def test_the_shipped_recipes_merge_is_made_again_when_a_part_changes(tmp_path) -> None:
    from style_models.lord.pretrained import merge

    _part(["p"], ["s0"]).save(tmp_path / "a")
    _part(["q"], ["s1"]).save(tmp_path / "b")
    first = Demonstrations.load(merge(tmp_path / "m", [tmp_path / "a", tmp_path / "b"])).content_hash()
    _part(["q", "q"], ["s1", "s2"]).save(tmp_path / "b")  # the population recorded again
    again = Demonstrations.load(merge(tmp_path / "m", [tmp_path / "a", tmp_path / "b"]))
    assert again.content_hash() != first and len(again) == 3
