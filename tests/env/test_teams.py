from __future__ import annotations

import pytest

from spwrap.env.rewards import thesis_rewards
from spwrap.env.teams import EpisodeResult, TeamSpec, higher_return
from spwrap.errors import TeamSpecError

AGENTS = ["adversary_0", "adversary_1", "agent_0"]


@pytest.mark.parametrize(
    "spec, expected",
    [
        (
            {"pred": "adversary_*", "prey": "agent_*"},
            {"pred": ["adversary_0", "adversary_1"], "prey": ["agent_0"]},
        ),
        (
            {"pred": ["adversary_1", "adversary_0"], "prey": ["agent_0"]},
            {"pred": ["adversary_0", "adversary_1"], "prey": ["agent_0"]},
        ),
        (
            {"pred": "adversary_0,adversary_1", "prey": "agent_?"},
            {"pred": ["adversary_0", "adversary_1"], "prey": ["agent_0"]},
        ),
    ],
)
def test_resolve(spec, expected):
    assert TeamSpec(spec).resolve(AGENTS) == expected


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ({"pred": "adversary_*", "prey": "good_*"}, "'good_*' matches no agent"),
        ({"pred": "adversary_*", "prey": "*_0"}, "is in both team"),
        ({"pred": "adversary_0", "prey": "agent_*"}, "are in no team"),
        ({"pred": [], "prey": "*"}, "has no agent pattern"),
        ({"all": "*"}, "at least two teams"),
    ],
)
def test_resolve_errors_list_agent_ids(spec, fragment):
    with pytest.raises(TeamSpecError) as exc:
        TeamSpec(spec).resolve(AGENTS)
    assert fragment in str(exc.value)
    assert "adversary_0, adversary_1, agent_0" in str(exc.value)


def test_outcome_prefers_env_winner_then_higher_return():
    teams = {"pred": ["a"], "prey": ["b"]}
    assert higher_return(EpisodeResult(teams, {"a": 5.0, "b": 1.0}, 3)) == "pred"
    assert higher_return(EpisodeResult(teams, {"a": 1.0, "b": 1.0}, 3)) is None
    res = EpisodeResult(teams, {"a": 5.0, "b": 1.0}, 3, final_infos={"a": {"winner": "prey"}})
    assert higher_return(res) == "prey"


def test_team_returns_are_means():
    res = EpisodeResult({"x": ["a", "b"], "y": ["c"]}, {"a": 1.0, "b": 3.0, "c": -1.0}, 1)
    assert res.team_returns() == {"x": 2.0, "y": -1.0}


@pytest.mark.parametrize(
    "caught, time_up, pred, prey",
    [(False, False, -1.0, 1.0), (True, False, 10.0, -10.0), (False, True, -10.0, 10.0)],
)
def test_thesis_reward_is_zero_sum(caught, time_up, pred, prey):
    r = thesis_rewards(["p0", "p1"], ["q0"], caught=caught, time_up=time_up)
    assert r == {"p0": pred, "p1": pred, "q0": prey}
