"""Figures of the report step: files, sizes, labels, order and styles, on small synthetic tables."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # the module itself never uses pyplot; the tests use it only to count open figures

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.container import BarContainer
from matplotlib.figure import Figure

from results import figures, labels
from results.figures import DPI

ENVS = ["covert-communication", "keep-away", "physical-deception", "predator-prey"]
NAMES = ["Covert communication", "Keep-away", "Physical deception", "Predator-prey"]


def scores_table(envs: list[str], algos: list[str]) -> pd.DataFrame:
    rows = []
    for index, (env, normal, adversary) in enumerate(itertools.product(envs, algos, algos)):
        score = 0.1 + 0.8 * (index % 7) / 7
        rows.append({"env": env, "normal_algo": normal, "adversary_algo": adversary, "score": score,
                     "score_low": score - 0.05, "score_high": score + 0.05})
    return pd.DataFrame(rows).sample(frac=1.0, random_state=0)  # the order of the rows must not matter


def disruption_table(envs: list[str], algos: list[str]) -> pd.DataFrame:
    rows = [{"env": env, "victim_algo": algo, "episode": episode, "mean": -episode / 1000 * (1 + index),
             "low": -episode / 1000 * (1 + index) - 1, "high": -episode / 1000 * (1 + index) + 1}
            for env in envs for index, algo in enumerate(algos) for episode in range(0, 20_001, 2000)]
    return pd.DataFrame(rows)


def matrix_table(env: str, checkpoints: list[tuple[str, str]]) -> pd.DataFrame:
    rows = [{"env": env, "normal_checkpoint": normal, "normal_algo": normal_algo, "adversary_checkpoint": adversary,
             "adversary_algo": adversary_algo, "normal_reward": -10.0 - i - 0.1 * j}
            for i, (normal_algo, normal) in enumerate(checkpoints)
            for j, (adversary_algo, adversary) in enumerate(checkpoints)]
    return pd.DataFrame(rows)


def training_table(envs: list[str], algos: list[str], seeds: int = 2) -> pd.DataFrame:
    rows = [{"env": env, "checkpoint": f"runs/{env}/{algo}/seed{seed}", "normal_algo": algo, "adversary_algo": algo,
             "episodes": episode, "reward_normal_team": -50 + episode / 1000 + seed,
             "reward_adversary_team": 50 - episode / 1000}
            for env in envs for algo in algos for seed in range(seeds) for episode in range(1000, 10_001, 1000)]
    return pd.DataFrame(rows)


def checkpoints(algos: list[str], seeds: int) -> list[tuple[str, str]]:
    return [(algo, f"runs/keep-away/train-keep-away-{algo}-vs-{algo}-20261213-05{seed:02d}00")
            for algo in algos for seed in range(seeds)]


@pytest.fixture(autouse=True)
def no_open_figures():
    yield
    assert plt.get_fignums() == []


def saved(figure: Figure, stem) -> list:
    """Save through figures.save and check both files: PNG of the figure's size at DPI, a real PDF."""
    width, height = figure.get_size_inches()
    paths = figures.save(figure, stem)
    assert [path.name for path in paths] == [f"{stem.name}.png", f"{stem.name}.pdf"]
    assert all(path.is_file() and path.stat().st_size > 0 for path in paths)
    assert mpimg.imread(paths[0]).shape[:2] == (round(height * DPI), round(width * DPI))
    assert paths[1].read_bytes().startswith(b"%PDF")
    return paths


def check_files(paths: list, width_inches: float) -> None:
    """The files a public figure function wrote: PNG and PDF, the PNG as wide as the figure was meant to be."""
    png, pdf = paths
    assert png.suffix == ".png" and pdf.suffix == ".pdf" and png.stem == pdf.stem
    assert png.stat().st_size > 0 and pdf.read_bytes().startswith(b"%PDF")
    assert mpimg.imread(png).shape[1] == round(width_inches * DPI)


def legend_texts(figure: Figure) -> list[str]:
    (legend,) = figure.legends
    return [text.get_text() for text in legend.get_texts()]


def tick_texts(labels_: list) -> list[str]:
    return [label.get_text().replace("\n", " ") for label in labels_]


# ---------------------------------------------------------------------------------------------------- labels


