"""`arena import onnx`: actors trained elsewhere, as ONNX models, turned into a checkpoint the arena plays like
its own.

Each agent of the scenario gets one model: its own (`--agent adversary_0=a.onnx`), or a model given for its
side (`--agent normal=team.onnx`), which either maps one agent's observations to its logits and is shared by
the side's agents, or maps the side's observations, (batch, K, obs) zero-padded to the widest, to theirs. Every
model is checked before use (`agents.onnx_models.read_actor`) and run once in onnxruntime on a small batch.

Where every model is a plain MLP (affine layers with ReLU between them, the shape of our own actors) of one
depth, the checkpoint is ordinary stacked weights, widths zero-padded to the widest (exact: the padded units
are 0 after their ReLU), checked against onnxruntime on random observations: it plays, is disrupted and is
cached at native speed. Any other graph is kept as it is, in the checkpoint's `onnx/` folder, and played by
onnxruntime (`agents.onnx_team`). Either way every agent carries the user's label as its algorithm, so tables
and figures show it beside ours, and meta.json records each source file's sha256.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.checkpoint import (
    ACTIONS,
    LABEL,
    META,
    ONNX_DIR,
    OUTPUTS,
    AgentInfo,
    Checkpoint,
    CheckpointError,
    checkpoint_meta,
    load_checkpoint,
    write_checkpoint,
)
from agents.onnx_models import ActorModel, OnnxModelError, plain_mlp, read_actor
from agents.teams import TeamPolicy
from arena.errors import SettingsError
from arena.files import check_directory, writable_directory
from arena.profiles import get_profile, profile_setting
from arena.scenarios import ScenarioSpec, get
from arena.settings import setting

PROBE_BATCH = 64  # random observations each model is run on before it is accepted
CONVERSION_TOLERANCE = 1e-4  # relative, between the converted weights and onnxruntime on those observations


@dataclass(frozen=True)
class ImportSettings:
    """How imported models are read and recorded."""

    outputs: str = setting("logits", "What the models output: 'logits' (acted on with Gumbel-softmax samples, or "
                                     "softmax under --deterministic, as our teams) or 'actions' (taken as they are).")
    onnxruntime: bool = setting(False, "Play every model in onnxruntime, plain MLPs too (by default those become the "
                                       "arena's own stacked weights, which play at native speed).")
    actions: str = setting("continuous", "How the team acts on its logits: 'continuous' (Box actions, as ours) or "
                                         "'discrete' (a team trained on mpe2's default Discrete(5): a categorical "
                                         "sample under the same noise, argmax under --deterministic, moved as mpe2 "
                                         "moves that action).")
    profile: str = profile_setting()
    seed: int = setting(0, "The outside training run's seed, recorded in meta.json.")
    episodes: int = setting(0, "The outside training run's episodes, recorded in meta.json (0: not given).")

    def __post_init__(self) -> None:
        if self.outputs not in OUTPUTS:
            raise SettingsError(f"outputs must be {' or '.join(OUTPUTS)}, got {self.outputs!r}")
        if self.actions not in ACTIONS:
            raise SettingsError(f"actions must be {' or '.join(ACTIONS)}, got {self.actions!r}")
        if self.actions == "discrete" and self.outputs != "logits":
            raise SettingsError("discrete actions are sampled from logits: --actions discrete needs --outputs logits")
        get_profile(self.profile)
        if self.seed < 0 or self.episodes < 0:
            raise SettingsError(f"seed and episodes must be zero or positive, got {self.seed} and {self.episodes}")


@dataclass(frozen=True)
class Source:
    """One model as given: the key (an agent or a side), the agents it acts for, the checked model."""

    key: str
    agents: list[str]
    actor: ActorModel


def _sources(spec: ScenarioSpec, models: Mapping[str, str | Path], outputs: Sequence[int]) -> list[Source]:
    """The checked model of every agent, each giving `outputs` (per agent: its Box width, or its Discrete(n))."""
    sides = {"normal": list(spec.normal_team), "adversary": list(spec.adversary_team)}
    dims = dict(zip(spec.agents, spec.obs_dims, strict=True))
    sources, covered = [], []
    for key, path in models.items():
        if key not in spec.agents and key not in sides:
            raise SettingsError(f"unknown agent or side {key!r} for {spec.name}: its agents are "
                             f"{', '.join(spec.agents)}, its sides normal and adversary")
        agents = [key] if key in spec.agents else sides[key]
        widths = {outputs[spec.agents.index(a)] for a in agents}
        if len(widths) > 1:
            raise SettingsError(f"{spec.name}: the {key} side's agents act with different widths "
                                f"{sorted(widths)}; give one model per agent (--agent NAME=FILE.onnx)")
        actor = read_actor(path, max(dims[a] for a in agents), widths.pop(), len(agents) if key in sides else None)
        if actor.layout == "agent" and len({dims[a] for a in agents}) > 1:
            raise OnnxModelError(f"{path}: one agent's model shared by the {key} side, whose agents have "
                                 f"observations of sizes {[dims[a] for a in agents]}; give one model per agent, "
                                 "or a side model taking (batch, agents, obs)")
        sources.append(Source(key, agents, actor))
        covered += agents
    doubled = sorted({a for a in covered if covered.count(a) > 1})
    missing = [a for a in spec.agents if a not in covered]
    if doubled or missing:
        problem = f"{', '.join(doubled)} given twice" if doubled else f"no model for {', '.join(missing)}"
        raise SettingsError(f"{spec.name}: every agent needs one model ({problem}); give --agent NAME=FILE.onnx per "
                         "agent, or --agent normal=FILE / --agent adversary=FILE for a side")
    return sources


def _probe(source: Source, spec: ScenarioSpec, widths: Sequence[int], generator: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray]:
    """(observations, outputs) of one onnxruntime run on random observations; OnnxModelError if it cannot run
    or gives outputs of another shape or non-finite ones."""
    import onnxruntime

    actor = source.actor
    batch = actor.fixed_batch or PROBE_BATCH
    width = max(spec.obs_dims[spec.agents.index(a)] for a in source.agents)
    shape = (batch, len(source.agents), width) if actor.layout == "side" else (batch, width)
    obs = generator.standard_normal(shape).astype(actor.dtype)
    expected = (*shape[:-1], widths[spec.agents.index(source.agents[0])])
    try:
        session = onnxruntime.InferenceSession(actor.data, providers=["CPUExecutionProvider"])
        (outputs,) = session.run([actor.output], {actor.input: obs})
    except Exception as error:  # onnxruntime's own exception types; any failure to run refuses the model
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise OnnxModelError(f"{actor.source}: onnxruntime cannot run it ({first})") from None
    if outputs.shape != expected or not np.isfinite(outputs).all():
        raise OnnxModelError(f"{actor.source}: on random observations it gives outputs of shape {outputs.shape} "
                             f"{'with NaN or infinity' if outputs.shape == expected else f'(expected {expected})'}")
    return obs, outputs


def _stacked_weights(spec: ScenarioSpec, layers: Mapping[str, list[tuple[np.ndarray, np.ndarray]]],
                     outputs: Sequence[int]) -> tuple[tuple[int, ...], dict[str, torch.Tensor]]:
    """Every agent's layers as checkpoint tensors, hidden widths zero-padded to the widest of each layer, the last
    giving the agent's `outputs`."""
    depth = len(next(iter(layers.values())))
    hidden = tuple(max(layers[agent][layer][0].shape[1] for agent in spec.agents) for layer in range(depth - 1))
    tensors = {}
    for agent, obs_dim, width in zip(spec.agents, spec.obs_dims, outputs, strict=True):
        for layer, (fan_in, fan_out) in enumerate(itertools.pairwise((obs_dim, *hidden, width))):
            weight, bias = layers[agent][layer]
            padded = torch.zeros(fan_in, fan_out, dtype=torch.from_numpy(weight).dtype)
            padded[: weight.shape[0], : weight.shape[1]] = torch.from_numpy(weight)
            tensors[f"actor.{agent}.{layer}.weight"] = padded
            tensors[f"actor.{agent}.{layer}.bias"] = torch.zeros(fan_out, dtype=padded.dtype)
            tensors[f"actor.{agent}.{layer}.bias"][: bias.shape[0]] = torch.from_numpy(bias.astype(weight.dtype))
    return hidden, tensors


