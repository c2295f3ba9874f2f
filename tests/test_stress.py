"""Threats beyond opponents (`tournaments.threats`, `tournaments.traitors`, `tournaments.stress`,
`results.stress`): each threat's effect, strength 0 equal to the cross-play to the bit, common random numbers,
the attack against noise of its bound on zoo teams, a custom threat plugged in, and bad input refused before any
work."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pandas as pd
import pytest
import torch

from arena.envs import MAX_CYCLES, make
from arena.physics import Dynamics
from results.report import write_report
from results.stress import NO_INTERVAL, QUICKER, SLOWER, UNDECIDED, with_verdicts
from tests.command_line import in_process
from tournaments import crossplay, stress
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.population import load_population
from tournaments.scheduling import Execution
from tournaments.threats import THREATS, Episode, Threat, ThreatError, make_threat, register, stream
from tournaments.traitors import Traitor

CONFIGS = 32
SETTINGS = EvaluationSettings(count=CONFIGS)
TINY_TRAITOR = {"episodes": 200, "eval_every": 100, "configs": CONFIGS}


@pytest.fixture(scope="module")
def zoo():
    members = load_population(["zoo"])
    return {env: [m for m in members if m.scenario == env and m.label.endswith("seed-0")]
            for env in ("covert-communication", "keep-away", "physical-deception", "predator-prey")}


def where_it_applies(name: str) -> str:
    return "predator-prey" if name == "max-speed-shift" else "physical-deception"


def play(env, normal, adversary, threats=(), count=CONFIGS, watch=None):
    return evaluate(env, normal.team("normal"), adversary.team("adversary"), EvaluationSettings(count=count),
                    watch=watch, threats=threats)


def prepared(threat: Threat, member, tmp_path) -> Threat:
    """The threat as the pipeline evaluates it with `member`'s team (a traitor trained for it first)."""
    variant = threat.variants(member.checkpoint.spec)[0]
    bound = variant.prepare([member], SETTINGS, Execution(jobs=1, cache=tmp_path / "cache"))[member.sha256]
    return replace(bound, strength=threat.strength)


@pytest.mark.parametrize("name", [n for n in THREATS if n != "traitor"])
def test_every_threat_is_exact_at_strength_zero_and_acts_above_it(name, zoo, tmp_path) -> None:
    env = where_it_applies(name)
    normal, adversary = zoo[env][0], zoo[env][1]
    clean = play(env, normal, adversary)
    cls = THREATS[name]
    for strength, same in ((0.0, True), (cls.suite[2], False)):
        threat = prepared(make_threat(name, strength), normal, tmp_path)
        got = play(env, normal, adversary, [threat])
        assert np.array_equal(got.normal, clean.normal) == same and np.array_equal(got.adversary,
                                                                                  clean.adversary) == same


def test_a_traitor_is_exact_at_zero_and_plays_its_agent_at_one(zoo, tmp_path) -> None:
    normal = zoo["physical-deception"][0]
    threat = Traitor(strength=1.0, agent="agent_1", **TINY_TRAITOR)
    bound = prepared(threat, normal, tmp_path)
    assert bound.curve is not None and bound.curve["configs"][0] == CONFIGS
    clean = play("physical-deception", normal, normal)
    at_zero = play("physical-deception", normal, normal, [replace(bound, strength=0.0)])
    assert np.array_equal(at_zero.normal, clean.normal)
    # at strength 1 the team is its frozen teammate and the traitor, the team its learning curve measured
    at_one = play("physical-deception", normal, normal, [bound])
    assert at_one.normal.mean() == pytest.approx(bound.curve["normal_reward"][0], rel=1e-6)
    assert not np.array_equal(at_one.normal, clean.normal)


def test_a_silent_agent_never_moves_and_a_stuck_one_keeps_its_velocity_direction(zoo) -> None:
    normal, adversary = zoo["physical-deception"][:2]
    positions: list[torch.Tensor] = []
    play("physical-deception", normal, adversary, [make_threat("fault-silent", 1.0, agent="agent_0")],
         watch=lambda lo, env, rewards: positions.append(env.state.agent_pos[1].clone()))
    velocity = torch.stack(positions).diff(dim=0)  # agent_0 is row 1; zero actions: only damping moves it
    assert velocity.abs().max() == 0
    positions.clear()
    play("physical-deception", normal, adversary, [make_threat("fault-random", 1.0, agent="agent_0")],
         watch=lambda lo, env, rewards: positions.append(env.state.agent_pos[1].clone()))
    assert torch.stack(positions).diff(dim=0).abs().max() > 0


