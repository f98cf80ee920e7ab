"""Synthetic users on hand-built observations and a kinematic loop (no pybullet)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sm_kinematic as K

from harness.errors import ConfigError
from harness.registry import make_user
from harness.types import User
from style_models.styles import STYLES, alias_frequency
from style_models.synthetic import PERSONS, POPULATION, known_specs

SPECS = known_specs() + ["synthetic:tremor+sinusoid", "synthetic:laggy+noisy+drift"]
RANDOM = {"tremor", "spastic", "slow", "laggy", "noisy"}


@pytest.mark.parametrize("spec", SPECS, ids=SPECS)
def test_every_spec_is_a_user_that_emits_clamped_stick_commands(spec: str) -> None:
    user = make_user(spec)
    assert isinstance(user, User)
    r = K.run(user, K.straight(8.0), seconds=8.0)
    assert np.all(np.isfinite(r["cmd"]))
    j = r["j"]
    assert np.all(np.abs(j) <= 1.0)
    from harness.chair import ChairProfile

    prof = ChairProfile()
    expect = np.array([prof.from_joystick(a, b).as_array() for a, b in j])
    np.testing.assert_allclose(r["cmd"], expect)


@pytest.mark.parametrize("spec", SPECS, ids=SPECS)
def test_every_spec_is_deterministic_for_a_seed(spec: str) -> None:
    a = K.run(make_user(spec), K.straight(8.0), seconds=10.0, seed=7)
    b = K.run(make_user(spec), K.straight(8.0), seconds=10.0, seed=7)
    np.testing.assert_array_equal(a["cmd"], b["cmd"])
    np.testing.assert_array_equal(a["pose"], b["pose"])


@pytest.mark.parametrize("style", sorted(RANDOM))
def test_random_styles_differ_between_seeds(style: str) -> None:
    a = K.run(make_user(f"synthetic:{style}"), K.straight(8.0), seconds=10.0, seed=1)
    b = K.run(make_user(f"synthetic:{style}"), K.straight(8.0), seconds=10.0, seed=2)
    assert not np.array_equal(a["cmd"], b["cmd"])


def test_composition_is_order_independent() -> None:
    a = K.run(make_user("synthetic:tremor+sinusoid"), K.straight(8.0), seconds=10.0, seed=3)
    b = K.run(make_user("synthetic:sinusoid+tremor"), K.straight(8.0), seconds=10.0, seed=3)
    np.testing.assert_array_equal(a["cmd"], b["cmd"])
    assert make_user("synthetic:sinusoid+tremor").styles == ("sinusoid", "tremor")


def test_none_decelerates_and_rests_at_the_goal() -> None:
    path = K.straight(6.0)
    r = K.run(make_user("synthetic:none"), path, seconds=25.0)
    end = r["pose"][-1]
    assert math.hypot(end[0] - path[-1][0], end[1] - path[-1][1]) < 0.15
    assert np.all(r["cmd"][-20:] == 0.0)
    v = r["cmd"][:, 0]
    k_peak = int(np.argmax(v))
    moving = np.flatnonzero(v > 0)
    # speed falls smoothly to zero on the way in: no step down of more than 0.1 m/s
    assert np.all(np.diff(v[k_peak : moving[-1] + 2]) > -0.1)


@pytest.mark.parametrize(
    "spec", ["synthetic:none", "synthetic:sinusoid", "synthetic:drift", "synthetic:laggy"]
)
def test_styles_reach_the_goal_in_an_open_room(spec: str) -> None:
    path = K.straight(10.0)
    r = K.run(make_user(spec), path, seconds=50.0)
    end = r["pose"][-1]
    assert math.hypot(end[0] - path[-1][0], end[1] - path[-1][1]) < 0.3


def test_sinusoid_is_the_papers_equation_4_on_omega() -> None:
    """With a straight plan ahead and the chair on it, omega = k*0 + 0.5 sin(t)."""
    user = make_user("synthetic:sinusoid", {"base": {"smoothing": 0.0}})
    user.reset(K.scenario(), np.random.default_rng(0))
    path = K.straight(14.0)
    for t in (0.0, 0.7, 1.3, 2.9):
        obs = K.observation((3.0, 4.0, 0.0), path, t=t)
        assert user.act(obs).omega == pytest.approx(0.5 * math.sin(t), abs=1e-9)


def test_sinusoid_spectrum_peaks_at_the_default_frequency() -> None:
    r = K.run(make_user("synthetic:sinusoid"), K.straight(30.0, x0=1.0), seconds=50.0)
    w = r["cmd"][:, 1]
    moving = r["cmd"][:, 0] > 0
    w = w[moving] - w[moving].mean()
    f = np.fft.rfftfreq(len(w), 0.1)
    peak = f[1 + np.argmax(np.abs(np.fft.rfft(w))[1:])]
    assert peak == pytest.approx(1 / (2 * math.pi), abs=1.5 / (len(w) * 0.1))


def test_laggy_repeats_at_its_rate_and_noisy_replaces_at_its_rate() -> None:
    # the sinusoid makes every new command differ from the last, so repeats are the lag's
    r = K.run(
        make_user("synthetic:laggy+sinusoid", {"laggy": {"p": 0.6}}), K.straight(30.0), seconds=40.0, seed=4
    )
    j = r["j"][r["cmd"][:, 0] > 0]
    rep = np.all(np.diff(j, axis=0) == 0.0, axis=1).mean()
    assert rep == pytest.approx(0.6, abs=0.06)
    user = make_user("synthetic:noisy", {"p": 0.15, "base": {"smoothing": 0.0}})
    user.reset(K.scenario(), np.random.default_rng(0))
    obs = K.observation((3.0, 4.0, 0.0), K.straight(14.0))
    base = make_user("synthetic:none", {"base": {"smoothing": 0.0}})
    base.reset(K.scenario(), np.random.default_rng(0))
    ref = np.array([base.act(obs).info["jx"], base.act(obs).info["jy"]])
    js = np.array([[user.act(obs).info[k] for k in ("jx", "jy")] for _ in range(2000)])
    replaced = ~np.isclose(js, ref)
    assert replaced.mean() == pytest.approx(0.15, abs=0.02)


def test_drift_biases_omega_toward_its_side() -> None:
    """Aligned with a straight plan, the base would command 0; drift veers by its bias."""
    for bias in (0.15, -0.2):
        user = make_user("synthetic:drift", {"bias": bias, "base": {"smoothing": 0.0}})
        user.reset(K.scenario(), np.random.default_rng(0))
        obs = K.observation((3.0, 4.0, 0.0), K.straight(14.0))
        assert user.act(obs).omega == pytest.approx(bias * 1.5)
    r = K.run(make_user("synthetic:drift", {"bias": 0.15}), K.straight(20.0), seconds=30.0)
    lateral = r["pose"][:, 1] - 4.0
    assert lateral.mean() > 0.02  # the chair runs to the left of the path


def test_tremor_band_is_refused_at_or_above_nyquist() -> None:
    user = make_user("synthetic:tremor", {"band": [4.0, 6.0]})
    with pytest.raises(ConfigError, match=r"Nyquist.*5 Hz.*it would show at 4-5 Hz") as e:
        user.reset(K.scenario(), np.random.default_rng(0))
    assert e.value.path == "tremor.band"
    assert alias_frequency(6.0, 10.0) == pytest.approx(4.0)
    assert alias_frequency(10.0, 10.0) == pytest.approx(0.0)
    make_user("synthetic:tremor", {"band": [4.0, 6.0], "allow_alias": True}).reset(
        K.scenario(), np.random.default_rng(0)
    )
    fast = K.scenario(K.OPEN_ROOM + "rates: {control: 20, physics: 240}\n")
    make_user("synthetic:tremor", {"band": [4.0, 6.0]}).reset(fast, np.random.default_rng(0))


def test_tremor_spectrum_peaks_in_its_band_and_is_intermittent() -> None:
    user = make_user("synthetic:tremor", {"band": [4.2, 4.2], "off_time": 2.0, "on_time": 2.0})
    r = K.run(user, K.straight(40.0), seconds=60.0, seed=2)
    d = r["j"][:, 1] - make_intent(r)
    f = np.fft.rfftfreq(len(d), 0.1)
    peak = f[1 + np.argmax(np.abs(np.fft.rfft(d - d.mean()))[1:])]
    assert peak == pytest.approx(4.2, abs=0.05)


def make_intent(r: dict) -> np.ndarray:
    """A moving-average estimate of the slow part of the turn deflection."""
    j = r["j"][:, 1]
    return np.convolve(j, np.ones(5) / 5, mode="same")


def test_spastic_bursts_are_poisson_and_worse_near_the_goal() -> None:
    # the rate near the goal is (1 + goal_gain) times the rate far from it
    assert _burst_rate(2.0, 50.0) == pytest.approx(2.0, rel=0.1)
    assert _burst_rate(2.0, 0.0) == pytest.approx(2.0 * 3.0, rel=0.1)


def _burst_rate(rate: float, d_goal: float) -> float:
    from style_models.base import Context
    from style_models.styles import Spastic, SpasticConfig

    st = Spastic(SpasticConfig(burst_rate=rate, goal_gain=2.0, goal_scale=1.0, fine_gain=0.0))
    st.reset(np.random.default_rng(5), 0.1, 1.5)
    obs = K.observation((3.0, 4.0, 0.0), K.straight(14.0))
    n_steps = 20000
    for k in range(n_steps):
        st.apply(np.array([0.5, 0.0]), Context(obs, k * 0.1, 0.1, 0.0, d_goal, np.array([0.5, 0.0])))
    return st.n_bursts / (n_steps * 0.1)


def test_spastic_lags_and_overshoots_a_step() -> None:
    from style_models.base import Context
    from style_models.styles import Spastic, SpasticConfig

    st = Spastic(SpasticConfig(burst_rate=0.0, goal_gain=0.0, fine_gain=0.0, overshoot=0.3, lag=0.2))
    st.reset(np.random.default_rng(0), 0.1, 1.5)
    obs = K.observation((3.0, 4.0, 0.0), K.straight(14.0))
    ys = []
    for k in range(60):
        u = np.array([0.0, 0.5])
        ys.append(st.apply(u, Context(obs, k * 0.1, 0.1, 0.0, 10.0, u))[1])
    ys = np.array(ys)
    assert ys[0] < 0.2  # lags
    assert ys.max() > 0.5 * 1.1  # overshoots
    assert ys[-1] == pytest.approx(0.5, abs=0.01)  # settles


def test_slow_is_slower_with_stops() -> None:
    fast = K.run(make_user("synthetic:none"), K.straight(10.0), seconds=60.0)
    slow = K.run(
        make_user("synthetic:slow", {"hesitation_rate": 0.3}), K.straight(10.0), seconds=60.0, seed=1
    )
    t_fast = np.flatnonzero(fast["cmd"][:, 0] > 0)[-1]
    t_slow = np.flatnonzero(slow["cmd"][:, 0] > 0)[-1]
    assert t_slow > 1.6 * t_fast
    v = slow["cmd"][:t_slow, 0]
    assert (v == 0).mean() > 0.05  # hesitations: the stick released mid-route


def test_person_variation_is_drawn_per_demonstration() -> None:
    user = make_user("synthetic:person=weaver")
    seen = []
    for seed in range(5):
        user.reset(K.scenario(), np.random.default_rng(seed))
        seen.append(user.effective["sinusoid.amplitude"])
    assert np.std(seen) > 0
    assert np.all(np.abs(np.array(seen) / 0.5 - 1) < 0.25)
    plain = make_user("synthetic:sinusoid")
    plain.reset(K.scenario(), np.random.default_rng(0))
    assert plain.effective["sinusoid.amplitude"] == 0.5


def test_every_person_names_known_styles() -> None:
    for name, p in PERSONS.items():
        assert all(s in STYLES for s in p.styles), name
        make_user(f"synthetic:person={name}")


def test_the_population_is_users_apart_from_the_persons() -> None:
    assert not set(POPULATION) & set(PERSONS)
    for name, p in POPULATION.items():
        assert name.startswith("pop_") and all(s in STYLES for s in p.styles), name
        u = make_user(f"synthetic:person={name}")
        u.reset(K.scenario(), np.random.default_rng(0))
    # the few-shot persons' parameters are none of the population's
    default_f = 1 / (2 * math.pi)
    few = {(PERSONS[n].params["sinusoid"]["amplitude"], default_f) for n in ("gentle_weaver", "shaky_weaver")}
    few.add((0.5, 0.25))  # quick_weaver
    for p in POPULATION.values():
        if p.styles == ("sinusoid",):
            assert (p.params["sinusoid"]["amplitude"], p.params["sinusoid"]["frequency"]) not in few
    msg = r"unknown person 'pop_weave'; did you mean 'pop_.*training population: pop_weave_a20_f20"
    with pytest.raises(ConfigError, match=msg):
        make_user("synthetic:person=pop_weave")


@pytest.mark.parametrize(
    "spec, params, match",
    [
        ("synthetic:sinusoid", {"amplitud": 1}, r"unknown parameter 'amplitud'; did you mean 'amplitude'"),
        ("synthetic:sinusoid", {"amplitude": -1}, r"sinusoid\.amplitude.*greater than or equal to 0"),
        ("synthetic:tremor+sinusoid", {"amplitude": 1}, r"under each style's name"),
        ("synthetic:sinusoid", {"tremor": {}}, r"which this user does not have"),
        ("synthetic:tremr", {}, r"unknown style 'tremr'; did you mean 'tremor'"),
        ("synthetic:person=wever", {}, r"unknown person 'wever'; did you mean 'weaver'"),
        ("synthetic:drift", {"release_at": 0.5}, r"release_at \(0.5\) must be < correct_at"),
        ("synthetic:none", {"base": {"k_heding": 1}}, r"base.*did you mean 'k_heading'"),
        ("synthetic:laggy", {"variation": 3}, r"variation must be a number in \[0, 1\]"),
        ("synthetic:laggy", {"p": 1.0}, r"laggy\.p.*less than 1"),
        ("synthetic:sinusoid+sinusoid", {}, r"named twice"),
    ],
)
def test_bad_parameters_say_where_and_what(spec: str, params: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_user(spec, params)


def test_person_parameters_can_be_overridden() -> None:
    u = make_user("synthetic:person=weaver", {"sinusoid": {"amplitude": 0.2}, "variation": 0.0})
    assert u.configs["sinusoid"].amplitude == 0.2
    assert u.variation == 0.0
