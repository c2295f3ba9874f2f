"""Frames of a world as mpe2 draws them: mpe2's own renderer (`SimpleEnv.draw`), handed the world's state.

The renderer is an mpe2 env of the same scenario; each frame puts one world of a batched `WorldState` on it
(positions, goal, key and the colours that follow from them, the messages it writes on the frame) and draws.
mpe2 zooms relative to the start world's extent, so the camera range is the caller's: `camera_range` of the
world at its first step. mpe2 and pygame load only when a drawer is made.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from arena.configs import ConfigSet
from arena.scenarios import ScenarioSpec, WorldState, get


def camera_range(state: WorldState, index: int = 0) -> float:
    """mpe2's `original_cam_range`: the largest absolute coordinate of any entity of world `index`."""
    return float(max(state.agent_pos[..., index].abs().max(), state.landmark_pos[..., index].abs().max()))


class FrameDrawer:
    def __init__(self, scenario: str | ScenarioSpec, render_mode: str = "rgb_array", continuous_actions: bool = True,
                 dynamic_rescaling: bool = True) -> None:
        """A drawer of a scenario's worlds (a spec: at its sizes); mpe2 writes a message as numbers with continuous
        actions and as a letter without, and sizes entities by the zoom with `dynamic_rescaling`."""
        from arena.configs.reference import mpe2_env

        spec = self.spec = get(scenario) if isinstance(scenario, str) else scenario
        self.env: Any = mpe2_env(spec.name, render_mode=render_mode, continuous_actions=continuous_actions,
                                 dynamic_rescaling=dynamic_rescaling, parameters=dict(spec.sizes))

    def draw(self, state: WorldState, index: int, cam_range: float) -> np.ndarray | None:
        """World `index` of `state`: (700, 700, 3) uint8 in "rgb_array" mode; drawn in a window in "human"."""
        from arena.configs.reference import impose

        one = slice(index, index + 1)
        world = ConfigSet(self.spec.name, state.agent_pos[..., one].permute(2, 0, 1).double().cpu().numpy(),
                          state.landmark_pos[..., one].permute(2, 0, 1).double().cpu().numpy(),
                          state.goal[one].cpu().numpy(), state.key[one].cpu().numpy(), np.array([-1]),
                          sizes=self.spec.sizes)
        impose(self.env, world, 0)
        raw = self.env.unwrapped
        for agent, comm in zip(raw.world.agents, state.comm[..., index].cpu().numpy(), strict=True):
            agent.state.c = comm.copy()  # the messages mpe2 writes on the frame
        raw.original_cam_range = cam_range
        return raw.render()

    def close(self) -> None:
        self.env.close()