def test_labels_and_orders():
    assert [labels.algorithm_label(name) for name in ["m3ddpg", "maddpg", "ddpg", "qmix"]] == [
        "Minimax", "MA", "DDPG", "qmix"]
    assert labels.scenario_label("predator-prey") == "Predator-prey"
    assert labels.scenario_label("my-world") == "my-world"
    assert labels.algorithm_order(["qmix", "maddpg", "ddpg", "iql", "m3ddpg", "maddpg"]) == [
        "m3ddpg", "maddpg", "ddpg", "iql", "qmix"]
    assert labels.scenario_order(["zoo", "predator-prey", "keep-away", "alpha", *ENVS]) == [*ENVS, "alpha", "zoo"]


def test_styles_red_blue_and_distinct():
    assert labels.style("m3ddpg")["color"] == labels.KNOWN_STYLES["m3ddpg"]["color"]
    red, blue = (matplotlib.colors.to_rgb(labels.style(name)["color"]) for name in ["m3ddpg", "maddpg"])
    assert red[0] > max(red[1:]) and blue[2] > max(blue[:2])
    among = ["m3ddpg", "maddpg", "ddpg", "qmix", "iql"]
    looks = [labels.style(name, among) for name in among]
    for key in ["color", "linestyle", "marker", "hatch"]:
        assert len({str(look[key]) for look in looks}) == len(among), key
    assert labels.style("qmix") == labels.style("qmix", ["qmix"])  # deterministic, no hashing


# ---------------------------------------------------------------------------------------------------- Figure 2


def test_figure2_bars_legend_and_files(tmp_path):
    figure = figures.draw_figure2(scores_table(ENVS, ["maddpg", "m3ddpg"]))
    assert legend_texts(figure) == ["Minimax vs Minimax", "Minimax vs MA", "MA vs Minimax", "MA vs MA"]
    (axes,) = figure.axes
    bars = [container for container in axes.containers if isinstance(container, BarContainer)]
    assert [len(container) for container in bars] == [4, 4, 4, 4]
    assert [container.get_label() for container in bars] == legend_texts(figure)
    assert tick_texts(axes.get_xticklabels()) == NAMES
    assert axes.get_ylabel() == "Normalised score"
    # bars within a cluster in legend order, left to right, clusters in the paper's order
    lefts = [[bar.get_x() for bar in container] for container in bars]
    assert np.all(np.diff(np.array(lefts), axis=0) > 0)
    assert np.all(np.diff(np.array(lefts), axis=1) > 0)
    # hatching tells the adversaries apart without colour
    assert bars[0][0].get_hatch() != bars[1][0].get_hatch()
    assert figure.get_size_inches()[0] == pytest.approx(figures.COLUMN_WIDTH)
    saved(figure, tmp_path / "figure2")


def test_figure2_heights_follow_the_table():
    table = scores_table(ENVS[:1], ["m3ddpg", "maddpg"])
    figure = figures.draw_figure2(table)
    heights = [container[0].get_height() for container in figure.axes[0].containers
               if isinstance(container, BarContainer)]
    expected = table.set_index(["normal_algo", "adversary_algo"])["score"]
    assert heights == [expected[pair] for pair in [("m3ddpg", "m3ddpg"), ("m3ddpg", "maddpg"),
                                                    ("maddpg", "m3ddpg"), ("maddpg", "maddpg")]]


def test_figure2_partial_run_with_a_user_algorithm(tmp_path):
    table = scores_table(["physical-deception", "keep-away"], ["qmix", "m3ddpg", "maddpg"])
    paths = figures.figure2(table, tmp_path / "nested" / "figure2.partial")
    assert [path.name for path in paths] == ["figure2.partial.png", "figure2.partial.pdf"]
    check_files(paths, figures.COLUMN_WIDTH)
    figure = figures.draw_figure2(table)
    assert legend_texts(figure) == [f"{normal} vs {adversary}" for normal in ["Minimax", "MA", "qmix"]
                                    for adversary in ["Minimax", "MA", "qmix"]]
    assert tick_texts(figure.axes[0].get_xticklabels()) == ["Keep-away", "Physical deception"]


# ---------------------------------------------------------------------------------------------------- Figure 3


