"""Replays drawn: a recorded match (`tournaments.replay`) as frames with the step, the returns so far and the
team names written on them, saved as an animated GIF (Pillow) or MP4 (matplotlib's ffmpeg writer), and strips
of a few frames of several matches for reports.

The world is drawn by mpe2's own renderer (`arena.envs.frames`), at mpe2's frame rate of 10 per second; the
captions are drawn by Pillow on white bands above and below the world, so they never hide it.
"""

from __future__ import annotations

import io
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image, ImageDraw, ImageFont

from agents.baselines import RANDOM
from arena.envs.frames import FrameDrawer, camera_range
from arena.errors import SettingsError
from arena.files import atomic_write_bytes
from results.labels import BASELINES, algorithm_label, scenario_label
from tournaments.evaluation import EvaluationSettings
from tournaments.population import Member, label_path
from tournaments.replay import Match, record, team

FPS = 10  # mpe2's render_fps
SIZE = 360  # pixels of the world's square
BAND = 44  # pixels of each caption band
FORMATS = (".gif", ".mp4")


def team_name(member: Member, side: str) -> str:
    """An algorithm's display name and the checkpoint's last folder: "Minimax (seed-0)"."""
    return f"{algorithm_label(member.algorithm(side))} ({Path(member.label).name})"


def captions(match: Match, t: int) -> tuple[str, str]:
    """The two team lines under a frame at step t: each team and its return so far, or in a cooperative
    scenario the team's return and where its partner sits."""
    normal = team_name(match.normal, "normal")
    if match.seat is not None:
        return (f"team: {normal}  {match.normal_return[t]:+.2f}",
                f"partner in {match.seat}: {team_name(match.adversary, 'normal')}")
    return (f"normal: {normal}  {match.normal_return[t]:+.2f}",
            f"adversary: {team_name(match.adversary, 'adversary')}  {match.adversary_return[t]:+.2f}")


def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    return ImageFont.load_default(size=size)


def _worlds(match: Match, size: int) -> list[Image.Image]:
    drawer = FrameDrawer(match.scenario)
    try:
        cam = camera_range(match.states[0])
        worlds = [drawer.draw(state, 0, cam) for state in match.states]
    finally:
        drawer.close()
    return [Image.fromarray(world).resize((size, size), Image.Resampling.LANCZOS) for world in worlds
            if world is not None]


def frames(match: Match, size: int = SIZE) -> list[np.ndarray]:
    """One (BAND + size + BAND, size, 3) uint8 frame per recorded step (the reset, then after each step), with
    the scenario, the configuration, the step, and each team's name and return so far."""
    steps = len(match.states) - 1
    out = []
    for t, world in enumerate(_worlds(match, size)):
        canvas = Image.new("RGB", (size, size + 2 * BAND), "white")
        canvas.paste(world, (0, BAND))
        pen = ImageDraw.Draw(canvas)
        pen.text((6, 4), f"{scenario_label(match.scenario)}, configuration {match.config}", fill="black",
                 font=_font(15))
        pen.text((6, 24), f"step {t}/{steps}", fill="dimgray", font=_font(14))
        first, second = captions(match, t)
        pen.text((6, size + BAND + 4), first, fill="black", font=_font(14))
        pen.text((6, size + BAND + 24), second, fill="black", font=_font(14))
        out.append(np.asarray(canvas))
    return out