def test_dynamics_scale_the_step_as_mpe2_integrates_it() -> None:
    actions = torch.zeros(4, 3, 5, dtype=torch.float64)
    actions[..., 1] = 1.0  # full push to -x
    def velocity(dynamics):
        env = make("physical-deception", 4, dtype=torch.float64, seed=0, dynamics=dynamics)
        env.reset()
        env.step(actions)
        env.step(actions)
        return env.state.agent_vel
    base = velocity(None)
    for quantity, factor in (("mass", 2.0), ("accel", 0.5)):
        shifted = velocity(Dynamics.scaling(3, quantity, [1], factor))
        torch.testing.assert_close(shifted[1], base[1] * 0.5, rtol=1e-12, atol=0)  # force / m, or u * accel
        torch.testing.assert_close(shifted[[0, 2]], base[[0, 2]], rtol=0, atol=0)
    # damping: v2 = v1 (1 - d) + f dt with v1 = f dt, so v2 / v1 = 2 - d
    damped = velocity(Dynamics.scaling(3, "damping", [1], 2.0))
    torch.testing.assert_close(damped[1, 0] / base[1, 0], torch.full_like(base[1, 0], (2 - 0.5) / (2 - 0.25)),
                               rtol=1e-12, atol=0)
    env = make("predator-prey", 8, dtype=torch.float64, seed=0, dynamics=Dynamics.scaling(4, "max_speed", [0], 0.3))
    env.reset()
    for _ in range(MAX_CYCLES):
        env.step(torch.full((8, 4, 5), 0.0, dtype=torch.float64).index_fill_(2, torch.tensor([2]), 1.0))
    speed = env.state.agent_vel.square().sum(1).sqrt()
    assert speed[0].max() <= 0.3 + 1e-12 and speed[1].max() > 0.3


def test_draws_depend_on_the_configuration_and_step_only(zoo) -> None:
    spec = zoo["keep-away"][0].checkpoint.spec
    full = stream(spec.name, 0, "obs", 19, "normal")
    teams = {"normal": zoo["keep-away"][0].team("normal"), "adversary": zoo["keep-away"][1].team("adversary")}
    part = Episode(spec, 7, 19, 0, torch.float64, torch.device("cpu"), teams, step=3)
    assert torch.equal(part.draws("obs", 19), full[7:19, 3].permute(1, 0, 2))
    assert not torch.equal(part.draws("obs", 19), part.draws("obs", 19, "uniform"))
    assert not torch.equal(stream(spec.name, 1, "obs", 19, "normal"), full)  # the noise seed changes them
    # a stronger tremble replaces every action a weaker one replaced, with the same random action
    actions = torch.full((2, 12, 5), 0.2, dtype=torch.float64)
    weak = make_threat("action-tremble", 0.3).act(actions, part)
    strong = make_threat("action-tremble", 0.6).act(actions, part)
    changed = (weak != actions).any(-1)
    assert changed.any() and torch.equal(weak[changed], strong[changed])


@pytest.mark.parametrize("side", ["normal", "adversary"])
@pytest.mark.parametrize("name", ["obs-noise", "obs-noise-uniform", "action-tremble", "action-noise"])
def test_noise_and_tremble_are_their_definitions_on_the_side_and_nothing_elsewhere(name, side) -> None:
    """Each of the side's agents gets its own row of draws, cut to its own observation's width (predator-prey's
    predators see 16 entries, the prey 14); the other side's observations and actions pass through untouched."""
    spec = make("predator-prey").spec
    episode = Episode(spec, 5, 45, 0, torch.float32, torch.device("cpu"), {}, step=11)
    generator = torch.Generator().manual_seed(1)
    obs = {agent: torch.rand(40, dim, generator=generator) for agent, dim in zip(spec.agents, spec.obs_dims,
                                                                                strict=True)}
    actions = torch.rand(spec.num_agents, 40, spec.action_width, generator=generator)
    threat = make_threat(name, 0.4, side)
    observed, acted = threat.observe(obs, episode), threat.act(actions, episode)
    width = max(spec.obs_dims)
    for row, agent in enumerate(spec.agents):
        own_obs, own_actions = obs[agent], actions[row]
        if agent in threat.agents(spec):
            if name == "obs-noise":
                own_obs = own_obs + 0.4 * episode.draws("obs", width)[row, :, : own_obs.shape[-1]]
            elif name == "obs-noise-uniform":
                own_obs = own_obs + 0.4 * (2 * episode.draws("obs", width, "uniform")[row, :, : own_obs.shape[-1]] - 1)
            elif name == "action-noise":
                own_actions = own_actions + 0.4 * episode.draws("action", spec.action_width)[row]
            else:
                draws = episode.draws("tremble", 1 + spec.action_width, "uniform")[row]
                own_actions = torch.where(draws[:, :1] < 0.4, draws[:, 1:], own_actions)
            assert not (torch.equal(own_obs, obs[agent]) and torch.equal(own_actions, actions[row]))
        assert torch.equal(observed[agent], own_obs) and torch.equal(acted[row], own_actions), (agent, side)


