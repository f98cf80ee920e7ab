"""The style-fidelity evaluation (``sctest evaluate-style``) on a tiny configuration.

One module fixture records three persons on eight short scenes (two held
out), trains a tiny LORD model on two of them (the third is unseen) and runs
the whole evaluation once through the CLI, with a second training seed, one
new person, K = 1, 3 and both baselines; the tests read its outputs.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import sm_kinematic as K  # noqa: E402

from harness.cli import main  # noqa: E402
from harness.errors import ConfigError, DataError  # noqa: E402
from style_models.demos import Demonstrations  # noqa: E402
from style_models.fidelity import figures as FG  # noqa: E402
from style_models.fidelity.evaluate import evaluate, parse_new_person, summarise  # noqa: E402

PERSONS = ("steady", "weaver", "tremor")
TRAINED = ["steady", "weaver"]
NEW = "w2=synthetic:sinusoid{sinusoid: {amplitude: 0.3, frequency: 0.3, random_phase: true}, variation: 0.05}"
WINDOW = 32


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def demos_dir(tmp_path_factory):
    """Three persons x eight short scenes in an open room (two held out), recorded in pybullet."""
    from style_models.recording import draw_scenes, generate

    scenes = draw_scenes(["open_room"], 8, seed=0, n_test=2, nominal=False, distance=(3.0, 6.0))
    demos = generate([f"synthetic:person={p}" for p in PERSONS], scenes, seed=0)
    out = tmp_path_factory.mktemp("demos")
    demos.save(out)
    return out


@pytest.fixture(scope="module")
def model_dir(demos_dir, tmp_path_factory):
    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    out = tmp_path_factory.mktemp("lord")
    cfg = LordConfig.tiny(persons=TRAINED, stage1_epochs=30, stage2_epochs=30, driver_epochs=40)
    train(demos_dir, out, cfg, stream=None, evaluate=False)
    return out


def _cli_args(model_dir, demos_dir, out, jobs=2):
    """The module's evaluation (``run``) as command-line arguments."""
    return [
        "evaluate-style", str(model_dir), "--demos", str(demos_dir), "--out", str(out), "--scenes", "1",
        "--seeds", "1", "--ceiling-seeds", "2", "--k", "1,3", "--window", str(WINDOW), "--prefix", "32",
        "--horizon", "40", "--per-person", "1", "--baseline-epochs", "15", "--train-seeds", "2",
        "--new-person", NEW, "--jobs", str(jobs),
    ]


@pytest.fixture(scope="module")
def run(demos_dir, model_dir, tmp_path_factory):
    """The evaluation through the CLI: returns (out dir, figures.json)."""
    out = tmp_path_factory.mktemp("fidelity")
    assert main(_cli_args(model_dir, demos_dir, out)) == 0
    return out, json.loads((out / "figures.json").read_text())


def test_a_run_again_reads_what_it_recorded_and_records_only_what_is_missing(run, demos_dir, model_dir,
                                                                             capsys):
    """Each seed's episodes are kept in OUT/recordings/parts as they are recorded: nothing is lost."""
    out, fig = run
    parts = sorted((out / "recordings" / "parts").iterdir())
    assert len(parts) >= 4 and all((p / "manifest.json").exists() for p in parts)
    new_person = [p for p in parts if Demonstrations.load(p).labels == ["w2"]]
    assert len(new_person) == 1  # the new person's recording is a part too
    parts = [p for p in parts if p not in new_person]
    shutil.rmtree(parts[0])  # as if the run had died before it
    (parts[1] / "demos.npz").write_bytes(b"not a dataset")  # a broken one: recorded again
    capsys.readouterr()
    assert main(_cli_args(model_dir, demos_dir, out, jobs=2)) == 0
    log = capsys.readouterr().err
    assert "4 baselines trained before" in log and "training " not in log  # taken here, no worker pool
    assert "recorded new person w2" in log and "episodes (recorded before)" in log
    lines = [x for x in log.splitlines() if "in-loop" in x]
    again = [x for x in lines if not x.endswith("(recorded before)")]
    assert again and len(again) < len(lines) / 2, again  # the two parts' rows only
    new = json.loads((out / "figures.json").read_text())
    for key in ("summary", "ceiling", "few_shot"):
        assert new[key] == fig[key], key
    assert [m["rows"] for m in new["models"]] == [m["rows"] for m in fig["models"]]


def _finite(v) -> bool:
    return v is not None and math.isfinite(float(v))


# --------------------------------------------------------------------------- outputs


def test_cli_writes_figures_table_and_plots(run):
    out, fig = run
    md = (out / "fidelity.md").read_text()
    for heading in (
        "## In the loop: trained persons",
        "## Few-shot",
        "## Ceiling",
        "## Distance matrix",
        "## Pre-recorded test",
        "## Targets of issue 7",
    ):
        assert heading in md, heading
    assert "lord:weaver" in md and "bc:weaver" in md and "cvae@k3:tremor" in md
    for p in (
        "fig6_trajectories.png",
        "spectra.png",
        "confusion.png",
        "codes_pca.png",
        "fig5_prerecorded.png",
        "few_shot.png",
    ):
        assert (out / p).stat().st_size > 1000, p
        assert p in fig["plots"]
    assert fig["persons"] == {
        "trained": TRAINED,
        "population": [],
        "unseen": ["tremor", "w2"],
        "classifier_classes": ["steady", "weaver", "tremor", "w2"],
    }
    assert len(fig["models"]) == 2 and len({m["seed"] for m in fig["models"]}) == 2  # two training seeds


