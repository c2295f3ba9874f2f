"""The batched env's public API: names and sizes as mpe2, fresh draws, episode bookkeeping, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from arena.configs import load
from arena.configs.reference import mpe2_env
from arena.envs import MAX_CYCLES, make
from arena.scenarios import ENGINE_NAMES, NAMES, canonical_name, get, parse_list


@pytest.mark.parametrize("name", NAMES)
def test_agents_and_sizes_match_mpe2(name: str) -> None:
    reference = mpe2_env(name)
    env = make(name, num_envs=3)
    assert env.agents == reference.possible_agents
    for agent in env.agents:
        assert env.obs_dims[agent] == reference.observation_space(agent).shape[0]
        assert env.act_dims[agent] == reference.action_space(agent).shape[0]
    assert set(env.normal_team) | set(env.adversary_team) == set(env.agents)
    assert len(env.adversary_team) == 1  # the paper: every scenario has exactly one adversary


def test_roles_follow_the_paper() -> None:
    assert get("predator-prey").normal_team == ("adversary_0", "adversary_1", "adversary_2")
    assert get("predator-prey").adversary_team == ("agent_0",)
    assert get("covert-communication").normal_team == ("alice_0", "bob_0")
    assert get("keep-away").adversary_team == ("adversary_0",)
    assert get("physical-deception").normal_team == ("agent_0", "agent_1")


def test_cooperative_scenarios_are_all_normal_team() -> None:
    """Cooperative navigation has no adversary: its whole team is the normal team, and it stays out of the paper's
    scenarios (`all`), which training, cross-play and disruption take."""
    spec = get("simple_spread")
    assert spec.name == "cooperative-navigation" and spec.agents == spec.normal_team == ("agent_0", "agent_1",
                                                                                         "agent_2")
    assert spec.adversary_team == () and spec.name not in NAMES and spec.name in ENGINE_NAMES
    assert make("cooperative-navigation", 2).agents == list(mpe2_env("cooperative-navigation").possible_agents)


@pytest.mark.parametrize("continuous", [True, False])
@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_action_spaces_are_mpe2s(name: str, continuous: bool) -> None:
    """Each agent's own space, as mpe2 builds it from whether the agent moves and speaks."""
    reference = mpe2_env(name, continuous_actions=continuous)
    env = make(name, 2, continuous_actions=continuous)
    for agent in env.agents:
        space = reference.action_space(agent)
        assert (env.act_dims[agent] if continuous else env.action_counts[agent]) == (
            space.shape[0] if continuous else space.n), agent