def test_figure3_panels_lines_and_files(tmp_path):
    figure = figures.draw_figure3(disruption_table(list(reversed(ENVS)), ["maddpg", "m3ddpg"]))
    assert [axes.get_title() for axes in figure.axes] == NAMES
    assert figure.get_size_inches()[0] == pytest.approx(figures.TEXT_WIDTH)
    assert legend_texts(figure) == ["Minimax", "MA"]
    for axes in figure.axes:
        lines = axes.get_lines()
        assert [line.get_label() for line in lines] == ["Minimax", "MA"]
        assert [line.get_color() for line in lines] == [labels.style("m3ddpg")["color"],
                                                       labels.style("maddpg")["color"]]
        assert lines[0].get_linestyle() != lines[1].get_linestyle()
        assert len(axes.collections) == 2  # one CI band per line
    assert figure._supxlabel.get_text() == "Disruptor training episodes"
    assert figure._supylabel.get_text() == "Normal agents' reward"
    saved(figure, tmp_path / "figure3")


def test_robustness_panels_lines_and_a_title_clear_of_the_legend(tmp_path):
    rows = [{"env": "predator-prey", "threat": threat, "side": side, "algo": algo, "strength": strength,
             "mean": 10 - strength, "mean_low": 9 - strength, "mean_high": 11 - strength}
            for threat, side in [("obs-noise", "normal"), ("traitor", "normal"), ("obs-noise", "adversary")]
            for algo in ["maddpg", "m3ddpg"] for strength in [0.0, 0.1, 0.2]]
    figure = figures.draw_robustness(pd.DataFrame(rows), "predator-prey")
    assert [axes.get_title() for axes in figure.axes] == ["obs-noise", "traitor", "obs-noise (adversary)"]
    colors = [labels.style("m3ddpg")["color"], labels.style("maddpg")["color"]]
    assert all([line.get_color() for line in axes.get_lines()] == colors for axes in figure.axes)
    assert legend_texts(figure) == ["Minimax", "MA"] and figure.legends[0].get_title().get_text() == "Predator-prey"
    figure.draw_without_rendering()  # lays the figure out: every figure-level text clear of the legend
    legend = figure.legends[0].get_window_extent()
    assert not any(text.get_text() and text.get_window_extent().overlaps(legend)
                   for text in [*figure.texts, figure._suptitle, figure._supxlabel, figure._supylabel] if text)
    saved(figure, tmp_path / "robustness")


def test_figure3_one_victim_algorithm_two_scenarios(tmp_path):
    table = disruption_table(["predator-prey", "keep-away"], ["maddpg"])
    figure = figures.draw_figure3(table)
    assert [axes.get_title() for axes in figure.axes] == ["Keep-away", "Predator-prey"]
    assert legend_texts(figure) == ["MA"]
    check_files(figures.figure3(table, tmp_path / "figure3-partial"), figures.COLUMN_WIDTH)


# ---------------------------------------------------------------------------------------------------- heat map


def test_heatmap_grouped_annotated_and_files(tmp_path):
    keys = checkpoints(["maddpg", "qmix", "m3ddpg"], 2)
    table = pd.concat([matrix_table("keep-away", keys), matrix_table("predator-prey", keys[:2])])
    figure = figures.draw_heatmap(table, "keep-away")
    axes = figure.axes[0]
    rows = tick_texts(axes.get_yticklabels())
    assert [label.split()[0] for label in rows] == ["Minimax", "Minimax", "MA", "MA", "qmix", "qmix"]
    assert tick_texts(axes.get_xticklabels()) == rows  # one name per checkpoint on both axes
    assert len(set(rows)) == len(rows) and max(len(label) for label in rows) <= 8 + figures.CHECKPOINT_CHARS
    assert axes.get_title() == "Keep-away"
    assert len(axes.texts) == 36
    assert figure.axes[1].get_ylabel() == "Mean normal reward"
    saved(figure, tmp_path / "heatmap")


def test_heatmap_large_matrix_is_not_annotated():
    figure = figures.draw_heatmap(matrix_table("keep-away", checkpoints(["m3ddpg"], 13)), "keep-away")
    assert len(figure.axes[0].texts) == 0


def test_heatmap_unknown_scenario(tmp_path):
    with pytest.raises(ValueError, match="no rows for scenario 'keep-away'"):
        figures.heatmap(matrix_table("predator-prey", checkpoints(["m3ddpg"], 2)), "keep-away", tmp_path / "h")