def test_every_figure_is_computed_and_finite(run):
    _, fig = run
    systems = ("lord", "bc", "cvae")
    want = [f"{s}:{p}" for s in systems for p in TRAINED]
    want += [f"{s}@k{k}:{u}" for s in (*systems, "lord-opt") for u in ("tremor", "w2") for k in (1, 3)]
    for m in fig["models"]:
        assert set(m["rows"]) == set(want)
        for row, r in m["rows"].items():
            assert r["windows"] > 0, row
            for kind in ("trajectory", "command"):
                c = r[f"classifier_{kind}"]
                assert _finite(c["recall"]) and sum(c["confusion"].values()) == r["windows"], (row, kind)
            assert all(_finite(v) for v in r["distance"]["to"].values()) and len(r["distance"]["to"]) == 4, (
                row
            )
            assert isinstance(r["distance"]["dominant"], bool) and _finite(r["distance"]["margin"]), row
            assert _finite(r["two_sample"]) and 0.0 <= r["two_sample"] <= 1.0, row
            assert _finite(r["spectrum"]["peak_hz"]) and _finite(r["spectrum"]["log_distance"]), row
            for k in ("reach_and_stop", "stop", "collision", "contact_steps"):
                assert _finite(r["outcomes"][k]), (row, k)
        assert set(m["codes"]) == {
            "lord:steady",
            "lord:weaver",
            "lord@k1:tremor",
            "lord@k3:tremor",
            "lord@k1:w2",
            "lord@k3:w2",
        }
        assert all(_finite(v) for c in m["codes"].values() for v in c)
        assert set(m["teacher_forced"]["one_step"]) == set(TRAINED)  # one-step error and style swap
    # the spread over the two training seeds, for every scalar figure of every row
    for row in want:
        for name, _, _ in FG.SCALARS:
            s = fig["summary"][row][name]
            if name.endswith("_trained") and fig["summary"][row]["imitates"] not in TRAINED:
                assert s["n"] == 0, (row, name)  # an unseen person is no class of the trained-only classifier
                continue
            assert s["n"] == 2 and _finite(s["mean"]) and _finite(s["std"]), (row, name)
    # the classifier among the trained persons alone: its classes, its ceiling and a row's confusion
    cl = fig["ceiling"]["classifier_on_dataset_held_out"]
    assert cl["trajectory_trained"]["classes"] == TRAINED
    assert all(_finite(v) for v in cl["trajectory_trained"]["recall"].values())
    r = fig["models"][0]["rows"]["lord@k3:tremor"]["classifier_trajectory_trained"]
    assert set(r["confusion"]) == set(TRAINED) and sum(r["confusion"].values()) == fig["models"][0]["rows"][
        "lord@k3:tremor"]["windows"]
    # the ceiling: the synthetic persons at other seeds, through the same figures
    assert set(fig["ceiling"]["summary"]) == {f"synthetic:{p}" for p in ("steady", "weaver", "tremor", "w2")}
    for row, r in fig["ceiling"]["rows"].items():
        assert _finite(r["classifier_trajectory"]["recall"]) and _finite(r["distance"]["own"]), row
    # the pre-recorded test: ADE/FDE per row and split, and the style over the horizon
    pre = fig["prerecorded"]
    assert {"lord:steady", "bc:weaver", "cvae:weaver", "const-velocity:steady"} <= set(pre)
    for row, r in pre.items():
        for k in ("train_ade", "train_fde", "test_ade", "test_fde", "horizon_recall_trajectory"):
            assert _finite(r[k]["mean"]), (row, k)
    # few-shot as K grows, and the targets, as booleans
    assert set(fig["few_shot"]["lord"]["tremor"]) == {"1", "3", "improves"}
    assert all(isinstance(v, bool) for v in fig["targets"].values())


# --------------------------------------------------------------------------- the metric can fail


@pytest.fixture(scope="module")
def reference(demos_dir, run):
    """The synthetic reference as the evaluation built it: train scenes and the evaluated held-out scene."""
    d = Demonstrations.load(demos_dir)
    keep = (d.split == "train") | np.isin(d.scene, run[1]["held_out_scenes"])
    return FG.Reference(d.select(keep), length=WINDOW, among=TRAINED)


def test_classifier_and_distance_separate_two_persons_and_fail_on_swapped_labels(run, reference):
    out, _ = run
    ceiling = Demonstrations.load(out / "recordings" / "ceiling")  # the persons again, another seed
    rows = {"synthetic:steady": "steady", "synthetic:weaver": "weaver"}
    right = FG.row_figures(reference, ceiling, rows)
    for row in rows:
        r = right[row]
        assert r["classifier_trajectory"]["recall"] >= 0.8, (row, r["classifier_trajectory"])
        assert r["classifier_command"]["recall"] >= 0.8, (row, r["classifier_command"])
        assert r["classifier_trajectory_trained"]["recall"] >= 0.8, (row, r["classifier_trajectory_trained"])
        assert r["distance"]["dominant"] is True and r["distance"]["margin"] > 1.5, (row, r["distance"])
        assert r["distance"]["own_share"] >= 0.9, (row, r["distance"]["nearest_share"])
    # one person's trajectories fed as the other's: every score gets worse
    swapped = FG.row_figures(reference, ceiling, {"synthetic:steady": "weaver", "synthetic:weaver": "steady"})
    for row in rows:
        a, b = right[row], swapped[row]
        assert b["classifier_trajectory"]["recall"] <= 0.2, (row, b["classifier_trajectory"])
        assert b["classifier_command"]["recall"] <= 0.2, (row, b["classifier_command"])
        assert b["classifier_trajectory_trained"]["recall"] <= 0.2, (row, b["classifier_trajectory_trained"])
        assert b["distance"]["dominant"] is False and b["distance"]["own"] > 2 * a["distance"]["own"]
        assert b["distance"]["own_share"] <= 0.1, (row, b["distance"]["nearest_share"])
        assert b["two_sample"] >= 0.75 and b["two_sample"] > a["two_sample"] + 0.2, (
            row,
            a["two_sample"],
            b["two_sample"],
        )
        assert b["spectrum"]["log_distance"] > a["spectrum"]["log_distance"]


def test_a_training_workers_progress_is_named_and_thinned(monkeypatch):
    """The training pool's workers report a line every 30 s each, named after their job."""
    import io

    from style_models.fidelity import evaluate as E

    clock = iter([0.0, 10.0, 31.0, 32.0, 70.0])
    monkeypatch.setattr(E.time, "monotonic", lambda: next(clock))
    sink = io.StringIO()
    p = E._Every(sink, "cvae model1")
    for e in range(1, 6):
        p.write(f"  cvae epoch {e}/5  nll -1\n")
    assert sink.getvalue().splitlines() == [
        "  [cvae model1] cvae epoch 1/5  nll -1",
        "  [cvae model1] cvae epoch 3/5  nll -1",
        "  [cvae model1] cvae epoch 5/5  nll -1",
    ]


