"""Learning (power law of practice), the factor-editing and the survey-answering policies."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from studytool.core.survey import SurveyItem
from studytool.errors import SimulationError
from studytool.sim.operator import (
    OperatorProfile,
    Practice,
    profile_from_mapping,
    skill,
)
from studytool.sim.policies import FactorEditingPolicy, SurveyPolicy
from studytool.types import FACTOR_NAMES, Factors, TrialSummary

PROF = replace(
    OperatorProfile(),
    learn_floor=0.6,
    learn_rate=0.5,
    precision_rate=0.5,
    transfer_retention=0.5,
    warmup_dip=0.1,
    prior_practice=0.0,
)


def _summary(collisions: int, time_s: float, *, fatal: bool = False) -> TrialSummary:
    return TrialSummary(
        outcome="fatal" if fatal else "success",
        time_s=time_s,
        collisions=collisions,
        fatal=fatal,
        jerk=1.0,
        mean_abs_wrench=(0.0,) * 6,
        factors=Factors(),
        alpha=(1.0,) * 6,
        mode="sc_user",
        n_ticks=100,
        rate_hz=100.0,
    )


def test_skill_follows_the_power_law_of_practice_by_hand() -> None:
    # n = 3 trials on this testbed: T-ratio = 0.6 + 0.4 * 4^-0.5 = 0.8 -> speed 1.25,
    # noise 4^-0.5 = 0.5
    s = skill(PROF, Practice(trials_before=3, trials_before_in_session=3, trials_on_testbed=3))
    assert s.speed == pytest.approx(1.25)
    assert s.noise == pytest.approx(0.5)
    # no practice: speed 1, noise 1
    s0 = skill(PROF, Practice())
    assert (s0.speed, s0.noise) == (pytest.approx(1.0), pytest.approx(1.0))


def test_a_new_testbed_and_a_new_session_cost_part_of_the_skill() -> None:
    # 15 trials on the old wire, first trial of session 4 on a new one: n = 0.5 * 15 = 7.5,
    # T-ratio = 0.6 + 0.4 / sqrt(8.5) = 0.737198 -> speed 1.356487, times (1 - 0.1) warm-up
    s = skill(PROF, Practice(trials_before=15, trials_on_testbed=0, session_index=3))
    assert s.speed == pytest.approx(0.9 / (0.6 + 0.4 / np.sqrt(8.5)), rel=1e-9)
    assert s.noise == pytest.approx(1.1 / np.sqrt(8.5), rel=1e-9)
    same_wire = skill(PROF, Practice(trials_before=15, trials_on_testbed=15, session_index=3))
    assert same_wire.speed > s.speed


def test_skill_is_a_pure_function_of_profile_and_practice() -> None:
    pr = Practice(trials_before=7, trials_before_in_session=2, trials_on_testbed=7, session_index=1)
    assert skill(PROF, pr) == skill(replace(PROF), Practice(7, 2, 7, 1))


def test_impossible_practice_counts_are_refused() -> None:
    with pytest.raises(SimulationError, match="trials_on_testbed"):
        Practice(trials_before=1, trials_on_testbed=2)
    with pytest.raises(SimulationError, match="trials_before"):
        Practice(trials_before=-1)


def test_sampled_profiles_are_seeded_and_rebuildable_from_a_mapping() -> None:
    from dataclasses import asdict

    a = OperatorProfile.sample(np.random.default_rng(5), robotics_experience=True)
    b = OperatorProfile.sample(np.random.default_rng(5), robotics_experience=True)
    assert a == b
    assert profile_from_mapping(asdict(a)) == a
    assert (
        a.prior_practice
        > OperatorProfile.sample(np.random.default_rng(5), robotics_experience=False).prior_practice
    )


def _changed(a: Factors, b: Factors) -> dict[str, float]:
    return {n: b.get(n) - a.get(n) for n in FACTOR_NAMES if abs(b.get(n) - a.get(n)) > 1e-12}


def test_many_collisions_ask_for_more_safety_or_depth_assistance() -> None:
    policy = FactorEditingPolicy(PROF)
    rng = np.random.default_rng(0)
    for _ in range(50):
        f = Factors()
        diff = _changed(f, policy.edit(f, _summary(5, 30.0), rng))
        assert 1 <= len(diff) <= 2
        up = [n for n, d in diff.items() if d > 0]
        assert len(up) == 1 and up[0] in ("safety", "depth")
        assert diff[up[0]] == pytest.approx(0.05)
        assert all(n == "speed" and d == pytest.approx(-0.05) for n, d in diff.items() if d < 0)


def test_a_slow_clean_trial_asks_for_more_speed() -> None:
    policy = FactorEditingPolicy(replace(PROF, edit_activity=1.0, target_time_s=30.0))
    rng = np.random.default_rng(1)
    for _ in range(20):
        diff = _changed(Factors(), policy.edit(Factors(), _summary(0, 45.0), rng))
        assert diff.get("speed") == pytest.approx(0.05)
        assert set(diff) <= {"speed", "responsiveness"}


def Item(iid: str, low: int, high: int, kind: str, step: int = 1) -> SurveyItem:
    return SurveyItem(id=iid, text=iid, low=low, high=high, step=step, kind=kind)


ITEMS = [Item("skill", 1, 10, "skill"), Item("difficulty", 1, 10, "difficulty")]


def test_survey_ratings_follow_own_performance_and_stay_on_the_scale() -> None:
    policy = SurveyPolicy(replace(PROF, target_time_s=30.0, survey_bias=0.0))
    rng = np.random.default_rng(2)
    good = [policy.answer(ITEMS, [_summary(0, 20.0)] * 5, rng) for _ in range(200)]
    bad = [policy.answer(ITEMS, [_summary(6, 50.0)] * 5, rng) for _ in range(200)]
    assert np.mean([a["skill"] for a in good]) > np.mean([a["skill"] for a in bad]) + 3
    assert np.mean([a["difficulty"] for a in good]) < np.mean([a["difficulty"] for a in bad]) - 3
    assert all(1 <= v <= 10 for a in good + bad for v in a.values())


def test_survey_answers_land_on_the_step_of_the_scale() -> None:
    # raw NASA-TLX: 0-100 in steps of 5 (the shipped instrument made simulate raise)
    tlx = [Item("mental", 0, 100, "workload", step=5), Item("perf", 0, 100, "success", step=5)]
    rng = np.random.default_rng(3)
    answers = [SurveyPolicy(PROF).answer(tlx, [_summary(k % 4, 25.0)], rng) for k in range(200)]
    values = [v for a in answers for v in a.values()]
    assert all(0 <= v <= 100 and v % 5 == 0 for v in values)
    assert len(set(values)) > 3  # not stuck on one point


def test_a_survey_item_with_an_empty_scale_is_refused() -> None:
    with pytest.raises(SimulationError, match="q1"):
        SurveyPolicy(PROF).answer([Item("q1", 5, 5, "skill")], [], np.random.default_rng(0))


def test_a_learn_floor_outside_its_range_is_refused_naming_the_bad_value() -> None:
    with pytest.raises(SimulationError, match=r"learn_floor must be in \(0, 1\], got 1\.5"):
        OperatorProfile(learn_floor=1.5)