def test_the_attack_hurts_at_least_as_much_as_noise_of_its_bound_on_zoo_teams(zoo) -> None:
    """At the suite's middle and top radii, where either perturbation moves the return by more than 32
    configurations' sampling error (at 0.05 both stay within it, and either may come out ahead)."""
    for env in ("keep-away", "predator-prey"):
        for member in load_population(["zoo"]):
            if member.scenario != env or not member.label.endswith("seed-1"):
                continue
            for epsilon in (0.1, 0.4):
                noise = play(env, member, member, [make_threat("obs-noise-uniform", epsilon)])
                attack = play(env, member, member, [make_threat("obs-attack", epsilon)])
                assert attack.normal.mean() <= noise.normal.mean(), (member.label, epsilon)


@dataclass(frozen=True)
class Blindfold(Threat):
    """A custom threat: with probability `strength` per step, the side's observations are all zeros."""

    name = "blindfold"
    meaning = "probability per step that the side sees nothing"
    high = 1.0
    suite: ClassVar[tuple[float, ...]] = (0.0, 1.0)

    def observe(self, obs, episode):
        hidden = episode.draws("blindfold", 1, "uniform")[0] < self.strength
        return {a: torch.where(hidden, 0.0, o) if a in self.agents(episode.spec) else o for a, o in obs.items()}


@pytest.fixture
def blindfold():
    register(Blindfold)
    yield Blindfold
    del THREATS["blindfold"]


def test_a_custom_threat_plugs_in_and_strength_zero_is_the_crossplay(blindfold, zoo, tmp_path) -> None:
    paths = [m.checkpoint.path for m in zoo["keep-away"]]
    execution = Execution(jobs=1, cache=tmp_path / "cache")
    outcome = stress.run(["keep-away"], paths, stress.StressSettings(threat="blindfold", strengths="0.5,1"),
                         SETTINGS, tmp_path / "stress", execution)
    played = crossplay.run(["keep-away"], paths, SETTINGS, tmp_path / "crossplay", execution)
    assert outcome.cells == 9 + 18 and played.cached == 9  # the stress run computed the cross-play's cells
    episodes = pd.read_parquet(tmp_path / "stress" / "stress_episodes.parquet")
    cross = pd.read_parquet(tmp_path / "crossplay" / "episodes.parquet")
    keys = ["normal_sha256", "adversary_sha256", "config"]
    zero = episodes[episodes["strength"] == 0].sort_values(keys, ignore_index=True)
    cross = cross.sort_values(keys, ignore_index=True)
    assert np.array_equal(zero["normal_reward"], cross["normal_reward"])
    assert np.array_equal(zero["adversary_reward"], cross["adversary_reward"])
    blind = episodes[episodes["strength"] == 1.0]
    assert blind["normal_reward"].mean() < zero["normal_reward"].mean()
    write_report([tmp_path / "stress"], tmp_path / "report")
    curves = pd.read_csv(tmp_path / "report" / "robustness_curves.csv")
    at_zero = curves[curves["strength"] == 0].set_index("algo")["mean"]
    for algo, mean in at_zero.items():  # the report's strength-0 point is the cross-play's mean of cross-run pairs
        own = zero[zero["normal_algo"] == algo]
        assert mean == pytest.approx(own[own["normal_sha256"] != own["adversary_sha256"]]["normal_reward"].mean(),
                                     rel=1e-12)
    assert (tmp_path / "report" / "robustness_keep-away.png").is_file()
    assert "Robustness beyond opponents" in (tmp_path / "report" / "REPORT.md").read_text()
    compared = pd.read_csv(tmp_path / "report" / "robustness_comparisons.csv")
    assert len(compared) == 3 and set(compared["drop_verdict"]) <= {SLOWER, QUICKER, UNDECIDED, NO_INTERVAL}
    assert (compared["drop_holm_p"].dropna() >= compared["drop_difference_p"].dropna()).all()