def test_the_nearest_share_says_how_sure_the_nearest_person_is():
    """A row near one person: that person nearly always; a row half way: about half the resamples each."""
    from style_models.separability import nearest_shares

    rng = np.random.default_rng(0)
    inv = np.eye(3)
    refs = {"a": rng.normal(0, 1, (8, 3)), "b": rng.normal(0, 1, (8, 3)) + [6.0, 0, 0]}
    near_a = rng.normal(0, 1, (8, 3)) + refs["a"].mean(0) + [1.0, 0, 0]
    s = nearest_shares(near_a, refs, inv, seed=1)
    assert s["a"] >= 0.95 and sum(s.values()) == pytest.approx(1.0)
    noise = rng.normal(0, 1, (8, 3))
    half_way = noise - noise.mean(0) + (refs["a"].mean(0) + refs["b"].mean(0)) / 2  # its mean exactly between
    s = nearest_shares(half_way, refs, inv, seed=1)
    assert 0.3 < s["a"] < 0.7 and s["a"] + s["b"] == pytest.approx(1.0), s
    assert nearest_shares(half_way, refs, inv, seed=1) == s  # seeded
    assert nearest_shares(near_a[:0], refs, inv, seed=1) == {}  # no episodes: no verdict


def test_spread_is_mean_and_std_over_models():
    row = {
        "imitates": "a",
        "classifier_trajectory": {"recall": 0.5, "majority": "a"},
        "distance": {"own": 2.0, "to": {"a": 2.0, "b": 3.0}, "nearest": "a", "dominant": True, "margin": 1.5},
    }
    other = json.loads(json.dumps(row))
    other["classifier_trajectory"]["recall"] = 0.9
    s = summarise([{"lord:a": row}, {"lord:a": other}])["lord:a"]
    assert s["recall_trajectory"]["mean"] == pytest.approx(0.7)
    assert s["recall_trajectory"]["std"] == pytest.approx(np.std([0.5, 0.9], ddof=1))
    assert s["recall_trajectory"]["values"] == [0.5, 0.9] and s["d_own"]["std"] == 0.0
    assert math.isnan(s["two_sample_acc"]["mean"]) and s["nearest"] == ["a", "a"]


# --------------------------------------------------------------------------- errors


def test_a_bad_model_or_dataset_is_a_clear_error(demos_dir, model_dir, tmp_path, capsys):
    base = ["--out", str(tmp_path / "o"), "--no-new-persons", "--baselines", "none"]
    rc = main(["evaluate-style", str(tmp_path / "nope"), "--demos", str(demos_dir), *base])
    assert rc == 2 and f"{tmp_path / 'nope'}: no such model directory" in capsys.readouterr().err
    bad = tmp_path / "bad_model"
    shutil.copytree(model_dir, bad)
    (bad / "model.json").write_text("{ not json")
    rc = main(["evaluate-style", str(bad), "--demos", str(demos_dir), *base])
    assert rc == 2 and str(bad / "model.json") in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    rc = main(["evaluate-style", str(model_dir), "--demos", str(empty), *base])
    assert rc == 2 and str(empty / "demos.npz") in capsys.readouterr().err
    rc = main(["evaluate-style", str(model_dir), "--demos", str(tmp_path / "missing"), *base])
    assert rc == 2 and str(tmp_path / "missing") in capsys.readouterr().err
    # a dataset without held-out scenes in its manifest
    d = Demonstrations.load(demos_dir)
    info = dict(d.info)
    info["scenes_detail"] = [s for s in info["scenes_detail"] if s["split"] == "train"]
    no_test = tmp_path / "no_test"
    Demonstrations.from_episodes(list(d.episodes()), dt=d.dt, info=info).save(no_test)
    with pytest.raises(DataError, match="no held-out scenes") as e:
        evaluate([model_dir], no_test, tmp_path / "o2", stream=None)
    assert str(no_test / "manifest.json") in str(e.value)
    # a dataset without the model's persons
    only = tmp_path / "only_tremor"
    d.select(d.label == "tremor").save(only)
    with pytest.raises(DataError, match=r"persons \['steady', 'weaver'\] are not in"):
        evaluate([model_dir], only, tmp_path / "o3", stream=None)
    with pytest.raises(ConfigError, match="expected LABEL=SPEC"):
        parse_new_person("synthetic:sinusoid")
    rc = main(
        [
            "evaluate-style",
            str(model_dir),
            "--demos",
            str(demos_dir),
            "--out",
            str(tmp_path / "o4"),
            "--new-person",
            "x=synthetic:sinusoid{amplitud: 0.3}",
        ]
    )
    assert rc == 2 and "amplitud" in capsys.readouterr().err
    rc = main(["evaluate-style", str(model_dir), "--demos", str(demos_dir), *base, "--unseen", "weaver"])
    assert rc == 2 and "--unseen weaver: not an unseen person" in capsys.readouterr().err


# --------------------------------------------------------------------------- baselines and the rollout


