"""A team trained with TorchRL, exported to ONNX, imported into the arena and played against the model zoo.

    pip install -e ".[examples]"          # torchrl and torch.onnx's exporter (onnxscript)
    python examples/torchrl_roundtrip.py [--env predator-prey] [--frames 10000] [--out runs/torchrl-roundtrip]

1. TorchRL wraps the arena's PettingZoo view (`arena.envs.to_pettingzoo`) with its `PettingZooWrapper`, one
   group per side, and trains both sides with independent DDPG (TorchRL's `DDPGLoss`; per side a
   `MultiAgentMLP` actor with one network per agent, a `TanhDelta` squash into the Box(0, 1) actions and Gaussian
   exploration), briefly: the point is the round trip, not a strong team.
2. Each side's deterministic actor, the MultiAgentMLP and the squash, is exported with `torch.onnx.export`: a
   side model, (batch, K, obs) -> (batch, K, act), whose outputs are actions.
3. `arena import onnx --agent normal=... --agent adversary=... --outputs actions --algo torchrl-iddpg` makes a
   checkpoint of them (not plain MLPs, so onnxruntime plays them).
4. `arena crossplay --population IMPORTED --population zoo` plays it against the zoo's teams of that scenario,
   every normal side against every adversary side, and writes the report.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import AdditiveGaussianModule, MultiAgentMLP, ProbabilisticActor, TanhDelta
from torchrl.objectives import DDPGLoss, SoftUpdate, ValueEstimators

from arena.envs import to_pettingzoo
from arena.scenarios import get


def environment(name: str, seed: int) -> tuple[PettingZooWrapper, dict[str, list[str]]]:
    spec = get(name)
    groups = {"normal": list(spec.normal_team), "adversary": list(spec.adversary_team)}
    # the arena's side agents share one observation width per group in TorchRL only if their sizes agree
    env = PettingZooWrapper(env=to_pettingzoo(name, seed=seed, continuous_actions=True), group_map=groups,
                            use_mask=False, categorical_actions=False, done_on_any=False, seed=seed)
    return env, groups


class SideActor(torch.nn.Module):
    """The deterministic actor of a side as the ONNX export sees it: the MultiAgentMLP, then TanhDelta's squash
    into [low, high] (tanh(x) mapped from [-1, 1])."""

    def __init__(self, network: MultiAgentMLP, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        self.network = network
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.low + (self.high - self.low) * (torch.tanh(self.network(obs)) + 1) / 2


def train(name: str, frames: int, seed: int) -> dict[str, SideActor]:
    torch.manual_seed(seed)
    env, groups = environment(name, seed)
    actors, explorers, losses, updaters, optimisers, buffers = {}, {}, {}, {}, {}, {}
    for group, agents in groups.items():
        obs_dim = env.observation_spec[group, "observation"].shape[-1]
        action_spec = env.full_action_spec[group, "action"]
        network = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=action_spec.shape[-1], n_agents=len(agents),
                                centralized=False, share_params=False, depth=2, num_cells=64,
                                activation_class=torch.nn.ReLU)
        actor = ProbabilisticActor(TensorDictModule(network, in_keys=[(group, "observation")],
                                                    out_keys=[(group, "param")]),
                                   spec=action_spec, in_keys=[(group, "param")], out_keys=[(group, "action")],
                                   distribution_class=TanhDelta,
                                   distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
                                   return_log_prob=False)
        explorers[group] = TensorDictSequential(actor, AdditiveGaussianModule(
            spec=action_spec, annealing_num_steps=frames // 2, action_key=(group, "action"), sigma_init=0.9,
            sigma_end=0.1))
        critic_net = MultiAgentMLP(n_agent_inputs=obs_dim + action_spec.shape[-1], n_agent_outputs=1,
                                   n_agents=len(agents), centralized=False, share_params=False, depth=2,
                                   num_cells=64, activation_class=torch.nn.ReLU)
        critic = TensorDictSequential(
            TensorDictModule(lambda obs, action: torch.cat([obs, action], dim=-1),
                             in_keys=[(group, "observation"), (group, "action")], out_keys=[(group, "obs_action")]),
            TensorDictModule(critic_net, in_keys=[(group, "obs_action")], out_keys=[(group, "state_action_value")]))
        loss = DDPGLoss(actor_network=actor, value_network=critic, delay_value=True, loss_function="l2")
        loss.set_keys(state_action_value=(group, "state_action_value"), reward=(group, "reward"),
                      done=(group, "done"), terminated=(group, "terminated"))
        loss.make_value_estimator(ValueEstimators.TD0, gamma=0.95)
        losses[group], updaters[group] = loss, SoftUpdate(loss, tau=0.01)
        optimisers[group] = {
            "loss_actor": torch.optim.Adam(loss.actor_network_params.flatten_keys().values(), lr=1e-3),
            "loss_value": torch.optim.Adam(loss.value_network_params.flatten_keys().values(), lr=1e-3)}
        buffers[group] = TensorDictReplayBuffer(storage=LazyTensorStorage(100_000), sampler=RandomSampler(),
                                                batch_size=256)
        actors[group] = SideActor(network, action_spec.space.low, action_spec.space.high)
    collector = Collector(env, TensorDictSequential(*explorers.values()), frames_per_batch=1000,
                                  total_frames=frames)
    started = time.perf_counter()
    for batch in collector:
        for group in groups:
            others = [key for other in groups if other != group for key in (other, ("next", other))]
            buffers[group].extend(batch.exclude(*others).reshape(-1))
            for _ in range(20):
                sample = buffers[group].sample()
                values = losses[group](sample)
                for key, optimiser in optimisers[group].items():
                    values[key].backward()
                    torch.nn.utils.clip_grad_norm_(optimiser.param_groups[0]["params"], 0.5)
                    optimiser.step()
                    optimiser.zero_grad()
                updaters[group].step()
            explorers[group][-1].step(batch.numel())
        rewards = {group: float(batch["next", group, "reward"].mean()) for group in groups}
        print(f"{collector._frames:>7} frames, {time.perf_counter() - started:6.1f} s, mean step reward "
              + ", ".join(f"{group} {reward:+.3f}" for group, reward in rewards.items()), flush=True)
    collector.shutdown()
    return actors


def export(actors: dict[str, SideActor], name: str, out: Path) -> dict[str, Path]:
    spec = get(name)
    files = {}
    for group, actor in actors.items():
        agents = spec.normal_team if group == "normal" else spec.adversary_team
        width = max(spec.obs_dims[spec.agents.index(agent)] for agent in agents)
        files[group] = out / f"{group}.onnx"
        torch.onnx.export(actor.eval(), (torch.zeros(4, len(agents), width),), files[group], input_names=["obs"],
                          output_names=["actions"], dynamic_shapes=({0: torch.export.Dim("batch")},),
                          external_data=False)
    return files


def arena(*args: str) -> None:
    print("$ arena " + " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", "arena.cli", *args], check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="predator-prey")
    parser.add_argument("--frames", type=int, default=10_000, help="environment steps of TorchRL training")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--configs", type=int, default=2500, help="fixed configurations of the cross-play")
    parser.add_argument("--out", type=Path, default=Path("runs/torchrl-roundtrip"))
    args = parser.parse_args()
    name = get(args.env).name
    args.out.mkdir(parents=True, exist_ok=True)
    files = export(train(name, args.frames, args.seed), name, args.out)
    imported = args.out / "imported"
    arena("import", "onnx", "--env", name, *(f"--agent={group}={path}" for group, path in files.items()),
          "--outputs", "actions", "--algo", "torchrl-iddpg", "--seed", str(args.seed), "--out", str(imported))
    arena("crossplay", "--envs", name, "--population", str(imported), "--population", "zoo", "--configs",
          str(args.configs), "--out", str(args.out / "crossplay"))


if __name__ == "__main__":
    main()
