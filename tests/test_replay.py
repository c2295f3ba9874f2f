"""Replays: a recorded match is the cross-play's own episode, step by step, and is drawn as mpe2 draws it; the
command line writes it as a GIF; reports add strips and GIFs of the best and worst cells."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from typer.testing import CliRunner

from arena.cli import app
from arena.configs import load
from arena.envs import to_pettingzoo
from arena.envs.frames import FrameDrawer, camera_range
from results.replays import frames, replay, strip, write_replay
from tournaments import crossplay
from tournaments.evaluation import EvaluationSettings, evaluate
from tournaments.replay import record, team
from tournaments.scheduling import Execution

ZOO = Path(__file__).resolve().parent.parent / "agents" / "zoo" / "keep-away" / "maddpg"
runner = CliRunner()


@pytest.fixture(scope="module")
def teams():
    return team(ZOO / "seed-0"), team(ZOO / "seed-1")


@pytest.mark.parametrize("deterministic", [False, True])
def test_a_replay_is_the_crossplays_episode(teams, deterministic: bool) -> None:
    """Returns to the last bit, the start world is configuration i, and the worlds move as the engine moves
    them under the same teams and noise."""
    normal, adversary = teams
    settings = EvaluationSettings(count=50, deterministic=deterministic)
    match = record(normal, adversary, 37, settings)
    played = evaluate("keep-away", normal.team("normal"), adversary.team("adversary"), settings)
    assert len(match.states) == 26 and match.normal_return[0] == 0.0  # the same evaluation, so bit for bit
    assert match.normal_return[-1] == played.normal[37] and match.adversary_return[-1] == played.adversary[37]
    start = load("keep-away")[37]
    # the float32 engine's copy of float64 positions in [-1, 1]: within half a float32 ulp (6e-8)
    np.testing.assert_allclose(match.states[0].agent_pos[..., 0].numpy(), start.agent_pos[0], atol=1e-6)
    assert not torch.equal(match.states[0].agent_pos, match.states[-1].agent_pos)


def test_frames_show_mpe2s_world_with_captions(teams) -> None:
    match = record(*teams, 5, EvaluationSettings(count=6))
    images = frames(match, size=700)
    assert len(images) == 26 and images[0].shape == (700 + 88, 700, 3) and images[0].dtype == np.uint8
    # the world between the caption bands is mpe2's frame of configuration 5, as the PettingZoo view renders it
    view = to_pettingzoo("keep-away", render_mode="rgb_array")
    view.reset(options={"configs": load("keep-away")[5]})
    reference = view.render()
    world = images[0][44:744]
    assert np.mean(np.abs(world.astype(int) - reference.astype(int))) < 2.0
    # the bands carry text, and the returns written on them change as the match goes on
    assert (images[0][:44] < 128).any() and (images[0][744:] < 128).any()
    assert not np.array_equal(images[0][744:], images[-1][744:])


def test_the_drawer_keeps_mpe2s_camera() -> None:
    view = to_pettingzoo("predator-prey", seed=3, render_mode="rgb_array")
    view.reset(seed=3)
    state = view.env.state
    drawer = FrameDrawer("predator-prey")
    np.testing.assert_array_equal(drawer.draw(state, 0, camera_range(state)), view.render())


def test_gif_and_strip_files(teams, tmp_path) -> None:
    match = record(*teams, 2, EvaluationSettings(count=3))
    gif = Image.open(write_replay(match, tmp_path / "match.gif", size=120))
    assert gif.n_frames == 26 and gif.size == (120, 120 + 88)
    sheet = Image.open(strip([("one", match), ("two", match)], tmp_path / "strip.png", columns=4, size=100))
    assert sheet.size == (400, 2 * (48 + 100 + 22))
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_replay(match, tmp_path / "match.avi")


def test_replay_command(tmp_path) -> None:
    out = tmp_path / "match.gif"
    result = runner.invoke(app, ["replay", str(ZOO / "seed-0"), "random", "--config", "7", "--out", str(out),
                                 "--deterministic"])
    assert result.exit_code == 0, result.output
    assert Image.open(out).n_frames == 26
    bad = runner.invoke(app, ["replay", "random", "random", "--out", str(tmp_path / "x.gif")])
    assert bad.exit_code == 1 and "--env" in bad.output
    wrong = runner.invoke(app, ["replay", str(tmp_path), "random", "--out", str(out)])
    assert wrong.exit_code == 1 and "one checkpoint per side, found 0" in wrong.output
    with pytest.raises(ValueError, match="configuration 2500"):
        replay(ZOO / "seed-0", "random", 2500, EvaluationSettings(), tmp_path / "y.gif")


def test_a_report_adds_replays_of_the_best_and_worst_cells(tmp_path) -> None:
    run = crossplay.run(["keep-away"], [str(ZOO / "seed-0"), "random"],
                        EvaluationSettings(count=4), tmp_path / "run", Execution(cache=tmp_path / "cache"))
    result = runner.invoke(app, ["report", str(run.out), "--out", str(tmp_path / "report"), "--replays"])
    assert result.exit_code == 0, result.output
    names = {path.name for path in (tmp_path / "report").iterdir()}
    assert {"replays_keep-away.png", "replay_keep-away_best.gif", "replay_keep-away_worst.gif"} <= names
    text = (tmp_path / "report" / "REPORT.md").read_text()
    assert "## Replays" in text and "![Replays: Keep-away](replays_keep-away.png)" in text