def test_baseline_users_stay_in_limits_and_stop_on_a_nan(run, demos_dir, model_dir, tmp_path):
    from harness.registry import make_user
    from style_models.fidelity.baselines import (
        FEW_SHOT_TARGET,
        TARGET,
        BaselineUser,
        conditioning,
        load_baseline,
    )

    out, fig = run
    prof = K.ChairProfile()
    path = K.straight(14.0)
    bc = out / "baselines" / "model0" / "bc"
    cvae = out / "baselines" / "model0" / "cvae"
    users = [
        make_user(TARGET, {"model": str(bc), "person": "weaver"}),
        make_user(TARGET, {"model": str(cvae), "demos": str(out / "persons" / "weaver"), "k": 3}),
        make_user(TARGET, {"model": str(bc), "demos": str(out / "few_shot" / "tremor" / "k3"), "k": 3}),
    ]
    for u in users:
        r = K.run(u, path, seconds=8, seed=1)
        v, w = r["cmd"][:, 0], r["cmd"][:, 1]
        assert np.all(np.isfinite(r["cmd"])) and np.all((v >= prof.v_min) & (v <= prof.v_max))
        assert np.all(np.abs(w) <= prof.omega_max) and not u.faults
    # the few-shot LORD row's user: the same code as lord:demos=PATH, under a name that does not hold PATH
    fs_dir = out / "few_shot" / "tremor" / "k3"
    fs = make_user(FEW_SHOT_TARGET, {"model": str(model_dir), "demos": str(fs_dir), "k": 3})
    assert np.allclose(fs.code, fig["models"][0]["codes"]["lord@k3:tremor"], atol=1e-6)
    # BC has no new persons: a new one gets a trained label (one-hot), the likeliest for their demos
    d = Demonstrations.load(demos_dir)
    model, card = load_baseline(bc)
    c = conditioning(model, card, d.select((d.label == "weaver") & (d.split == "train")))
    assert c.tolist() == [0.0, 1.0]
    with pytest.raises(ConfigError, match="unknown person"):
        make_user(TARGET, {"model": str(bc), "person": "nobody"})
    # a broken network: the chair stops, the fault is recorded, no NaN reaches the simulator
    broken = tmp_path / "broken_bc"
    shutil.copytree(bc, broken)
    state = torch.load(broken / "model.pt", weights_only=True)
    state["driver.head.bias"].fill_(float("nan"))
    torch.save(state, broken / "model.pt")
    u = BaselineUser(BaselineUser.Config(model=str(broken), person="steady"))
    u.reset(K.scenario(), np.random.default_rng(0))
    cmd = u.act(K.observation((1.0, 4.0, 0.0), path))
    assert (cmd.v, cmd.omega) == (0.0, 0.0) and cmd.info["baseline_reason"] == "non-finite network output"
    assert u.faults == [(0, "non-finite network output")]
    with pytest.raises(DataError, match="no baseline model card"):
        load_baseline(out / "nowhere")


def test_a_joint_hold_model_and_the_baselines_beside_it_draw_both_axes_together(run, model_dir, tmp_path,
                                                                                monkeypatch):
    """``joint_hold`` in a model's card reaches every draw of its users, and the evaluation draws the
    baselines beside it the same way (``_sampled_as``); a model without it draws the axes apart, and a
    ``lord:`` user's own ``joint_hold`` parameter overrides its card."""
    from harness.registry import make_user
    from style_models.fidelity.baselines import TARGET
    from style_models.fidelity.evaluate import _sampled_as
    from style_models.lord import head

    joint_dir = tmp_path / "joint"
    shutil.copytree(model_dir, joint_dir)
    card = json.loads((joint_dir / "model.json").read_text())
    card["config"]["joint_hold"] = True
    (joint_dir / "model.json").write_text(json.dumps(card))
    seen: list[bool] = []
    real = head.sample

    def spy(*a, **kw):
        seen.append(bool(kw.get("joint", a[6] if len(a) > 6 else False)))
        return real(*a, **kw)

    monkeypatch.setattr(head, "sample", spy)
    path = K.straight(6.0)
    bc = str(run[0] / "baselines" / "model0" / "bc")
    for model, want in ((joint_dir, True), (model_dir, False)):
        sampled = _sampled_as(json.loads((model / "model.json").read_text()))
        assert sampled == ({"joint_hold": True} if want else {})
        for spec, params in ((f"lord:{TRAINED[0]}", {"model": str(model)}),
                             (TARGET, {"model": bc, "person": TRAINED[0], **sampled})):
            seen.clear()
            K.run(make_user(spec, params), path, seconds=3, seed=0)
            assert len(seen) > 10 and set(seen) == {want}, (spec, model)
    # a user's own setting overrides its card's (e.g. the shipped model: lord:laggy{joint_hold: true})
    for model, asked in ((model_dir, True), (joint_dir, False)):
        seen.clear()
        user = make_user(f"lord:{TRAINED[0]}", {"model": str(model), "joint_hold": asked})
        K.run(user, path, seconds=3, seed=0)
        assert len(seen) > 10 and set(seen) == {asked}


def test_a_speed_floor_model_and_the_baselines_beside_it_keep_the_persons_floor(run, model_dir, demos_dir):
    """``speed_floor`` in a model's card: the evaluation gives a BC person its floor from the card and a
    demos= baseline the floor of its own demonstrations, and a baseline user never draws below it."""
    from harness.registry import make_user
    from style_models.fidelity.baselines import TARGET, BaselineConfig, BaselineUser
    from style_models.fidelity.evaluate import _sampled_as
    from style_models.lord.user import first_k, speed_floor

    card = json.loads((model_dir / "model.json").read_text())
    assert _sampled_as(card) == {} and _sampled_as(card, TRAINED[0]) == {}
    card["config"]["speed_floor"] = True
    assert _sampled_as(card) == {"speed_floor": True}
    assert _sampled_as(card, TRAINED[1]) == {"speed_floor": card["speed_floor"][TRAINED[1]]}
    path = K.straight(6.0)
    bc = str(run[0] / "baselines" / "model0" / "bc")
    floored = make_user(TARGET, {"model": bc, "person": "weaver", "speed_floor": 0.0})
    kept = K.run(floored, path, seconds=8)["j"]
    free = K.run(make_user(TARGET, {"model": bc, "person": "weaver"}), path, seconds=8)["j"]
    assert kept[:, 0].min() == 0.0 and free[:, 0].min() < 0.0  # the tiny BC backs up unless floored
    cvae = str(run[0] / "baselines" / "model0" / "cvae")
    u = BaselineUser(BaselineConfig(model=cvae, demos=str(demos_dir), label="tremor", k=2, speed_floor=True))
    d = Demonstrations.load(demos_dir)
    assert u.speed_floor == speed_floor(first_k(d.select(d.label == "tremor"), 2)) < 0.0
    with pytest.raises(ConfigError, match="lowest speed deflection of demos="):
        BaselineUser(BaselineConfig(model=bc, person="weaver", speed_floor=True))
    with pytest.raises(ConfigError, match=r"in \[-1, 1\]"):
        BaselineUser(BaselineConfig(model=bc, person="weaver", speed_floor=1.5))


