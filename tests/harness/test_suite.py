"""Suite files: schema, file:line errors, the product of the lists, filters and identities."""

from __future__ import annotations

from pathlib import Path

import pytest
from batch_doubles import TINY_SCENARIO

from harness.errors import ConfigError
from harness.suite import SuiteCriterion, load_suite, suite_from_text

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def scen(tmp_path):
    d = tmp_path / "sc"
    d.mkdir()
    for name, tags in (("room_a", "tiny, first"), ("room_b", "tiny"), ("hall_c", "narrow")):
        (d / f"{name}.yaml").write_text(TINY_SCENARIO.format(name=name, tags=tags))
    return tmp_path


def _suite(root: Path, text: str, build: bool = False):
    f = root / "suite.yaml"
    f.write_text(text)
    return load_suite(f, check=False, build=build)


BASE = """\
name: t
scenarios: [sc/room_a.yaml]
users: [planner]
arbiters: [passthrough]
"""


def test_the_runner_takes_the_product_of_the_lists(scen):
    s = _suite(
        scen,
        """\
name: t
scenarios: ["sc/room_*.yaml", sc/hall_c.yaml]
users: [planner, {name: planner, params: {speed: 0.5}}]
arbiters: [passthrough, {name: passthrough, label: again}]
seeds: [3, 4]
repetitions: 2
""",
    )
    assert [x.name for x in s.scenarios] == ["room_a", "room_b", "hall_c"]
    assert [u.label for u in s.users] == ["planner", "planner(speed=0.5)"]
    eps = s.episodes()
    assert len(eps) == 3 * 2 * 2 * 2 * 2
    assert len({e.episode_id for e in eps}) == len(eps)
    assert {(e.seed, e.repetition) for e in eps} == {(3, 0), (3, 1), (4, 0), (4, 1)}
    # identities are stable: the same file gives the same ids
    again = _suite(scen, (scen / "suite.yaml").read_text())
    assert [e.episode_id for e in again.episodes()] == [e.episode_id for e in eps]
    assert [e.config_hash for e in again.episodes()] == [e.config_hash for e in eps]


def test_params_change_the_identity(scen):
    a = _suite(
        scen, BASE.replace("users: [planner]", "users: [{name: planner, label: p, params: {speed: 0.5}}]")
    )
    b = _suite(
        scen, BASE.replace("users: [planner]", "users: [{name: planner, label: p, params: {speed: 0.6}}]")
    )
    assert a.episodes()[0].episode_id != b.episodes()[0].episode_id


def test_filters_tags_include_exclude(scen):
    s = _suite(
        scen,
        """\
name: t
scenarios: ["sc/*.yaml"]
users: [planner, {name: planner, label: other}]
arbiters: [passthrough, {name: passthrough, label: b2}]
filters:
  tags: [tiny]
  include: [{user: planner}, {arbiter: b2}]
  exclude: [{scenario: room_b, arbiter: b2}]
""",
    )
    cells = {(sc.name, u.label, a.label) for sc, u, a in s.cells()}
    assert cells == {
        ("room_a", "planner", "passthrough"),
        ("room_a", "planner", "b2"),
        ("room_a", "other", "b2"),
        ("room_b", "planner", "passthrough"),
    }


def test_override_is_merged_into_every_scenario(scen):
    s = _suite(scen, BASE + "override: {time_limit: 3, termination: {stop_on_collision: true}}\n")
    sc = s.scenarios[0].build()
    assert sc.time_limit == 3 and sc.termination.stop_on_collision is True
    assert sc.goal.x == 3.6  # the rest is kept
    assert s.timeout_for(s.scenarios[0]) == 60 + 2 * 3


def test_scenario_paths_are_relative_to_the_suite_file(scen, monkeypatch):
    monkeypatch.chdir("/")
    s = _suite(scen, BASE)
    assert Path(s.scenarios[0].file) == scen / "sc" / "room_a.yaml"


def test_lord_demos_path_is_resolved_against_the_suite_file_and_keeps_its_label(scen):
    s = _suite(scen, BASE.replace("users: [planner]", "users: [lord:demos=demos/bob.npz]"))
    (u,) = s.users
    assert u.label == "lord:demos=demos/bob.npz"
    assert u.name == f"lord:demos={(scen / 'demos' / 'bob.npz').resolve()}"