def write_replay(match: Match, path: str | Path, size: int = SIZE) -> Path:
    """The match as an animated GIF or an MP4 (by `path`'s suffix), written atomically."""
    path = Path(path)
    if path.suffix not in FORMATS:
        raise SettingsError(f"{path}: a replay is written as {' or '.join(FORMATS)}; choose one of those suffixes")
    images = frames(match, size)
    if path.suffix == ".gif":
        first, *rest = [Image.fromarray(image) for image in images]
        buffer = io.BytesIO()
        first.save(buffer, format="GIF", save_all=True, append_images=rest, duration=1000 // FPS, loop=0)
        atomic_write_bytes(path, buffer.getvalue())
        return path
    return _write_mp4(images, path)


def _write_mp4(images: list[np.ndarray], path: Path) -> Path:
    from matplotlib import animation
    from matplotlib.figure import Figure

    if not animation.writers.is_available("ffmpeg"):
        raise SettingsError(f"{path}: writing MP4 needs ffmpeg on PATH; install it, or write a .gif instead")
    height, width = images[0].shape[:2]
    figure = Figure(figsize=(width / 100, height / 100), dpi=100)
    axes = figure.add_axes((0, 0, 1, 1))
    axes.set_axis_off()
    shown = axes.imshow(images[0])
    writer = animation.FFMpegWriter(fps=FPS)
    with tempfile.TemporaryDirectory(dir=path.parent if path.parent.exists() else None) as scratch:
        tmp = Path(scratch) / path.name
        with writer.saving(figure, str(tmp), dpi=100):
            for image in images:
                shown.set_data(image)
                writer.grab_frame()
        atomic_write_bytes(path, tmp.read_bytes())
    return path


def strip(matches: Sequence[tuple[str, Match]], path: str | Path, columns: int = 5, size: int = 180) -> Path:
    """A PNG with one row per (title, match): the title, the teams, then `columns` evenly spaced frames from the
    first step to the last, each with its step and the two returns so far."""
    head, foot = 48, 22
    rows = []
    for title, match in matches:
        worlds = _worlds(match, size)
        chosen = np.linspace(0, len(worlds) - 1, columns).round().astype(int)
        row = Image.new("RGB", (columns * size, head + size + foot), "white")
        pen = ImageDraw.Draw(row)
        pen.text((6, 4), title, fill="black", font=_font(16))
        teams = (f"team {team_name(match.normal, 'normal')} with partner {team_name(match.adversary, 'normal')} "
                 f"in {match.seat}" if match.seat is not None else
                 f"normal {team_name(match.normal, 'normal')} vs adversary {team_name(match.adversary, 'adversary')}")
        pen.text((6, 26), f"{teams}, configuration {match.config}", fill="dimgray", font=_font(13))
        for k, t in enumerate(chosen):
            row.paste(worlds[t], (k * size, head))
            returns = f"{match.normal_return[t]:+.1f}" + (
                "" if match.seat is not None else f" / {match.adversary_return[t]:+.1f}")
            pen.text((k * size + 6, head + size + 3), f"step {t}: {returns}", fill="black", font=_font(13))
        rows.append(row)
    sheet = Image.new("RGB", (rows[0].width, sum(row.height for row in rows)), "white")
    top = 0
    for row in rows:
        sheet.paste(row, (0, top))
        top += row.height
    buffer = io.BytesIO()
    sheet.save(buffer, format="PNG")
    atomic_write_bytes(Path(path), buffer.getvalue())
    return Path(path)


def replay(normal: str | Path, adversary: str | Path, config: int, settings: EvaluationSettings,
           out: str | Path, scenario: str | None = None, seat: str | None = None) -> Path:
    """`arena replay`: the match of the checkpoint `normal`'s normal team against `adversary`'s adversary team
    (a checkpoint directory, or `random`) on configuration `config`, as the cross-play with `settings` plays
    it, written to `out` (.gif or .mp4); in a cooperative scenario `adversary` is the partner, in `seat`."""
    if Path(out).suffix not in FORMATS:
        raise SettingsError(f"{out}: a replay is written as {' or '.join(FORMATS)}; choose one of those suffixes")
    if scenario is None:
        named = [path for path in (normal, adversary) if str(path) != RANDOM]
        if not named:
            raise SettingsError("two random teams: give the scenario (--env)")
        scenario = team(named[0]).scenario
    match = record(team(normal, scenario), team(adversary, scenario), config, settings, seat)
    return write_replay(match, out)


def typical_match(episodes: pd.DataFrame, normal_algo: str, adversary_algo: str) -> pd.Series:
    """The episode of a cell whose normal return is nearest the cell's mean (ties: the first in order)."""
    cell = episodes[(episodes.normal_algo == normal_algo) & (episodes.adversary_algo == adversary_algo)]
    labels = {"normal_checkpoint": str, "adversary_checkpoint": str}  # in label order, whatever the dtype
    cell = cell.astype(labels).sort_values(["normal_checkpoint", "adversary_checkpoint", "config"])
    return cell.loc[(cell.normal_reward - cell.normal_reward.mean()).abs().idxmin()]


def best_and_worst(episodes: pd.DataFrame, settings: EvaluationSettings, out: Path) -> list[Path]:
    """Per scenario, the trained teams' best and worst algorithm-level cells (by mean normal return), each
    shown by its typical match: a strip `replays_<scenario>.png` and a GIF of each match. A checkpoint that is
    no longer where the cross-play found it is a PopulationError naming it."""
    written = []
    trained = episodes[~episodes.normal_algo.isin(BASELINES) & ~episodes.adversary_algo.isin(BASELINES)]
    for env, games in trained.groupby("env", observed=True):
        means = games.groupby(["normal_algo", "adversary_algo"], observed=True)["normal_reward"].mean()
        rows = []
        for title, (normal, adversary) in (("Best cell", means.idxmax()), ("Worst cell", means.idxmin())):
            episode = typical_match(games, normal, adversary)
            match = record(team(_path(episode.normal_checkpoint), str(env)),
                           team(_path(episode.adversary_checkpoint), str(env)), int(episode.config), settings)
            rows.append((f"{title}: {algorithm_label(normal)} vs {algorithm_label(adversary)}, mean normal "
                         f"return {means[(normal, adversary)]:+.2f}", match))
            written.append(write_replay(match, out / f"replay_{env}_{title.split()[0].lower()}.gif"))
        written.append(strip(rows, out / f"replays_{env}.png"))
    return written


def _path(label: str) -> str:
    """A population label back to what `team` takes: a checkpoint path, or `random` for "random/<scenario>"."""
    return label_path(label)