def test_kinematic_rollout_of_the_recorded_commands_follows_the_recording(demos_dir):
    """The pre-recorded test's unicycle against pybullet: replaying the recorded stick stays close."""
    from harness.types import Command
    from style_models.fidelity.evaluate import Scenes
    from style_models.fidelity.prerecorded import ConstantVelocity, rollout

    d = Demonstrations.load(demos_dir)
    i = int(np.flatnonzero(d.label == "weaver")[0])
    ep = d.episode(i)

    class Replay:
        def reset(self, scenario, rng):
            self.k = 0

        def act(self, obs):
            c = ep.command[min(obs.step + 1, len(ep) - 1)]
            return Command(float(c[0]), float(c[1]), {"jx": 0.0, "jy": 0.0})

    sc, planner = Scenes(d)(ep.scene)
    r = rollout(Replay(), ep, sc, planner, prefix=32, horizon=40)
    cv = rollout(ConstantVelocity(), ep, sc, planner, prefix=32, horizon=40)
    assert r["steps"] == 40 and r["episode"].pose.shape == (41, 3)
    assert r["ade"] < 0.1 and r["ade"] < 0.5 * cv["ade"], (r["ade"], cv["ade"])
    np.testing.assert_allclose(r["episode"].pose[0], ep.pose[31])
    assert rollout(Replay(), ep, sc, planner, prefix=len(ep)) is None


def test_models_trained_in_parallel_equal_those_trained_one_after_the_other(run, demos_dir, tmp_path,
                                                                          monkeypatch):
    """`--jobs 2` trained the second LORD seed and the baselines in two processes; same tensors here."""
    from style_models.fidelity.baselines import train_baseline
    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    monkeypatch.setenv("SCTEST_CACHE", "off")  # trained again here, not copied from the run's cache
    out, _ = run
    made = {"lord": out / "models" / "seed1"} | {b: out / "baselines" / "model0" / b for b in ("bc", "cvae")}
    demos = Demonstrations.load(demos_dir)
    for kind, d in made.items():
        card = json.loads((d / "model.json").read_text())
        if kind == "lord":
            cfg = LordConfig.model_validate(card["config"])
            train(demos, tmp_path / kind, cfg, stream=None, evaluate=False)
        else:
            train_baseline(kind, demos, card["persons"], card["config"], tmp_path / kind, stream=None)
        a = torch.load(d / "model.pt", weights_only=True)
        c = torch.load(tmp_path / kind / "model.pt", weights_only=True)
        assert a.keys() == c.keys() and all(torch.equal(a[k], c[k]) for k in a), kind


def test_work_run_side_by_side_gives_the_numbers_computed_here(run, demos_dir):
    """`--jobs 2` ran each model's teacher-forced figures in a forked process; the same numbers here."""
    from style_models.fidelity.evaluate import _side_by_side, _to_json
    from style_models.lord.checkpoint import load_model
    from style_models.lord.evaluate import teacher_forced

    _, fig = run
    demos = Demonstrations.load(demos_dir)
    assert len(fig["models"]) == 2 and fig["timings"]["offline_s"] > 0
    for m in fig["models"]:
        model, card = load_model(m["dir"])
        assert _to_json(teacher_forced(model, card, demos)) == m["teacher_forced"], m["dir"]
        assert m["prerecorded"]
    # closures over this process's data (not picklable) come back in order, as computed in turn
    data = {i: np.random.default_rng(i).normal(size=50) for i in range(3)}
    tasks = [lambda i=i: (i, float(np.sort(data[i]).sum()), os.getpid()) for i in range(3)]
    side, here = _side_by_side(tasks, 2), _side_by_side(tasks, 1)
    assert [r[:2] for r in side] == [r[:2] for r in here]
    assert {r[2] for r in here} == {os.getpid()} and os.getpid() not in {r[2] for r in side}


def test_a_baseline_trained_once_is_taken_from_the_cache_by_another_evaluation(demos_dir, tmp_path,
                                                                              monkeypatch):
    from style_models.fidelity.baselines import baseline_config, cached_dir, train_baseline
    from style_models.lord.config import LordConfig

    monkeypatch.setenv("SCTEST_CACHE", str(tmp_path / "cache"))
    demos = Demonstrations.load(demos_dir)
    cfg = baseline_config(LordConfig.tiny(driver_epochs=2).model_dump())

    def trained(out, c=cfg):
        log = io.StringIO()
        train_baseline("bc", demos, TRAINED, c, tmp_path / out, stream=log)
        return "bc epoch 1/2" in log.getvalue(), (tmp_path / out / "model.pt").read_bytes()

    ran, first = trained("a")
    entry = cached_dir("bc", cfg, demos.content_hash(), TRAINED)
    assert ran and (entry / "model.pt").read_bytes() == first
    ran, again = trained("b")  # another --out: copied, not trained
    assert not ran and again == first
    assert trained("c", {**cfg, "seed": cfg["seed"] + 1})[0]  # another seed is another model
    (entry / "model.json").write_text("{")  # a broken entry: trained again, the same bits, the entry mended
    ran, mended = trained("d")
    assert ran and mended == first and json.loads((entry / "model.json").read_text())["kind"] == "bc"
    (entry / "model.pt").write_bytes(b"not torch")  # broken weights under a good card: trained again too
    ran, mended = trained("f")
    assert ran and mended == first and (entry / "model.pt").read_bytes() == first
    shutil.rmtree(entry)  # a baseline found in its --out goes into the cache too (one trained before it)
    assert not trained("a")[0] and (entry / "model.pt").read_bytes() == first
    monkeypatch.setenv("SCTEST_CACHE", "off")
    assert cached_dir("bc", cfg, demos.content_hash(), TRAINED) is None and trained("e")[0]


