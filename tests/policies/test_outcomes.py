"""A learner's episodes summed up (spwrap.policies.outcomes): the rates of metrics.csv and of a
version's metrics, one rule for no episode, and the win statistics pfsp weighs."""

from __future__ import annotations

import json

from spwrap.policies.outcomes import SUMMARY_KEYS, count_outcome, summarize, win_stats


def outcome(winner, length=10, prey=1.0, opponents=None):
    return {
        "winner": winner,
        "length": length,
        "returns": {"prey": prey, "predator": -prey},
        "opponents": opponents or {},
    }


def test_summarize_averages_the_team_s_episodes():
    outs = [outcome("prey", 10, 2.0), outcome(None, 20, 0.0), outcome("predator", 30, -1.0)]
    m = summarize(outs, "prey")
    assert m == {
        "episodes": 3,
        "win_rate": 1 / 3,
        "draw_rate": 1 / 3,
        "mean_reward": 1 / 3,
        "mean_ep_length": 20.0,
    }
    assert summarize(outs, "predator")["mean_reward"] == -1 / 3


def test_no_episode_has_every_key_and_no_rate():
    m = summarize([], "prey")
    assert tuple(m) == SUMMARY_KEYS
    assert m["episodes"] == 0
    assert all(m[k] is None for k in SUMMARY_KEYS[1:])
    assert json.loads(json.dumps(m, allow_nan=False)) == m  # run.db holds plain JSON


def test_an_ensemble_counts_the_episode_for_each_member():
    stats: dict = {}
    count_outcome(stats, {"predator": "predator-p0-v0001&predator-p0-v0002"}, won=True)
    count_outcome(stats, {"predator": "predator-p0-v0001"}, won=False)
    assert stats == {"predator": {"predator-p0-v0001": (1, 2), "predator-p0-v0002": (1, 1)}}


def test_win_stats_counts_the_learner_s_wins_over_its_episodes():
    episodes = [
        ({"predator": "a"}, "prey"),
        ({"predator": "a"}, "predator"),
        ({"predator": "b"}, None),
    ]
    assert win_stats(episodes, "prey") == {"predator": {"a": (1, 2), "b": (0, 1)}}
    assert win_stats([], "prey") == {}
