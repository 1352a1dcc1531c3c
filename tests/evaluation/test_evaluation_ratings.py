from __future__ import annotations

import numpy as np
import pytest

from spwrap.errors import ConfigError
from spwrap.evaluation.ratings.elo import (
    OnlineElo,
    elo_expected,
    elo_ratings,
    elo_update,
    openskill_ratings,
)
from spwrap.evaluation.ratings.matrix import (
    alpha_rank,
    alpha_rank_single,
    nash_averaging,
    zero_sum_nash,
)

RPS = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


# --- Elo -----------------------------------------------------------------------------------
def test_elo_expected_and_update_by_hand():
    assert elo_expected(1000, 1000) == 0.5
    # 400 points apart: expected score 10/11
    assert elo_expected(1400, 1000) == pytest.approx(10 / 11)
    ra, rb = elo_update(1000, 1000, 1.0, k=32)
    assert (ra, rb) == (1016.0, 984.0)
    # upset: the weaker player wins and gains k * (1 - 1/11)
    ra, rb = elo_update(1000, 1400, 1.0, k=22)
    assert ra == pytest.approx(1000 + 22 * 10 / 11) and rb == pytest.approx(1400 - 22 * 10 / 11)
    # a draw between equals changes nothing
    assert elo_update(1200, 1200, 0.5, k=32) == (1200, 1200)


def test_elo_ratings_sequence_by_hand():
    r = elo_ratings([("a", "b", 1.0), ("a", "b", 1.0)], k=32, initial=1000)
    second = 32 * (1 - 1 / (1 + 10 ** (-32 / 400)))
    assert r["a"] == pytest.approx(1016 + second) and r["b"] == pytest.approx(984 - second)
    assert r["a"] + r["b"] == pytest.approx(2000)  # Elo is zero-sum
    with pytest.raises(ConfigError, match="k=0"):
        elo_ratings([], k=0)


def test_online_elo_new_version_starts_from_learner_rating():
    elo = OnlineElo(k=32, initial=1000)
    elo.add_version("predator-p0", "predator-p0-v0000")
    elo.add_version("prey-p0", "prey-p0-v0000")
    elo.record_outcome("predator-p0", "predator", {"prey": "prey-p0-v0000"}, "predator")
    assert elo.rating("predator-p0") == 1016.0
    assert elo.version_rating("prey-p0-v0000") == 984.0
    elo.add_version("predator-p0", "predator-p0-v0001")
    assert elo.version_rating("predator-p0-v0001") == 1016.0
    # the learner keeps moving; the saved version does not until it is played
    elo.record_outcome("predator-p0", "predator", {"prey": "prey-p0-v0000"}, None)
    assert elo.rating("predator-p0") < 1016.0
    assert elo.version_rating("predator-p0-v0001") == 1016.0
    # resume: the state round-trips
    again = OnlineElo(k=32)
    again.load_state_dict(elo.state_dict())
    assert again.rating("predator-p0") == elo.rating("predator-p0")
    assert again.versions == elo.versions
    with pytest.raises(ValueError):
        elo.record("predator-p0", "prey-p0-v0000", 2.0)


def test_online_elo_ensemble_plays_with_the_mean_of_its_members():
    elo = OnlineElo(k=32, initial=1000)
    elo.versions.update({"a": 1100.0, "b": 900.0})
    elo.record_outcome("predator-p0", "predator", {"prey": "a&b"}, "predator")
    assert elo.rating("predator-p0") == 1016.0  # against the mean, 1000
    assert elo.versions["a"] == 1084.0 and elo.versions["b"] == 884.0
    assert "a&b" not in elo.versions


def test_openskill_ranks_the_winner_higher_and_draws_stay_equal():
    r = openskill_ratings([("a", "b", 1.0)] * 5 + [("c", "d", 0.5)])
    assert r["a"].mu > r["b"].mu and r["a"].ordinal > r["b"].ordinal
    assert r["c"].mu == pytest.approx(r["d"].mu)
    assert r["a"].sigma < 25 / 3  # uncertainty shrinks with games
    with pytest.raises(ConfigError, match="unknown openskill model 'Nope'"):
        openskill_ratings([("a", "b", 1.0)], model="Nope")


# --- Nash averaging ------------------------------------------------------------------------
def test_rock_paper_scissors_is_uniform_under_nash_averaging():
    na = nash_averaging(RPS)
    np.testing.assert_allclose(na.row_mix, [1 / 3] * 3, atol=1e-6)
    np.testing.assert_allclose(na.col_mix, [1 / 3] * 3, atol=1e-6)
    np.testing.assert_allclose(na.row_skill, 0.0, atol=1e-6)
    assert na.value == pytest.approx(0.0, abs=1e-9)


def test_nash_of_a_hand_solved_2x2_game():
    # row payoff [[3, -1], [-2, 1]]: p = (3/7, 4/7), q = (2/7, 5/7), value 1/7
    p, q, v = zero_sum_nash(np.array([[3.0, -1.0], [-2.0, 1.0]]))
    np.testing.assert_allclose(p, [3 / 7, 4 / 7], atol=1e-6)
    np.testing.assert_allclose(q, [2 / 7, 5 / 7], atol=1e-6)
    assert v == pytest.approx(1 / 7)


def test_nash_averaging_dominated_version_gets_no_mass_and_copies_share_it():
    # version 2 is dominated by version 0; version 3 is an exact copy of 1
    a = np.array([[0.5, -0.5], [-0.5, 0.5], [0.4, -0.6], [-0.5, 0.5]])
    na = nash_averaging(a)
    assert na.row_mix[2] == pytest.approx(0.0, abs=1e-6)
    assert na.row_mix[1] == pytest.approx(na.row_mix[3], abs=1e-5)  # maximum entropy
    assert na.row_mix[0] == pytest.approx(0.5, abs=1e-5)
    with pytest.raises(ConfigError, match="finite"):
        nash_averaging(np.array([[np.nan]]))


# --- alpha-rank ----------------------------------------------------------------------------
def test_alpha_rank_rps_uniform_single_and_two_populations():
    np.testing.assert_allclose(alpha_rank_single(RPS), [1 / 3] * 3, atol=1e-9)
    ma, mb = alpha_rank([RPS, -RPS])
    np.testing.assert_allclose(ma, [1 / 3] * 3, atol=1e-9)
    np.testing.assert_allclose(mb, [1 / 3] * 3, atol=1e-9)


def test_alpha_rank_two_strategies_closed_form():
    # population A: strategy 0 earns 1, strategy 1 earns 0, whatever B does; B is indifferent.
    a = np.array([[1.0, 1.0], [0.0, 0.0]])
    alpha, m = 2.0, 4
    ma, mb = alpha_rank([a, 1.0 - a], alpha=alpha, m=m)
    # fixation of the better mutant: (1 - e^-a)/(1 - e^-ma); of the worse: (1 - e^a)/(1 - e^ma)
    up = (1 - np.exp(-alpha)) / (1 - np.exp(-m * alpha))
    down = (1 - np.exp(alpha)) / (1 - np.exp(m * alpha))
    np.testing.assert_allclose(ma, [up / (up + down), down / (up + down)], atol=1e-9)
    np.testing.assert_allclose(mb, [0.5, 0.5], atol=1e-9)  # neutral drift: 1/m each way


def test_alpha_rank_rejects_bad_input():
    with pytest.raises(ConfigError, match="alpha=0"):
        alpha_rank_single(RPS, alpha=0)
    with pytest.raises(ConfigError, match="one payoff table per population"):
        alpha_rank([np.zeros((2, 2))])