def test_a_shipped_baseline_is_taken_when_neither_out_nor_the_cache_has_it(demos_dir, tmp_path, monkeypatch):
    from style_models.fidelity import baselines as B
    from style_models.lord.config import LordConfig

    monkeypatch.setenv("SCTEST_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(B, "SHIPPED", tmp_path / "shipped")
    demos = Demonstrations.load(demos_dir)
    cfg = B.baseline_config(LordConfig.tiny(driver_epochs=2).model_dump())
    digest = demos.content_hash()

    def trained(out):
        log = io.StringIO()
        B.train_baseline("bc", demos, TRAINED, cfg, tmp_path / out, stream=log)
        return "bc epoch 1/2" in log.getvalue(), log.getvalue(), (tmp_path / out / "model.pt").read_bytes()

    ran, _, first = trained("a")
    assert ran
    (dst,) = B.ship([tmp_path / "a"], stream=None)
    assert dst == B.shipped_dir("bc", cfg, digest, TRAINED) and dst.parent == tmp_path / "shipped"
    shutil.rmtree(tmp_path / "cache")  # neither --out nor the cache has it: the shipped one, copied
    assert B.ready("bc", digest, TRAINED, cfg, tmp_path / "b") == "shipped"
    assert (tmp_path / "b" / "model.pt").read_bytes() == first
    ran, log, again = trained("c")
    assert not ran and again == first and "taken from the shipped baselines" in log
    assert B.ready("bc", digest, TRAINED, {**cfg, "seed": cfg["seed"] + 1}, tmp_path / "d") is None
    (dst / "model.pt").write_bytes(b"not torch")  # a broken shipped file: trained, never loaded
    assert trained("e")[0]
    monkeypatch.setenv("SCTEST_CACHE", "off")  # off: every baseline trained, the shipped ones too
    assert B.shipped_dir("bc", cfg, digest, TRAINED) is None
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="empty: no baseline"):
        B.ship([tmp_path / "empty"], stream=None)
    assert B.main([str(tmp_path / "a"), "--dest", str(tmp_path / "by-cli")]) == 0
    assert (tmp_path / "by-cli" / dst.name / "model.pt").read_bytes() == first


def test_the_shipped_baselines_are_those_of_the_shipped_models_documented_evaluation():
    """Both training seeds' BC and CVAE of docs/fidelity.md's command lie beside the default model, under the
    key the evaluation looks for: a change of the model's settings or data without new baselines fails here."""
    from style_models.fidelity.baselines import _matches, baseline_config, load_baseline, shipped_dir
    from style_models.lord.user import DEFAULT_MODEL

    card = json.loads((DEFAULT_MODEL / "model.json").read_text())
    digest = card["dataset"]["content_hash"]
    for seed in (0, 1):
        cfg = baseline_config({**card["config"], "seed": seed})
        for kind in ("bc", "cvae"):
            d = shipped_dir(kind, cfg, digest, card["persons"])
            assert d is not None and _matches(d, kind, cfg, digest, card["persons"]), (kind, seed, d)
            model, bcard = load_baseline(d)
            assert bcard["config"]["seed"] == seed and sum(p.numel() for p in model.parameters()) > 0


def test_a_models_population_is_trained_on_by_the_baselines_but_never_a_row_or_a_class(demos_dir, tmp_path):
    import json

    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    cfg = LordConfig.tiny(persons=["steady"], population=["weaver"], stage1_epochs=2, stage2_epochs=2,
                          driver_epochs=2)
    train(demos_dir, tmp_path / "m", cfg, stream=None, evaluate=False)
    fig = evaluate([tmp_path / "m"], demos_dir, tmp_path / "out", scenes=1, seeds=1, unseen=["tremor"],
                   ks=(1,), baselines=("bc",), new_persons=(), window=WINDOW, prefix=WINDOW, horizon=20,
                   per_person=1, baseline_epochs=2, plots=False, stream=None)
    assert fig["persons"]["trained"] == ["steady"] and fig["persons"]["population"] == ["weaver"]
    assert fig["persons"]["unseen"] == ["tremor"]
    assert "weaver" not in fig["persons"]["classifier_classes"]
    assert not [r for r in fig["summary"] if r.endswith(":weaver")]
    assert {"lord:steady", "bc:steady", "lord@k1:tremor", "bc@k1:tremor"} <= set(fig["summary"])
    bc = json.loads((tmp_path / "out" / "baselines" / "model0" / "bc" / "model.json").read_text())
    assert bc["persons"] == ["steady", "weaver"]  # the same data as the model, population included


def test_a_clearance_model_is_evaluated_on_demonstrations_without_the_field(demos_dir, tmp_path):
    """The shipped kind of model (clearance_dropout) on a user's recordings without a lidar: the LORD
    few-shot code is fitted with the clearance hidden, the baselines train without the input."""
    from sm_data import without_clearance

    from style_models.lord.config import LordConfig
    from style_models.lord.train import train

    cfg = LordConfig.tiny(persons=["steady", "weaver"], clearance=True, clearance_dropout=0.25,
                          stage1_epochs=2, stage2_epochs=2, driver_epochs=2)
    train(demos_dir, tmp_path / "m", cfg, stream=None, evaluate=False)
    d = Demonstrations.load(demos_dir)
    assert "clearance" in d.arrays
    without_clearance(d).save(tmp_path / "bare")
    log = io.StringIO()
    fig = evaluate([tmp_path / "m"], tmp_path / "bare", tmp_path / "out", scenes=1, seeds=1,
                   unseen=["tremor"], ks=(1,), baselines=("bc",), new_persons=(), window=WINDOW, prefix=WINDOW,
                   horizon=20, per_person=1, baseline_epochs=2, plots=False, stream=log)
    assert "no 'clearance' field: the baselines are trained without the lidar input" in log.getvalue()
    assert {"lord:steady", "bc:steady", "lord@k1:tremor", "bc@k1:tremor"} <= set(fig["summary"])
    bc = json.loads((tmp_path / "out" / "baselines" / "model0" / "bc" / "model.json").read_text())
    assert "clearance" not in bc["config"]


def test_rows_recorded_beside_the_training_equal_a_recording_made_alone(run, demos_dir, model_dir):
    """With --jobs 2 the LORD rows drive while the baselines train; the episodes are those recorded here alone."""
    from style_models.fidelity.baselines import FEW_SHOT_TARGET
    from style_models.fidelity.evaluate import record
    from style_models.lord.evaluate import scenes_of

    out, fig = run
    assert fig["timings"]["in_loop_beside_training_s"] > 0  # the early part did run beside the training
    gen = Demonstrations.load(out / "recordings" / "model0")
    held = [s for s in scenes_of(Demonstrations.load(demos_dir), "test") if s.id in fig["held_out_scenes"]]
    k = fig["few_shot_k_used"]["tremor@k3"]
    few = {"model": str(model_dir), "demos": str(out / "few_shot" / "tremor" / "k3"), "k": k}
    rows = [("lord:steady", {"model": str(model_dir)}, "lord:steady"), (FEW_SHOT_TARGET, few, "lord@k3:tremor")]
    again = record(rows, held, 1, jobs=1)
    for _, _, row in rows:
        a, b = gen.select(gen.label == row), again.select(again.label == row)
        assert len(a) == len(b) == len(held), row
        for ea, eb in zip(a.episodes(), b.episodes(), strict=True):
            np.testing.assert_array_equal(ea.pose, eb.pose)
            np.testing.assert_array_equal(ea.joystick, eb.joystick)