def _check_conversion(spec: ScenarioSpec, hidden: tuple[int, ...], tensors: dict[str, torch.Tensor],
                      meta: dict[str, Any], sources: list[Source],
                      probes: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """The converted weights, played as a TeamPolicy, against onnxruntime's outputs on the probe observations."""
    agents = tuple(AgentInfo(e["name"], e["role"], e["algorithm"], e["obs_dim"], e["act_dim"]) for e in meta["agents"])
    team = TeamPolicy(Checkpoint(Path("."), meta, spec, agents, hidden, tensors), "all", torch.float64)
    for source, (obs, expected) in zip(sources, probes, strict=True):
        for agent in source.agents:
            given = {a: torch.from_numpy(obs).double() if a == agent else
                     torch.zeros(len(obs), team.obs_dims[a], dtype=torch.float64) for a in spec.agents}
            ours = team.logits(given)[team.agents.index(agent)].numpy()[:, : expected.shape[-1]]  # its own width
            if not np.allclose(ours, expected, rtol=CONVERSION_TOLERANCE, atol=CONVERSION_TOLERANCE):
                raise OnnxModelError(f"{source.actor.source}: its weights, read as a plain MLP, do not reproduce "
                                     "onnxruntime's outputs; import it with --onnxruntime")


def import_onnx(scenario: str, models: Mapping[str, str | Path], label: str, out: str | Path,
                settings: ImportSettings | None = None) -> Checkpoint:
    """Write the checkpoint of `scenario` whose agents act with the ONNX `models` (agent or side -> file) into
    `out`, every agent labelled `label`; ValueError (OnnxModelError naming the file) before anything is written
    for a bad model, a label that is not one, a scenario without a model for each agent, or an `out` in use."""
    started = time.perf_counter()
    settings = settings or ImportSettings()
    spec = get(scenario)
    out = Path(out)
    if not LABEL.fullmatch(label):
        raise SettingsError(f"label {label!r}: 1-40 letters, digits or _.+- starting with a letter or digit")
    check_directory(out)
    if (out / META).exists():
        raise CheckpointError(f"{out} already holds a checkpoint; choose another --out")
    outputs = spec.output_widths(spec.agents if settings.actions == "discrete" else ())
    sources = _sources(spec, models, outputs)
    generator = np.random.default_rng(0)
    probes = [_probe(source, spec, outputs, generator) for source in sources]
    layers = {source.key: None if settings.onnxruntime else plain_mlp(source.actor) for source in sources}
    per_agent = {agent: layers[source.key] for source in sources for agent in source.agents}
    converted = all(found is not None for found in per_agent.values()) and len(
        {len(found) for found in per_agent.values() if found is not None}) == 1
    record = {"outputs": settings.outputs, "representation": "weights" if converted else "onnx",
              "models": [{"for": s.key, "agents": s.agents, "source": s.actor.source, "sha256": s.actor.sha256,
                          "layout": s.actor.layout} for s in sources]}
    imported = {agent: {"outputs": settings.outputs, "actions": settings.actions, "source_sha256": source.actor.sha256}
                for source in sources for agent in source.agents}
    algorithms = dict.fromkeys(spec.agents, label)
    files: dict[str, bytes] = {}
    if converted:
        hidden, tensors = _stacked_weights(spec, {a: found for a, found in per_agent.items() if found is not None},
                                          outputs)
        meta = checkpoint_meta(spec, settings.profile, algorithms, hidden, {}, {"import": record}, settings.episodes,
                               settings.seed, 0.0)
        _check_conversion(spec, hidden, tensors, {**meta, "imported": imported}, sources, probes)
    else:
        fixed = next((s.actor for s in sources if s.actor.fixed_batch is not None), None)
        if fixed is not None:
            raise OnnxModelError(f"{fixed.source}: its batch dimension is fixed at {fixed.fixed_batch}; onnxruntime "
                                 "plays all configurations in one batch, so export it with a dynamic batch "
                                 "dimension (torch.onnx.export's dynamic_shapes or dynamic_axes)")
        tensors = {}
        files = {f"{ONNX_DIR}/{s.key}.onnx": s.actor.data for s in sources}
        meta = checkpoint_meta(spec, settings.profile, algorithms, [], {}, {"import": record}, settings.episodes,
                               settings.seed, 0.0)
        meta["onnx_models"] = [{"file": f"{ONNX_DIR}/{s.key}.onnx", "agents": s.agents, "layout": s.actor.layout}
                               for s in sources]
    meta["imported"] = imported
    meta["wall_time_s"] = round(time.perf_counter() - started, 3)
    write_checkpoint(writable_directory(out), tensors, meta, files or None)
    return load_checkpoint(out)