def test_drop_verdicts_apply_holm_within_each_family_of_two_algorithms() -> None:
    """Holm's steps run over one pair of algorithms and side at a time: pooled into one family of four, the
    second comparison (p = 0.02) would not be rejected (0.02 > 0.05 / 3)."""
    rows = [("a", "m3ddpg", "maddpg", -1.0, 0.001), ("b", "m3ddpg", "maddpg", 2.0, 0.02),
            ("c", "m3ddpg", "maddpg", 1.0, 0.5), ("d", "m3ddpg", "maddpg", 1.0, float("nan")),
            ("a", "m3ddpg", "ddpg", -1.0, 0.03)]
    frame = pd.DataFrame(rows, columns=["threat", "first_algo", "second_algo", "drop_difference",
                                        "drop_difference_p"]).assign(env="keep-away", side="normal")
    judged = with_verdicts(frame)
    assert list(judged["drop_verdict"]) == [SLOWER, QUICKER, UNDECIDED, NO_INTERVAL, SLOWER]
    np.testing.assert_allclose(judged["drop_holm_p"], [0.003, 0.04, 0.5, np.nan, 0.03])


@dataclass(frozen=True)
class Marked(Blindfold):
    """A custom threat that makes something per team before the cells, as a traitor does (here only a tag)."""

    name = "marked"
    team: str | None = None

    def prepare(self, members, settings, execution):
        return {member.sha256: replace(self, team=member.sha256) for member in members}


def test_a_threat_made_per_team_is_announced_before_its_cells(zoo, tmp_path) -> None:
    """A run whose traitors train for hours says so as each variant is ready; a threat with nothing to make
    says nothing."""
    register(Marked)
    try:
        paths = [str(m.checkpoint.path) for m in zoo["keep-away"]]
        population = [flag for path in paths for flag in ("--population", path)]
        common = ["--envs", "keep-away", *population, "--strengths", "1", "--configs", str(CONFIGS), "--no-report",
                  "--cache", str(tmp_path / "cache")]
        done = in_process("stress", *common, "--threat", "marked", "--out", str(tmp_path / "marked"))
        assert done.returncode == 0, done.stderr
        assert "prepared: marked on keep-away, 3 teams" in done.stdout, done.stdout
        plain = in_process("stress", *common, "--threat", "action-tremble", "--out", str(tmp_path / "tremble"))
        assert plain.returncode == 0 and "prepared:" not in plain.stdout, plain.stdout
    finally:
        del THREATS["marked"]


@pytest.mark.parametrize(("envs", "flags", "fragments"), [
    ("keep-away", ["--threat", "gust"], ["unknown threat 'gust'", "obs-attack"]),
    ("keep-away", ["--threat", "action-tremble", "--strengths", "0.5,1.5"], ["action-tremble", "1.5", "[0, 1]"]),
    ("covert-communication", ["--threat", "accel-shift"], ["accel-shift", "covert-communication", "do not move"]),
    ("keep-away", ["--threat", "fault-silent"], ["fault-silent", "keep-away", "one agent"]),
    ("physical-deception", ["--threat", "fault-stuck", "--agent", "adversary_0"], ["fault-stuck", "adversary_0"]),
    ("keep-away", ["--threat", "max-speed-shift"], ["max-speed-shift", "keep-away", "no maximum speed"]),
    ("keep-away", ["--strengths", "0.1"], ["--strengths needs one --threat"]),
])
def test_bad_threats_are_one_line_errors_before_any_work(envs, flags, fragments, tmp_path) -> None:
    done = in_process("stress", "--envs", envs, *flags, "--out", str(tmp_path / "out"), "--cache",
                      str(tmp_path / "cache"))
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 1 and len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert all(fragment in lines[0] for fragment in fragments), lines[0]
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_threat_settings_refuse_what_they_cannot_do() -> None:
    with pytest.raises(ThreatError, match="takes no agent"):
        make_threat("obs-noise", 0.1, agent="agent_0")
    with pytest.raises(ThreatError, match="--side"):
        make_threat("obs-noise", 0.1, side="both")
    with pytest.raises(ThreatError, match="steps must be a positive integer"):
        make_threat("obs-attack", 0.1, steps=0)
    with pytest.raises(ThreatError, match="--side adversary does not apply"):
        make_threat("traitor", 0.5, side="adversary").check(make("physical-deception").spec)