def test_a_failed_training_is_raised_and_an_aborted_one_stops(demos_dir, tmp_path):
    """The pool that trains beside the recordings: a worker's error reaches the caller; abort() stops it."""
    from style_models.fidelity.baselines import baseline_config
    from style_models.fidelity.evaluate import _Training
    from style_models.lord.config import LordConfig

    cfg = baseline_config(LordConfig.tiny(persons=TRAINED).model_dump(), epochs=1)
    bad = _Training([("bc", str(tmp_path / "missing"), TRAINED, cfg, str(tmp_path / "bc"))], 1)
    with pytest.raises(DataError, match="missing"):
        bad.wait()
    long = baseline_config(LordConfig.tiny(persons=TRAINED).model_dump(), epochs=10_000)
    run = _Training([("bc", str(demos_dir), TRAINED, long, str(tmp_path / "bc2"))], 1)
    assert run.busy() == 1 and not run.finished(tmp_path / "bc2")
    procs = list(run.pool._processes.values())
    run.abort()
    for p in procs:
        p.join(timeout=20)
        # the OS's word, not only the Process object's: in a full test run its is_alive() once still said True
        # after 20 s (cause not found; perhaps the pool's own thread reaped it); what matters is that it is gone
        assert _gone(p.pid, 60.0), p
    assert not (tmp_path / "bc2" / "model.pt").exists()


def _gone(pid: int, timeout: float) -> bool:
    """True once process ``pid`` has exited (no such process, or a zombie), polling up to ``timeout`` s."""
    import time

    end = time.monotonic() + timeout
    while True:
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ("Z", "X"):
            return True
        if time.monotonic() > end:
            return False
        time.sleep(0.2)


# --------------------------------------------------------------------------- check-person


def _patient(demos_dir, tmp_path, train_from: str, held_from: str, label: str = "p", scenario: bool = True):
    """A new person's dataset as a user makes one: recordings exported to CSV, imported with a scenario.

    Its train recordings are ``train_from``'s, its held-out ones ``held_from``'s (the same person for
    a true dataset, another person for a swapped one), on the same scenes of ``demos_dir``.
    """
    from style_models.importers import import_files, write_csv
    from style_models.recording import ROOT

    d = Demonstrations.load(demos_dir)
    where = tmp_path / f"csv-{train_from}-{held_from}"
    files: dict[str, list] = {"train": [], "test": []}
    for split, who in (("train", train_from), ("test", held_from)):
        sub = d.select((d.label == who) & (d.split == split))
        for e in sub.episodes():
            f = where / f"{split}-{e.scene.replace('@', '_')}.csv"
            write_csv(e, f)
            files[split].append(f)
    out = tmp_path / f"patient-{train_from}-{held_from}{'' if scenario else '-bare'}"
    import_files(files["train"], label=label, held_out=files["test"], goal="last",
                 scenario=ROOT / "scenarios" / "open_room.yaml" if scenario else None).save(out)
    return out


def test_check_person_compares_a_new_persons_twin_with_their_held_out_recordings(demos_dir, model_dir,
                                                                                tmp_path, capsys):
    from style_models.fidelity.person import check_person

    true = _patient(demos_dir, tmp_path, "weaver", "weaver")
    args = ["check-person", str(model_dir), "--demos", str(true), "--out", str(tmp_path / "a"), "--k", "1,3",
            "--seeds", "1", "--window", str(WINDOW), "--methods", "adapt", "--jobs", "1"]
    assert main(args) == 0
    printed = capsys.readouterr()
    res = json.loads((tmp_path / "a" / "person.json").read_text())
    assert res["schema"] == "sctest.person-check/1" and res["compared_with"] == TRAINED
    assert set(res["rows"]) == {"lord@k1:p", "lord@k3:p"} and set(res["ceiling"]) == {"synthetic:steady",
                                                                                       "synthetic:weaver"}
    for row, r in res["rows"].items():
        assert r["imitates"] == "p" and r["episodes"] == 2  # the two held-out scenes, one seed
        assert set(r["distance"]["to"]) == {"p", *TRAINED}
        for v in (r["distance"]["own"], r["distance"]["own_share"], r["two_sample"], r["spectrum"]["peak_hz"],
                  r["code"]["distance"], r["code"]["spacing_max"]):
            assert _finite(v), (row, v)
        assert res["verdicts"][row]["trust"] in ("yes", "borderline", "no")
        assert _finite(res["verdicts"][row]["vs_ceiling"])
        assert f"{row}: trust {res['verdicts'][row]['trust']}" in printed.out
    assert res["recorded"]["episodes"] == 2 and _finite(res["recorded"]["peak_hz"])
    for f in ("person.md", "trajectories.png", "spectra.png"):
        assert (tmp_path / "a" / f).stat().st_size > 0
    assert "| lord@k3:p | **" in (tmp_path / "a" / "person.md").read_text()
    # a run again into the same --out reads every recording back and gives the same figures
    err = io.StringIO()
    again = check_person(model_dir, true, tmp_path / "a", ks=(1, 3), seeds=1, window=WINDOW,
                         methods=("adapt",), stream=err)
    assert "(recorded before)" in err.getvalue() and " seed 0: [" in err.getvalue()
    assert all("recorded before" in line for line in err.getvalue().splitlines() if "in-loop" in line)
    for r in res["rows"]:
        paths = (("distance", "own"), ("distance", "own_share"), ("two_sample",), ("spectrum", "peak_hz"))
        for path in paths:
            assert FG.scalar(again["rows"][r], path) == FG.scalar(res["rows"][r], path), (r, path)
    assert again["verdicts"] == res["verdicts"]
    # the twin is the one lord:demos= makes from the first K train recordings, driven on the held-out scenes
    from harness.registry import make_user

    for k in (1, 3):
        shown_dir = tmp_path / "a" / "few_shot" / f"k{k}"
        code = make_user(f"lord:demos={shown_dir}", {"model": str(model_dir), "k": k}).code
        rec = res["rows"][f"lord@k{k}:p"]["code"]
        np.testing.assert_allclose(rec["values"], code, rtol=0, atol=1e-7)
        assert rec["nearest"] == "weaver"  # K of the weaver's recordings: the code lies by the weaver's
        shown = Demonstrations.load(tmp_path / "a" / "few_shot" / f"k{k}")
        assert len(shown) == k and set(shown.split) == {"train"}
    # the comparison is with the held-out recordings: against another person's, the persons driven again
    # find the recordings nearest to that other person (the ceiling rows), and the twin is not trusted
    swapped = _patient(demos_dir, tmp_path, "weaver", "steady")
    bad = check_person(model_dir, swapped, tmp_path / "b", ks=(1, 3), seeds=1, window=WINDOW,
                       methods=("adapt",), stream=None, plots=False)
    to = {s: {row: r["distance"]["to"] for row, r in x["ceiling"].items()}
          for s, x in (("true", res), ("bad", bad))}
    assert to["true"]["synthetic:weaver"]["p"] < to["true"]["synthetic:steady"]["p"]
    assert to["bad"]["synthetic:steady"]["p"] < to["bad"]["synthetic:weaver"]["p"]
    assert to["bad"]["synthetic:weaver"]["p"] > 3 * to["true"]["synthetic:weaver"]["p"]
    for row in res["rows"]:
        assert bad["verdicts"][row]["trust"] == "no" and bad["verdicts"][row]["nearest"] != "p", row