def test_agents_that_do_not_move_or_speak() -> None:
    """Cooperative communication: the speaker (Box(3), Discrete(3)) never moves and the listener (Box(5),
    Discrete(5)) stays silent, whatever their actions; stacked Box actions of two widths are refused."""
    configs = load("cooperative-communication")[:8]
    for continuous in (True, False):
        env = make("cooperative-communication", 8, dtype=torch.float64, continuous_actions=continuous)
        env.reset(configs)
        start = env.state.agent_pos.clone()
        g = torch.Generator().manual_seed(0)
        for _ in range(5):
            if continuous:
                actions = {"speaker_0": torch.rand(8, 3, generator=g, dtype=torch.float64),
                           "listener_0": torch.rand(8, 5, generator=g, dtype=torch.float64)}
            else:
                actions = {"speaker_0": torch.randint(3, (8,), generator=g),
                           "listener_0": torch.randint(5, (8,), generator=g)}
            env.step(actions)
        assert torch.equal(env.state.agent_pos[0], start[0]) and not torch.equal(env.state.agent_pos[1], start[1])
        assert (env.state.comm[1] == 0).all() and (env.state.comm[0] != 0).any()
    with pytest.raises(ValueError, match=r"speaker_0 is outside Discrete\(3\)"):
        env.step(torch.tensor([[3, 0]] * 8))
    continuous_env = make("cooperative-communication", 8, dtype=torch.float64)
    continuous_env.reset(configs)
    with pytest.raises(ValueError, match=r"different widths \{'speaker_0': 3, 'listener_0': 5\}: pass a dict"):
        continuous_env.step(torch.zeros(8, 2, 5, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"speaker_0 has shape \(8, 5\), expected \(8, 3\)"):
        continuous_env.step({agent: torch.zeros(8, 5, dtype=torch.float64) for agent in continuous_env.agents})


def test_names_and_aliases() -> None:
    for alias in ("simple_crypto", "simple_crypto_v3", "covert-communication", "covert_communication"):
        assert canonical_name(alias) == "covert-communication"
    assert parse_list("all") == list(NAMES)
    assert parse_list("simple_tag, keep-away,simple_tag_v3") == ["predator-prey", "keep-away"]
    with pytest.raises(ValueError, match=r"unknown scenario 'simple_line'.*keep-away \(simple_push_v3\)"):
        make("simple_line")
    with pytest.raises(ValueError, match="no scenario"):
        parse_list(" , ")


@pytest.mark.parametrize("name", ENGINE_NAMES)
def test_episode_shapes_and_truncation(name: str) -> None:
    env = make(name, num_envs=5, seed=1)
    obs = env.reset()
    for agent in env.agents:
        assert obs[agent].shape == (5, env.obs_dims[agent]) and obs[agent].dtype == torch.float32
        assert obs[agent].is_contiguous()
    actions = {agent: torch.rand(5, env.act_dims[agent]) for agent in env.agents}
    for t in range(MAX_CYCLES):
        obs, rewards, terminated, truncated = env.step(actions)
        assert not terminated.any()
        assert bool(truncated.all()) == (t == MAX_CYCLES - 1) and bool(truncated.any()) == (t == MAX_CYCLES - 1)
        assert all(r.shape == (5,) for r in rewards.values())
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(actions)
    env.reset()
    env.step(actions)  # a new episode after reset


def test_team_reward_is_the_normal_team_mean() -> None:
    env = make("predator-prey", num_envs=8, dtype=torch.float64, seed=0)
    env.reset(load("predator-prey")[:8])
    step = env.step(torch.ones(8, 4, 5, dtype=torch.float64))
    expected = (step.rewards["adversary_0"] + step.rewards["adversary_1"] + step.rewards["adversary_2"]) / 3
    torch.testing.assert_close(env.team_reward(step.rewards), expected)


def test_stacked_and_dict_actions_agree() -> None:
    configs = load("physical-deception")[:16]
    actions = torch.rand(16, 3, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    a, b = make("physical-deception", 16, dtype=torch.float64), make("physical-deception", 16, dtype=torch.float64)
    a.reset(configs)
    b.reset(configs)
    stacked = a.step(actions)
    as_dict = b.step({agent: actions[:, i] for i, agent in enumerate(b.agents)})
    for agent in a.agents:  # exact: the same actions reach the same code on the same machine
        torch.testing.assert_close(stacked.obs[agent], as_dict.obs[agent], rtol=0, atol=0)


@pytest.mark.parametrize("name", NAMES)
def test_fresh_draws_follow_mpe2_reset_distribution(name: str) -> None:
    spec = get(name)
    n = 20000
    env = make(name, n, dtype=torch.float64, seed=123)
    state = env.sample_state(n)
    reference = load(name)  # an independent sample of the same distribution, from mpe2's own reset
    assert state.agent_pos.abs().max() <= 1.0
    assert state.landmark_pos.abs().max() <= spec.landmark_range
    for drawn, expected in ((state.agent_pos, reference.agent_pos), (state.landmark_pos, reference.landmark_pos)):
        drawn = drawn.permute(2, 0, 1).numpy()
        # uniform on [-r, r]: mean 0, standard deviation r / sqrt(3), per entity and coordinate
        assert np.abs(drawn.mean(0)).max() < 0.03
        np.testing.assert_allclose(drawn.std(0), expected.std(0), atol=0.04)
    if spec.has_goal:
        assert abs(state.goal.double().mean().item() - 0.5) < 0.02
    if spec.has_key:
        assert abs(state.key.double().mean().item() - 0.5) < 0.02
        assert abs((state.goal == state.key).double().mean().item() - 0.5) < 0.02  # independent draws
    else:
        assert (state.key == -1).all()


def test_fresh_draws_are_seeded_and_never_the_evaluation_set() -> None:
    a, b, c = (make("keep-away", 100, dtype=torch.float64, seed=s) for s in (5, 5, 6))
    first = a.reset()["agent_0"]
    torch.testing.assert_close(first, b.reset()["agent_0"], rtol=0, atol=0)
    assert not torch.equal(first, c.reset()["agent_0"])
    assert not torch.equal(first, a.reset()["agent_0"])  # the generator moves on
    evaluation = torch.tensor(load("keep-away").agent_pos)
    drawn = a.sample_state(100).agent_pos.permute(2, 0, 1)
    assert not (drawn[:, None] == evaluation[None]).all(-1).all(-1).any()


def test_bad_actions_name_the_agent() -> None:
    env = make("predator-prey", num_envs=4)
    env.reset()
    good = {agent: torch.rand(4, 5) for agent in env.agents}
    cases = [
        ({**good, "agent_0": torch.rand(4, 4)}, "action of agent_0 has shape"),
        ({**good, "adversary_1": torch.rand(4, 5, dtype=torch.float64)}, "action of adversary_1 has dtype"),
        ({**good, "adversary_2": torch.rand(4, 5).numpy()}, "action of adversary_2 must be a torch.Tensor"),
        ({k: v for k, v in good.items() if k != "adversary_0"}, "no action for agent adversary_0"),
        ({**good, "agent_1": torch.rand(4, 5)}, "unknown agents"),
        ({**good, "adversary_2": torch.full((4, 5), float("nan"))}, "action of adversary_2 contains NaN"),
        ({**good, "agent_0": torch.full((4, 5), float("inf"))}, "action of agent_0 contains NaN or infinity"),
        (torch.rand(4, 4, 4), "stacked actions must have shape"),
    ]
    for actions, message in cases:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    assert env.t == 0  # nothing was applied
    with pytest.raises(TypeError):
        env.step([good[a] for a in env.agents])
    if torch.cuda.is_available():
        with pytest.raises(ValueError, match="action of agent_0 is on cuda"):
            env.step({**good, "agent_0": good["agent_0"].cuda()})


def test_a_rejected_step_leaves_the_state_untouched() -> None:
    env = make("keep-away", num_envs=2)
    env.reset()
    before = env.state
    actions = torch.rand(2, 2, 5)
    actions[1, 0, 3] = float("nan")
    with pytest.raises(ValueError, match="adversary_0"):
        env.step(actions)
    assert env.state is before


def test_bad_construction() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        make("keep-away", num_envs=0)
    with pytest.raises(ValueError, match="dtype"):
        make("keep-away", dtype=torch.float16)
    with pytest.raises(ValueError, match="unknown profile"):
        make("keep-away", profile="mpe3")
    with pytest.raises(RuntimeError, match="reset"):
        make("keep-away").step(torch.rand(1, 2, 5))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("name", NAMES)
def test_cuda_matches_cpu(name: str) -> None:
    spec = get(name)
    configs = load(name)[:256]
    actions = torch.rand(25, 256, spec.num_agents, spec.act_dim, dtype=torch.float64)
    results = []
    for device in ("cpu", "cuda"):
        env = make(name, 256, dtype=torch.float64, device=device)
        env.reset(configs)
        for t in range(25):
            step = env.step(actions[t].to(device))
        results.append({agent: obs.cpu() for agent, obs in step.obs.items()})
    # float64 on both devices: their kernels round apart by ulps, which 25 steps grow to ~1e-12 (as torch against
    # mpe2 in tests/test_exactness.py, where an ulp on every action moves a rollout by under 1e-12)
    for agent in spec.agents:
        torch.testing.assert_close(results[1][agent], results[0][agent], rtol=0, atol=1e-9)