@pytest.mark.parametrize(
    "text, line, fragment",
    [
        (BASE + "repetitons: 3\n", 5, "unknown key 'repetitons'; did you mean 'repetitions'?"),
        (BASE + "filters: {exlude: []}\n", 5, "did you mean 'exclude'?"),
        (
            BASE.replace("users: [planner]", "users: [{name: planner, parms: {}}]"),
            3,
            "did you mean 'params'?",
        ),
        (BASE + "criteria:\n  - {rate: collision, max: 0.1, min: 0.0}\n", 6, "exactly one of max/min"),
        (BASE + "criteria:\n  - {rate: collisions, max: 0.1}\n", 6, "collisions"),
        (BASE + "seeds: [1, 1]\n", 5, "distinct"),
        (BASE + "repetitions: 0\n", 5, "repetitions"),
        (BASE.replace("sc/room_a.yaml", "sc/nope.yaml"), 2, "no scenario file 'sc/nope.yaml'"),
        (BASE.replace("sc/room_a.yaml", '"sc/zz*.yaml"'), 2, "matches no file"),
        (BASE + "filters: {tags: [none_such]}\n", 5, "no cell"),
        (
            BASE.replace("arbiters: [passthrough]", "arbiters: [passthrough, passthrough]"),
            4,
            "duplicate arbiter",
        ),
        (BASE + "override: {time_limit: -1}\n", 5, "override.time_limit"),
        (BASE + "override: {time_limt: 3}\n", 5, "'time_limt'; did you mean 'time_limit'? Valid keys"),
    ],
)
def test_errors_name_file_line_and_what_is_valid(scen, text, line, fragment):
    with pytest.raises(ConfigError) as e:
        _suite(scen, text)
    msg = str(e.value)
    assert f"suite.yaml:{line}" in msg, msg
    assert fragment in msg, msg


def test_unknown_component_fails_at_load_with_the_known_names(scen):
    with pytest.raises(ConfigError) as e:
        _suite(scen, BASE.replace("arbiters: [passthrough]", "arbiters: [pasthrough]"), build=True)
    msg = str(e.value)
    assert "suite.yaml:4" in msg and "did you mean 'passthrough'" in msg


def test_bad_component_params_fail_at_load(scen):
    with pytest.raises(ConfigError) as e:
        _suite(
            scen, BASE.replace("users: [planner]", "users: [{name: planner, params: {sped: 1}}]"), build=True
        )
    assert "suite.yaml:3" in str(e.value) and "sped" in str(e.value)


def test_a_user_whose_parameters_do_not_suit_a_scenario_fails_at_load(scen):
    # a tremor band above the Nyquist frequency of the scenario's control rate: caught by the user's reset,
    # before the batch, instead of every episode of that user being recorded as an error
    users = "users: [planner, {name: synthetic:tremor, params: {band: [4.0, 6.0]}, label: fast}]"
    with pytest.raises(ConfigError) as e:
        _suite(scen, BASE.replace("users: [planner]", users), build=True)
    msg = str(e.value)
    assert "suite.yaml:3" in msg and "user 'fast' cannot drive scenario 'room_a'" in msg and "Nyquist" in msg
    assert "users[1].params (tremor.band)" in msg and "expected" in msg
    # a band below it loads, and so does the unfit user when the filters keep it off that scenario
    ok = users.replace("[4.0, 6.0]", "[3.0, 3.5]")
    assert len(_suite(scen, BASE.replace("users: [planner]", ok), build=True).users) == 2
    off = BASE.replace("users: [planner]", users) + "filters: {exclude: [{user: fast}]}\n"
    assert [u.label for _, u, _ in _suite(scen, off, build=True).cells()] == ["planner"]


def test_a_suite_must_be_a_mapping():
    with pytest.raises(ConfigError, match="mapping"):
        suite_from_text("- a\n- b\n", file="x.yaml")


def test_default_criteria_and_display_names():
    c = SuiteCriterion(rate="collision", bound="upper", max=0.05)
    assert c.display_name() == "collision upper bound <= 0.05"
    assert c.applies("any", "user", "arb")
    assert not SuiteCriterion(rate="pass", min=1, arbiter="mpc*").applies("s", "u", "cbf")


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios" / "suites").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_suite_validates(path):
    pytest.importorskip("harness.feasibility", reason="the feasibility check has not landed yet")
    s = load_suite(path, check=True)
    assert s.episodes()


def test_the_suite_example_of_docs_batch_md_validates(tmp_path, monkeypatch):
    """docs/batch.md's suite file, with its paths made real: every component builds."""
    import shutil

    doc = (ROOT / "docs" / "batch.md").read_text()
    text = doc.split("## The suite file", 1)[1].split("```yaml\n", 1)[1].split("```", 1)[0]
    for f in (ROOT / "scenarios").glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    (tmp_path / "suites" / "demos").mkdir(parents=True)
    few_shot = ROOT / "style_models" / "pretrained" / "few_shot"
    shutil.copy(few_shot / "noisy" / "demos.npz", tmp_path / "suites" / "demos" / "bob.npz")
    (tmp_path / "lab" / "my_lab").mkdir(parents=True)
    (tmp_path / "lab" / "my_lab" / "__init__.py").write_text("")
    (tmp_path / "lab" / "my_lab" / "arbiters.py").write_text(
        "class VfhArbiter:\n"
        "    def reset(self, scenario): ...\n"
        "    def __call__(self, obs, user): return user\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path / "lab"))
    (tmp_path / "suites" / "nightly.yaml").write_text(text)
    s = load_suite(tmp_path / "suites" / "nightly.yaml", check=True)
    assert "tremor-strong" in {u.label for u in s.users}
    assert len(s.episodes()) == len(s.cells()) * 3 * 4