def test_the_verdict_trusts_a_twin_only_when_it_is_surely_nearest_its_person():
    from style_models.fidelity.person import verdict

    def row(to, shares, outside=False):
        near = min(to, key=to.get)
        return {"distance": {"to": to, "nearest": near, "own": to["p"], "own_share": shares},
                "code": {"outside": outside}}

    assert verdict(row({"p": 2.0, "a": 5.0}, 0.97), "p")["trust"] == "yes"
    assert verdict(row({"p": 2.0, "a": 2.1}, 0.6), "p")["trust"] == "borderline"
    assert verdict(row({"p": 2.2, "a": 2.1}, 0.55), "p")["trust"] == "borderline"
    assert verdict(row({"p": 0.0, "a": 2.1}, math.nan), "p")["trust"] == "no"  # nothing compared
    v = verdict(row({"p": 9.0, "a": 2.1}, 0.0, outside=True), "p", ceiling_d=3.0)
    assert v["trust"] == "no" and v["nearest"] == "a" and v["next"] == "a" and v["outside_trained_codes"]
    assert v["vs_ceiling"] == pytest.approx(3.0) and math.isnan(verdict(row({"p": 1.0, "a": 2.0}, 1.0), "p")[
        "vs_ceiling"])


def test_check_person_refuses_what_it_cannot_compare_with_a_clear_error(demos_dir, model_dir, tmp_path,
                                                                        capsys):
    from style_models.fidelity.person import check_person

    kw = dict(ks=(1,), seeds=1, window=WINDOW, stream=None, plots=False)
    bare = _patient(demos_dir, tmp_path, "weaver", "weaver", scenario=False)
    with pytest.raises(DataError, match=r"the simulator cannot drive them; import .*--scenario"):
        check_person(model_dir, bare, tmp_path / "o", **kw)
    true = _patient(demos_dir, tmp_path, "weaver", "weaver")
    d = Demonstrations.load(true)
    only_train = tmp_path / "only_train"
    d.select(d.split == "train").save(only_train)
    with pytest.raises(DataError, match="no held-out recordings of 'p'"):
        check_person(model_dir, only_train, tmp_path / "o", **kw)
    with pytest.raises(ConfigError, match="has 6 train recording"):
        check_person(model_dir, true, tmp_path / "o", **{**kw, "ks": (1, 10)})
    # held-out recordings shorter than the window give no figure: refused, with the --window that would do
    cut = tmp_path / "cut"
    eps = [e for e in d.episodes()]
    for e in eps:
        if e.split == "test":
            fields = ("t", "pose", "plan", "preview", "joystick", "command", "velocity")
            cut_fields = (getattr(e, f)[:20] for f in fields)
            e.t, e.pose, e.plan, e.preview, e.joystick, e.command, e.velocity = cut_fields
            if e.clearance is not None:
                e.clearance = e.clearance[:20]
    Demonstrations.from_episodes(eps, dt=d.dt, info=d.info).save(cut)
    with pytest.raises(DataError, match=r"window of 32 frames .*\(20 frames\); give --window 20"):
        check_person(model_dir, cut, tmp_path / "o", **kw)
    with pytest.raises(ConfigError, match="windows that short"):
        check_person(model_dir, true, tmp_path / "o", **{**kw, "window": 4})
    with pytest.raises(ConfigError, match="--compare nobody: not a built-in person"):
        check_person(model_dir, true, tmp_path / "o", compare=["nobody"], **kw)
    rc = main(["check-person", str(model_dir), "--demos", str(demos_dir), "--out", str(tmp_path / "o")])
    assert rc == 2 and "pick one with --label" in capsys.readouterr().err
    # lord:demos= itself never fits a code on held-out recordings: more K than train recordings is an error
    from harness.registry import make_user

    with pytest.raises(ConfigError, match=r"k = 7 demonstrations asked for, the person has 6 train"):
        make_user(f"lord:demos={true}", {"model": str(model_dir), "k": 7})
    held = tmp_path / "held_only"  # held-out recordings alone: nothing to fit on
    d.select(d.split == "test").save(held)
    with pytest.raises(ConfigError, match=r"the person has 0 train recording\(s\) \(and 2 held out"):
        make_user(f"lord:demos={held}", {"model": str(model_dir), "k": 1})
    rc = main(["check-person", str(model_dir), "--demos", str(true), "--out", str(tmp_path / "o"),
               "--label", "q"])
    assert rc == 2 and "no recordings of 'q'" in capsys.readouterr().err