def test_checkpoint_labels_short_and_distinct():
    assert figures.checkpoint_labels([("maddpg", "runs/a/seed0"), ("m3ddpg", "runs/a/seed1")]) == [
        "MA seed0", "Minimax seed1"]
    # the same last component: more of the path tells them apart
    assert figures.checkpoint_labels([("maddpg", "runs/seed0/final"), ("maddpg", "runs/seed1/final")]) == [
        "MA seed0/final", "MA seed1/final"]
    long = [("qmix", "x/" + "a" * 40 + str(index)) for index in range(3)]
    shortened = figures.checkpoint_labels(long)
    assert len(set(shortened)) == 3 and all(len(label) <= len("qmix ") + figures.CHECKPOINT_CHARS
                                            for label in shortened)


# ---------------------------------------------------------------------------------------------------- training


def test_training_curves_one_legend_entry_per_algorithm(tmp_path):
    table = training_table(["keep-away", "covert-communication"], ["maddpg", "qmix", "m3ddpg"], seeds=3)
    figure = figures.draw_training_curves(table)
    assert [axes.get_title() for axes in figure.axes] == ["Covert communication", "Keep-away"]
    assert legend_texts(figure) == ["Minimax", "MA", "qmix"]
    for axes in figure.axes:
        colours = [line.get_color() for line in axes.get_lines()]
        assert colours == [labels.style(name, ["m3ddpg", "maddpg", "qmix"])["color"]
                           for name in ["m3ddpg", "maddpg", "qmix"] for _ in range(3)]
    assert figure._supxlabel.get_text() == "Training episodes"
    check_files(figures.training_curves(table, tmp_path / "training"), figures.COLUMN_WIDTH)


def test_training_curves_draw_their_lines_in_one_order_in_every_process():
    """Labels whose numbers read the same ("alpha-0.1" and "alpha-0.01") are drawn in one order whatever the
    process's string hashing (the two seeds below order a set of the two labels differently)."""
    script = """
import pandas as pd
from results import figures
rows = [{"env": "keep-away", "checkpoint": f"zoo/alpha-sensitivity/keep-away/alpha-{alpha}/seed-0",
         "normal_algo": "m3ddpg", "adversary_algo": "m3ddpg", "episodes": episode,
         "reward_normal_team": shift + episode / 1000, "reward_adversary_team": 0.0}
        for alpha, shift in (("0.1", 0.0), ("0.01", 3.0)) for episode in (1000, 2000)]
figure = figures.draw_training_curves(pd.DataFrame(rows))
print([float(line.get_ydata()[0]) for line in figure.axes[0].get_lines()])
"""
    root = Path(__file__).resolve().parent.parent
    orders = {subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, cwd=root,
                             env={**os.environ, "PYTHONHASHSEED": seed}).stdout for seed in ("0", "1")}
    assert len(orders) == 1, orders


# ---------------------------------------------------------------------------------------------------- input


@pytest.mark.parametrize("function, columns, extra", [
    (figures.figure2, figures.FIGURE2_COLUMNS, ()),
    (figures.figure3, figures.FIGURE3_COLUMNS, ()),
    (figures.heatmap, figures.HEATMAP_COLUMNS, ("keep-away",)),
    (figures.training_curves, figures.TRAINING_COLUMNS, ()),
])
def test_bad_input(function, columns, extra, tmp_path):
    with pytest.raises(ValueError, match="no rows to plot"):
        function(pd.DataFrame(columns=columns), *extra, tmp_path / "empty")
    with pytest.raises(ValueError, match="missing columns"):
        function(pd.DataFrame({"env": ["keep-away"]}), *extra, tmp_path / "missing")
    assert list(tmp_path.iterdir()) == []


def test_duplicate_rows_are_refused():
    table = scores_table(["keep-away"], ["maddpg"])
    with pytest.raises(ValueError, match="aggregate them first"):
        figures.draw_figure2(pd.concat([table, table]))


def test_output_is_deterministic(tmp_path):
    table = scores_table(ENVS[:1], ["m3ddpg", "maddpg"])
    first = figures.figure2(table, tmp_path / "a")
    second = figures.figure2(table, tmp_path / "b")
    assert [path.read_bytes() for path in first] == [path.read_bytes() for path in second]
