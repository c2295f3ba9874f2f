"""Figures for the paper: Figure 2 (cross-play scores), Figure 3 (disruptive adversaries), cross-play heat maps and
training curves.

Each `figure2`, `figure3`, `heatmap` and `training_curves` writes `<stem>.png` (200 dpi) and `<stem>.pdf` and
returns the two paths; the `draw_*` functions behind them return the `Figure` for inspection. Figures are
`matplotlib.figure.Figure` objects drawn on the Agg canvas, never pyplot's: no display is needed, nothing is left
open in pyplot, and importing this module does not switch the backend (and close the figures) of an interactive
session. Sizes fit a paper column (3.3 in) or the text width (7 in); series differ in line style, marker or hatch
as well as colour, so the figures read in greyscale. Output is byte-for-byte deterministic: the PDF carries no
creation date.
"""

from __future__ import annotations

import io
import math
import re
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter

from arena.files import atomic_write_bytes
from results.labels import algorithm_label, algorithm_order, scenario_label, scenario_order, style

COLUMN_WIDTH = 3.3  # inches: one column of a two-column paper
TEXT_WIDTH = 7.0  # inches: the full text width
DPI = 200
PANELS_PER_ROW = 4  # the paper's Figure 3 has its four scenarios side by side
ANNOTATE_MAX = 12  # heat maps up to this many rows and columns get their values written in the cells
CHECKPOINT_CHARS = 16  # heat-map tick labels: at most this many characters of the checkpoint's name

FIGURE2_COLUMNS = ["env", "normal_algo", "adversary_algo", "score", "score_low", "score_high"]
FIGURE3_COLUMNS = ["env", "victim_algo", "episode", "mean", "low", "high"]
HEATMAP_COLUMNS = ["env", "normal_checkpoint", "normal_algo", "adversary_checkpoint", "adversary_algo",
                   "normal_reward"]
TRAINING_COLUMNS = ["env", "checkpoint", "normal_algo", "adversary_algo", "episodes", "reward_normal_team",
                    "reward_adversary_team"]

# Small type for a 3.3 in column: 7 pt text is about a paper's footnote size once printed.
RC: dict[Any, Any] = {  # matplotlib types rcParams keys as literals
    "font.size": 7,
    "axes.titlesize": 7.5,
    "axes.labelsize": 7,
    "xtick.labelsize": 6.5,
    "ytick.labelsize": 6.5,
    "legend.fontsize": 6.5,
    "figure.titlesize": 7.5,
    "figure.labelsize": 7,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "lines.linewidth": 1.2,
    "lines.markersize": 3.2,
    "hatch.linewidth": 0.6,
    "pdf.fonttype": 42,  # TrueType in the PDF: text stays text, as journals ask
}
# hatch colours of their own came with matplotlib 3.10; before it, hatches take the edge colour (black)
HATCH_COLOURS = hasattr(Patch, "set_hatchcolor")


# ---------------------------------------------------------------------------------------------------- helpers


def _validated(frame: pd.DataFrame, columns: list[str], numeric: list[str], what: str) -> pd.DataFrame:
    """The needed columns of `frame`, names as str and numbers as float; ValueError on a missing column or no rows."""
    if not isinstance(frame, pd.DataFrame):
        raise TypeError(f"{what}: expected a pandas DataFrame, got {type(frame).__name__}")
    missing = [column for column in columns if column not in frame.columns]
    if missing:
        raise ValueError(f"{what}: missing columns {missing}; expected {columns}")
    if frame.empty:
        raise ValueError(f"{what}: no rows to plot (empty table)")
    out = frame[columns].copy()
    for column in columns:
        if column in numeric:
            out[column] = pd.to_numeric(out[column], errors="raise").astype(float)
        else:
            out[column] = out[column].astype(str)
    return out.reset_index(drop=True)


def _unique(frame: pd.DataFrame, keys: list[str], what: str) -> None:
    """One row per key: two rows for one bar or point would be silently overplotted otherwise."""
    duplicated = frame.duplicated(keys, keep=False)
    if duplicated.any():
        example = frame.loc[duplicated, keys].iloc[0].to_dict()
        raise ValueError(f"{what}: {int(duplicated.sum())} rows share their {keys}, e.g. {example}; "
                         "aggregate them first")


def _luminance(color: Any) -> float:
    red, green, blue = to_rgb(color)
    return 0.299 * red + 0.587 * green + 0.114 * blue


def _ink(color: Any) -> str:
    """Black on light colours, white on dark ones: for hatching and for numbers written on a colour."""
    return "black" if _luminance(color) > 0.5 else "white"


def _wrap(label: str, chars: int) -> str:
    return textwrap.fill(label, max(chars, 6), break_long_words=False, break_on_hyphens=False)


def _episodes(value: float, _position: int) -> str:
    """Tick labels in thousands (5k, 10k): whole numbers of episodes are too wide for a narrow panel."""
    return f"{value / 1000:g}k" if abs(value) >= 1000 else f"{value:g}"


def _markevery(points: int, slot: int, series: int, markers: int = 7) -> tuple[int, int]:
    """About `markers` markers a line, staggered between series so that markers of close lines do not coincide."""
    step = max(1, math.ceil(points / markers))
    return (slot * step // max(series, 1)) % step, step


def _panels(count: int, row_height: float) -> tuple[Figure, list[Axes]]:
    """`count` panels, PANELS_PER_ROW to a row: the text width for three or more side by side, else a column."""
    columns = min(count, PANELS_PER_ROW)
    rows = math.ceil(count / columns)
    width = TEXT_WIDTH if columns >= 3 else COLUMN_WIDTH
    figure = Figure(figsize=(width, 0.35 + row_height * rows), layout="constrained")
    grid = figure.subplots(rows, columns, squeeze=False)
    axes = list(grid.ravel())
    for extra in axes[count:]:
        extra.remove()
    return figure, axes[:count]


def _algorithm_handles(algorithms: Sequence[str]) -> list[Line2D]:
    """Legend entries per algorithm, so that many lines of one algorithm give one entry."""
    handles = []
    for algorithm in algorithms:
        look = style(algorithm, algorithms)
        handles.append(Line2D([], [], color=look["color"], linestyle=look["linestyle"], marker=look["marker"],
                              label=algorithm_label(algorithm)))
    return handles


def save(figure: Figure, stem: str | Path) -> list[Path]:
    """Write `figure` to `<stem>.png` and `<stem>.pdf` (folders made as needed), release it, return the paths."""
    stem = Path(stem)
    # not stem.with_suffix: a stem such as "heatmap.keep-away" has no suffix to replace
    paths = [stem.parent / f"{stem.name}.png", stem.parent / f"{stem.name}.pdf"]
    try:
        stem.parent.mkdir(parents=True, exist_ok=True)
        with mpl.rc_context(RC):  # some settings (hatch widths) are read when drawing, not when the artist is made
            for path, metadata in zip(paths, [{}, {"CreationDate": None}], strict=True):
                buffer = io.BytesIO()
                figure.savefig(buffer, format=path.suffix[1:], dpi=DPI, metadata=metadata)
                atomic_write_bytes(path, buffer.getvalue())
    finally:
        figure.clear()  # no pyplot manager holds it; clearing frees the artists at once
    return paths


# ---------------------------------------------------------------------------------------------------- Figure 2


def draw_figure2(scores: pd.DataFrame) -> Figure:
    """Figure 2: per scenario a cluster of bars, one per (normal algorithm vs adversary algorithm), with CI whiskers.

    Bars are filled in the normal algorithm's colour and hatched with the adversary algorithm's pattern. A pair
    absent from one scenario leaves its slot empty, so that a bar's place always means the same pair.
    """
    frame = _validated(scores, FIGURE2_COLUMNS, ["score", "score_low", "score_high"], "figure2")
    _unique(frame, ["env", "normal_algo", "adversary_algo"], "figure2")
    envs = scenario_order(frame["env"])
    normals, adversaries = algorithm_order(frame["normal_algo"]), algorithm_order(frame["adversary_algo"])
    algorithms = algorithm_order([*normals, *adversaries])
    present = set(zip(frame["normal_algo"], frame["adversary_algo"], strict=True))
    pairs = [(normal, adversary) for normal in normals for adversary in adversaries if (normal, adversary) in present]
    indexed = frame.set_index(["env", "normal_algo", "adversary_algo"])

    bars = len(envs) * len(pairs)
    width = COLUMN_WIDTH if bars <= 20 else TEXT_WIDTH  # bars stay at least ~0.12 in wide
    # legend above the axes, never over the bars; column by column, so that a column is one normal algorithm
    full_grid = len(pairs) == len(normals) * len(adversaries)
    columns = min(len(normals) if full_grid and len(normals) <= (2 if width == COLUMN_WIDTH else 4) else 2, len(pairs))
    legend_rows = math.ceil(len(pairs) / columns)
    with mpl.rc_context(RC):
        # a taller figure for a taller legend, so that the bars keep their height
        figure = Figure(figsize=(width, 2.0 + 0.14 * legend_rows), layout="constrained")
        axes = figure.add_subplot()
        cluster = 0.82  # of the unit spacing between scenarios; the rest separates the clusters
        bar = cluster / len(pairs)
        centres = np.arange(len(envs), dtype=float)
        for slot, (normal, adversary) in enumerate(pairs):
            rows = indexed.reindex([(env, normal, adversary) for env in envs])
            score = rows["score"].to_numpy()
            # whiskers from the interval; a missing or inverted bound draws no whisker rather than a wrong one
            below = np.nan_to_num(score - rows["score_low"].to_numpy(), nan=0.0).clip(min=0)
            above = np.nan_to_num(rows["score_high"].to_numpy() - score, nan=0.0).clip(min=0)
            face = style(normal, algorithms)["color"]
            hatching = {"hatch": style(adversary, algorithms)["hatch"]}
            if HATCH_COLOURS:
                hatching["hatchcolor"] = _ink(face)  # white hatching on the dark blue, else it vanishes
            axes.bar(centres - cluster / 2 + bar * (slot + 0.5), score, bar, yerr=np.vstack([below, above]),
                     color=face, edgecolor="black", linewidth=0.5, **hatching,
                     label=f"{algorithm_label(normal)} vs {algorithm_label(adversary)}",
                     error_kw={"elinewidth": 0.7, "capsize": 1.5, "capthick": 0.7, "ecolor": "black"})
        # scenario names wrapped to the width of their cluster (about 3.5 pt a character at 6.5 pt type)
        plot_width_pt = (width - 0.45) * 72
        axes.set_xticks(centres, [_wrap(scenario_label(env), int(plot_width_pt / len(envs) / 3.5)) for env in envs])
        axes.tick_params(axis="x", length=0)
        axes.set_xlim(-0.5, len(envs) - 0.5)
        values = frame[["score", "score_low", "score_high"]].to_numpy().ravel()
        values = values[np.isfinite(values)]
        # the 0..1 range of a normalised score, widened only if an interval leaves it
        axes.set_ylim(values.min(initial=0.0), values.max(initial=1.0) + 0.02)
        axes.set_ylabel("Normalised score")
        axes.yaxis.grid(True, linewidth=0.4, color="#cccccc")
        axes.set_axisbelow(True)
        figure.legend(loc="outside upper center", ncols=columns, handlelength=1.6, handleheight=1.1,
                      columnspacing=1.2)
    return figure


def figure2(scores: pd.DataFrame, stem: str | Path) -> list[Path]:
    """Figure 2 from normalised scores (columns FIGURE2_COLUMNS) to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_figure2(scores), stem)


# ---------------------------------------------------------------------------------------------------- Figure 3


def _episode_panel(axes: Axes, env: str) -> None:
    axes.set_title(scenario_label(env))
    axes.xaxis.set_major_formatter(FuncFormatter(_episodes))
    axes.margins(x=0.02)


def _label_curves(figure: Figure, xlabel: str, ylabel: str, algorithms: list[str], title: str | None = None
                  ) -> None:
    """Shared axis labels and one legend by algorithm above the panels of a curve figure, the figure's `title`
    as the legend's (a suptitle and an outside legend share the top edge, and constrained layout lays one over
    the other)."""
    figure.supxlabel(xlabel)
    figure.supylabel(ylabel)
    figure.legend(handles=_algorithm_handles(algorithms), loc="outside upper center", ncols=len(algorithms),
                  title=title)


def draw_figure3(curves: pd.DataFrame) -> Figure:
    """Figure 3: per scenario, the frozen normal team's reward against the disruptor's training episodes, one
    line per victim algorithm with its CI band."""
    frame = _validated(curves, FIGURE3_COLUMNS, ["episode", "mean", "low", "high"], "figure3")
    _unique(frame, ["env", "victim_algo", "episode"], "figure3")
    envs, algorithms = scenario_order(frame["env"]), algorithm_order(frame["victim_algo"])
    with mpl.rc_context(RC):
        figure, panels = _panels(len(envs), row_height=1.75)
        for axes, env in zip(panels, envs, strict=True):
            for slot, algorithm in enumerate(algorithms):
                part = frame[(frame["env"] == env) & (frame["victim_algo"] == algorithm)].sort_values("episode")
                if part.empty:
                    continue
                look = style(algorithm, algorithms)
                axes.fill_between(part["episode"], part["low"], part["high"], color=look["color"], alpha=0.2,
                                  linewidth=0)
                axes.plot(part["episode"], part["mean"], color=look["color"], linestyle=look["linestyle"],
                          marker=look["marker"], markevery=_markevery(len(part), slot, len(algorithms)),
                          label=algorithm_label(algorithm))
            _episode_panel(axes, env)
        _label_curves(figure, "Disruptor training episodes", "Normal agents' reward", algorithms)
    return figure


def figure3(curves: pd.DataFrame, stem: str | Path) -> list[Path]:
    """Figure 3 from disruption curves (columns FIGURE3_COLUMNS) to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_figure3(curves), stem)


# ---------------------------------------------------------------------------------------------------- heat map


def _natural(text: str) -> tuple[list[Any], str]:
    """Sort key: seed2 before seed10; the text itself breaks ties ("alpha-0.1" and "alpha-0.01" read the same
    numbers), so an order never depends on the order the labels came in."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)], text


def _shorten(text: str, chars: int) -> str:
    """At most `chars` characters, cut in the middle: a checkpoint's name often differs only at its end (seed, time)."""
    if len(text) <= chars:
        return text
    head = (chars - 1) // 2
    return f"{text[:head]}…{text[len(text) - (chars - 1 - head):]}"


def _distinctive(names: Sequence[str], algorithms: Sequence[str]) -> list[str]:
    """Each name without the tokens that every name has (run prefix, scenario, a shared date) and without its own
    algorithm's name, which the label shows already: 'train-keep-away-maddpg-vs-maddpg-20261213-050754' among
    runs of one day becomes '050754'."""
    tokens = [[token for token in re.split(r"[-_.\s]+", name) if token] for name in names]
    common = set.intersection(*(set(each) for each in tokens)) if len(tokens) > 1 else set()
    return ["-".join(token for token in each if token not in common and token.lower() != algorithm.lower()) or name
            for name, algorithm, each in zip(names, algorithms, tokens, strict=True)]


def checkpoint_labels(keys: Sequence[tuple[str, str]], chars: int = CHECKPOINT_CHARS) -> list[str]:
    """Short, distinct tick labels for (algorithm, checkpoint path) pairs: the algorithm's label and the path's last
    component, less what all the names share, cut to `chars` characters; more of the path, or a longer cut, only
    where that is needed to tell two apart."""
    algorithms = [algorithm for algorithm, _ in keys]
    parts = [[part for part in re.split(r"[/\\]", checkpoint) if part] or [checkpoint] for _, checkpoint in keys]
    labels: list[str] = []
    for depth in range(1, max(len(each) for each in parts) + 1):
        whole = ["/".join(each[-depth:]) for each in parts]
        for names in (_distinctive(whole, algorithms), whole):
            for limit in (chars, 2 * chars, None):
                labels = [f"{algorithm_label(algorithm)} {name if limit is None else _shorten(name, limit)}"
                          for algorithm, name in zip(algorithms, names, strict=True)]
                if len(set(labels)) == len(labels):
                    return labels
    # the same algorithm and path twice cannot come out of a pivot; number them rather than fail
    return [f"{label} #{index}" for index, label in enumerate(labels)]


def _checkpoints(frame: pd.DataFrame, side: str) -> list[tuple[str, str]]:
    """(algorithm, checkpoint) pairs of one side, grouped by algorithm in algorithm order, names sorted naturally."""
    keys = set(zip(frame[f"{side}_algo"], frame[f"{side}_checkpoint"], strict=True))
    rank = {algorithm: index for index, algorithm in enumerate(algorithm_order(key[0] for key in keys))}
    return sorted(keys, key=lambda key: (rank[key[0]], _natural(key[1])))


def _group_edges(keys: Sequence[tuple[str, str]]) -> list[float]:
    """Positions between two algorithm groups, for separating lines."""
    return [index - 0.5 for index in range(1, len(keys)) if keys[index][0] != keys[index - 1][0]]


def _cell_text(value: float) -> str:
    digits = 0 if abs(value) >= 100 else 1 if abs(value) >= 10 else 2
    return f"{value:.{digits}f}".replace("-", "\N{MINUS SIGN}")  # the minus of the tick labels, not a hyphen


def draw_heatmap(matrix: pd.DataFrame, env: str) -> Figure:
    """Cross-play heat map of one scenario: normal checkpoints as rows, adversary checkpoints as columns, both
    grouped by algorithm; values written in the cells of a small matrix."""
    frame = _validated(matrix, HEATMAP_COLUMNS, ["normal_reward"], "heatmap")
    frame = frame[frame["env"] == env]
    if frame.empty:
        raise ValueError(f"heatmap: no rows for scenario {env!r}; the matrix has {scenario_order(matrix['env'])}")
    _unique(frame, ["normal_checkpoint", "adversary_checkpoint"], "heatmap")
    rows, columns = _checkpoints(frame, "normal"), _checkpoints(frame, "adversary")
    values = frame.pivot_table(index=["normal_algo", "normal_checkpoint"],
                               columns=["adversary_algo", "adversary_checkpoint"], values="normal_reward",
                               aggfunc="first", dropna=False)
    grid = values.reindex(index=pd.MultiIndex.from_tuples(rows), columns=pd.MultiIndex.from_tuples(columns))
    data = np.ma.masked_invalid(grid.to_numpy(dtype=float))

    width = COLUMN_WIDTH if len(columns) <= 6 else TEXT_WIDTH
    cell = min(0.45, (width - 1.9) / len(columns))  # inches; 1.9 in for row labels and the colour bar
    height = min(9.0, max(2.0, len(rows) * cell + 1.3))  # 1.3 in for the title and the slanted column labels
    annotate = len(rows) <= ANNOTATE_MAX and len(columns) <= ANNOTATE_MAX
    with mpl.rc_context(RC):
        figure = Figure(figsize=(width, height), layout="constrained")
        axes = figure.add_subplot()
        colormap = mpl.colormaps["cividis"].with_extremes(bad="white")  # cividis: brightness rises with the value
        image = axes.imshow(data, cmap=colormap, aspect="auto", interpolation="nearest")
        everyone = sorted(set(rows) | set(columns))
        label = dict(zip(everyone, checkpoint_labels(everyone), strict=True))  # one name per checkpoint, both axes
        axes.set_xticks(range(len(columns)), [label[key] for key in columns], rotation=40, ha="right",
                        rotation_mode="anchor")
        axes.set_yticks(range(len(rows)), [label[key] for key in rows])
        axes.tick_params(length=0)
        axes.spines[:].set_visible(False)
        for edge in _group_edges(rows):
            axes.axhline(edge, color="white", linewidth=1.5)
        for edge in _group_edges(columns):
            axes.axvline(edge, color="white", linewidth=1.5)
        if annotate:
            size = 6 if cell >= 0.3 else 5
            for (row, column), value in np.ndenumerate(grid.to_numpy(dtype=float)):
                if np.isfinite(value):
                    axes.text(column, row, _cell_text(value), ha="center", va="center", fontsize=size,
                              color=_ink(colormap(image.norm(value))))
        axes.set_xlabel("Adversary checkpoint")
        axes.set_ylabel("Normal checkpoint")
        axes.set_title(scenario_label(env))
        # about 0.12 in thick at any size: a fixed fraction of a text-wide figure makes a slab of it
        colourbar = figure.colorbar(image, ax=axes, fraction=0.15, pad=0.02, aspect=max(12.0, (height - 1.3) / 0.12))
        colourbar.set_label("Mean normal reward")
        colourbar.outline.set_linewidth(0.5)
    return figure


def heatmap(matrix: pd.DataFrame, env: str, stem: str | Path) -> list[Path]:
    """The cross-play heat map of scenario `env` (columns HEATMAP_COLUMNS) to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_heatmap(matrix, env), stem)


# ---------------------------------------------------------------------------------------------------- training


def draw_training_curves(curves: pd.DataFrame) -> Figure:
    """Learning curves: per scenario, one line per checkpoint for the normal team's mean episode reward, styled by
    its normal algorithm; one legend entry per algorithm."""
    frame = _validated(curves, TRAINING_COLUMNS, ["episodes", "reward_normal_team", "reward_adversary_team"],
                       "training_curves")
    _unique(frame, ["env", "checkpoint", "episodes"], "training_curves")
    envs, algorithms = scenario_order(frame["env"]), algorithm_order(frame["normal_algo"])
    rank = {algorithm: index for index, algorithm in enumerate(algorithms)}
    with mpl.rc_context(RC):
        figure, panels = _panels(len(envs), row_height=1.75)
        for axes, env in zip(panels, envs, strict=True):
            part = frame[frame["env"] == env]
            runs = sorted(set(zip(part["normal_algo"], part["checkpoint"], strict=True)),
                          key=lambda key: (rank[key[0]], _natural(key[1])))
            for slot, (algorithm, checkpoint) in enumerate(runs):
                run = part[(part["checkpoint"] == checkpoint) & (part["normal_algo"] == algorithm)]
                run = run.sort_values("episodes")
                look = style(algorithm, algorithms)
                # thin, slightly transparent lines: several seeds of one algorithm overlap
                axes.plot(run["episodes"], run["reward_normal_team"], color=look["color"],
                          linestyle=look["linestyle"], linewidth=0.9, alpha=0.85, marker=look["marker"],
                          markersize=2.5, markevery=_markevery(len(run), slot, len(runs), markers=5))
            _episode_panel(axes, env)
        _label_curves(figure, "Training episodes", "Normal team's reward", algorithms)
    return figure


def training_curves(curves: pd.DataFrame, stem: str | Path) -> list[Path]:
    """Training curves (columns TRAINING_COLUMNS) to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_training_curves(curves), stem)



# ---------------------------------------------------------------------------------------------------- alpha


ALPHA_COLUMNS = ["env", "alpha", "measure", "value", "value_low", "value_high"]
ALPHA_MEASURES = {"figure2_gap": "Figure 2's gap", "figure3_end": "Figure 3's end return"}


def draw_alpha_sweep(sweep: pd.DataFrame) -> Figure:
    """Per scenario (columns) and measure (rows): the value against M3DDPG's alpha with its CI, MADDPG at 0;
    the alphas are evenly spaced, since the grid is logarithmic and 0 has no logarithm."""
    frame = _validated(sweep, ALPHA_COLUMNS, ["alpha", "value", "value_low", "value_high"], "alpha sweep")
    _unique(frame, ["env", "measure", "alpha"], "alpha sweep")
    envs = scenario_order(frame["env"])
    measures = [m for m in ALPHA_MEASURES if m in set(frame["measure"])]
    alphas = sorted(frame["alpha"].unique())
    look = style("m3ddpg")
    with mpl.rc_context(RC):
        figure = Figure(figsize=(TEXT_WIDTH if len(envs) >= 3 else COLUMN_WIDTH, 0.35 + 1.6 * len(measures)),
                        layout="constrained")
        grid = figure.subplots(len(measures), len(envs), squeeze=False)
        for row, measure in enumerate(measures):
            for column, env in enumerate(envs):
                axes = grid[row, column]
                points = frame[(frame["env"] == env) & (frame["measure"] == measure)].sort_values("alpha")
                x = [alphas.index(alpha) for alpha in points["alpha"]]
                errors = np.vstack([points["value"] - points["value_low"], points["value_high"] - points["value"]])
                axes.errorbar(x, points["value"], yerr=np.nan_to_num(errors), color=look["color"],
                              marker=look["marker"], linestyle=look["linestyle"], capsize=2, linewidth=0.9)
                axes.set_xticks(range(len(alphas)), ["MA" if alpha == 0 else f"{alpha:g}" for alpha in alphas])
                axes.set_title(scenario_label(env) if row == 0 else "")
                if column == 0:
                    axes.set_ylabel(ALPHA_MEASURES[measure])
        figure.supxlabel("M3DDPG's alpha (MA: MADDPG, alpha = 0)")
    return figure


def alpha_sweep(sweep: pd.DataFrame, stem: str | Path) -> list[Path]:
    """The alpha figure from `results.alpha_sensitivity.sweep` to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_alpha_sweep(sweep), stem)


# ---------------------------------------------------------------------------------------------------- ratings

RATING_COLUMNS = ["env", "rating", "role", "entity", "value", "value_low", "value_high"]
SWEEP_COLUMNS = ["env", "alpha", "role", "entity", "mass"]
PROFILE_COLUMNS = ["algo", "tau", "fraction", "low", "high"]
ROLE_LABELS = {"normal": "normal team", "adversary": "adversary"}


def draw_ratings(ratings: pd.DataFrame, titles: dict[str, str]) -> Figure:
    """Algorithm-level ratings with their CIs: one row of panels per rating (`titles`: rating -> axis label),
    one panel per scenario, the normal and adversary roles side by side, a marker per algorithm."""
    frame = _validated(ratings, RATING_COLUMNS, ["value", "value_low", "value_high"], "ratings")
    _unique(frame, ["env", "rating", "role", "entity"], "ratings")
    envs, algorithms = scenario_order(frame["env"]), algorithm_order(frame["entity"])
    names = [name for name in titles if name in set(frame["rating"])]
    with mpl.rc_context(RC):
        figure = Figure(figsize=(TEXT_WIDTH if len(envs) >= 3 else COLUMN_WIDTH, 0.45 + 1.35 * len(names)),
                        layout="constrained")
        grid = figure.subplots(len(names), len(envs), squeeze=False)
        width = 0.7 / max(len(algorithms), 1)
        for row, name in enumerate(names):
            for column, env in enumerate(envs):
                axes = grid[row, column]
                for slot, algorithm in enumerate(algorithms):
                    look = style(algorithm, algorithms)
                    for x, role in enumerate(("normal", "adversary")):
                        part = frame[(frame["env"] == env) & (frame["rating"] == name) & (frame["role"] == role)
                                     & (frame["entity"] == algorithm)]
                        if part.empty:
                            continue
                        value, low, high = part.iloc[0][["value", "value_low", "value_high"]]
                        error = [[max(value - low, 0.0)], [max(high - value, 0.0)]] if np.isfinite(low) else None
                        axes.errorbar(x - 0.35 + width * (slot + 0.5), value, yerr=error, color=look["color"],
                                      marker=look["marker"], linestyle="none", capsize=1.5, elinewidth=0.7)
                axes.set_xticks([0, 1], [ROLE_LABELS["normal"], ROLE_LABELS["adversary"]])
                axes.set_xlim(-0.5, 1.5)
                if row == 0:
                    axes.set_title(scenario_label(env))
                if column == 0:
                    axes.set_ylabel(_wrap(titles[name], 18))
        figure.legend(handles=_algorithm_handles(algorithms), loc="outside upper center", ncols=len(algorithms))
    return figure


def ratings_figure(ratings: pd.DataFrame, titles: dict[str, str], stem: str | Path) -> list[Path]:
    """`draw_ratings` to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_ratings(ratings, titles), stem)


def draw_alpharank_sweep(sweep: pd.DataFrame) -> Figure:
    """alpha-Rank's sweep: per scenario and role, each algorithm's stationary mass against the selection
    intensity alpha (log scale)."""
    frame = _validated(sweep, SWEEP_COLUMNS, ["alpha", "mass"], "alpharank_sweep")
    _unique(frame, ["env", "role", "entity", "alpha"], "alpharank_sweep")
    envs, algorithms = scenario_order(frame["env"]), algorithm_order(frame["entity"])
    with mpl.rc_context(RC):
        figure = Figure(figsize=(TEXT_WIDTH if len(envs) >= 3 else COLUMN_WIDTH, 0.45 + 1.5 * 2),
                        layout="constrained")
        grid = figure.subplots(2, len(envs), squeeze=False, sharey=True)
        for row, role in enumerate(("normal", "adversary")):
            for column, env in enumerate(envs):
                axes = grid[row, column]
                for slot, algorithm in enumerate(algorithms):
                    part = frame[(frame["env"] == env) & (frame["role"] == role) & (frame["entity"] == algorithm)]
                    if part.empty:
                        continue
                    part = part.sort_values("alpha")
                    look = style(algorithm, algorithms)
                    axes.plot(part["alpha"], part["mass"], color=look["color"], linestyle=look["linestyle"],
                              marker=look["marker"], markevery=_markevery(len(part), slot, len(algorithms)))
                axes.set_xscale("log")
                axes.set_ylim(-0.03, 1.03)
                axes.set_title(f"{scenario_label(env)}: {ROLE_LABELS[role]}")
        figure.supxlabel("Selection intensity alpha")
        figure.supylabel("alpha-Rank mass")
        figure.legend(handles=_algorithm_handles(algorithms), loc="outside upper center", ncols=len(algorithms))
    return figure


def alpharank_sweep(sweep: pd.DataFrame, stem: str | Path) -> list[Path]:
    """`draw_alpharank_sweep` to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_alpharank_sweep(sweep), stem)


def draw_performance_profiles(profiles: pd.DataFrame) -> Figure:
    """Performance profiles (rliable's): per algorithm, the fraction of its runs' normalised scores above tau,
    with the bootstrap band."""
    frame = _validated(profiles, PROFILE_COLUMNS, ["tau", "fraction", "low", "high"], "performance_profiles")
    _unique(frame, ["algo", "tau"], "performance_profiles")
    algorithms = algorithm_order(frame["algo"])
    with mpl.rc_context(RC):
        figure = Figure(figsize=(COLUMN_WIDTH, 2.2), layout="constrained")
        axes = figure.subplots()
        for algorithm in algorithms:
            part = frame[frame["algo"] == algorithm].sort_values("tau")
            look = style(algorithm, algorithms)
            axes.fill_between(part["tau"], part["low"], part["high"], color=look["color"], alpha=0.2, linewidth=0,
                              step="post")
            axes.step(part["tau"], part["fraction"], where="post", color=look["color"], linestyle=look["linestyle"],
                      label=algorithm_label(algorithm))
        axes.set_xlabel("Normalised score tau")
        axes.set_ylabel("Fraction of runs with score > tau")
        axes.set_ylim(-0.02, 1.02)
        axes.legend(handles=_algorithm_handles(algorithms))
    return figure


def performance_profiles(profiles: pd.DataFrame, stem: str | Path) -> list[Path]:
    """`draw_performance_profiles` to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_performance_profiles(profiles), stem)


# ---------------------------------------------------------------------------------------------------- robustness

ROBUSTNESS_COLUMNS = ["env", "threat", "side", "algo", "strength", "mean", "mean_low", "mean_high"]


def draw_robustness(curves: pd.DataFrame, env: str) -> Figure:
    """One scenario's robustness curves: a panel per threat (and perturbed side), the perturbed team's mean
    return against the threat's strength, one line per algorithm with its CI band."""
    frame = _validated(curves, ROBUSTNESS_COLUMNS, ["strength", "mean", "mean_low", "mean_high"], "robustness")
    frame = frame[frame["env"] == env]
    if frame.empty:
        raise ValueError(f"robustness: no rows for scenario {env!r}")
    _unique(frame, ["threat", "side", "algo", "strength"], "robustness")
    panels_of = list(dict.fromkeys(zip(frame["threat"], frame["side"], strict=True)))
    algorithms = algorithm_order(frame["algo"])
    with mpl.rc_context(RC):
        figure, panels = _panels(len(panels_of), row_height=1.45)
        for axes, (threat, side) in zip(panels, panels_of, strict=True):
            for slot, algorithm in enumerate(algorithms):
                part = frame[(frame["threat"] == threat) & (frame["side"] == side) & (frame["algo"] == algorithm)]
                if part.empty:
                    continue
                part = part.sort_values("strength")
                look = style(algorithm, algorithms)
                axes.fill_between(part["strength"], part["mean_low"], part["mean_high"], color=look["color"],
                                  alpha=0.2, linewidth=0)
                axes.plot(part["strength"], part["mean"], color=look["color"], linestyle=look["linestyle"],
                          marker=look["marker"], markevery=_markevery(len(part), slot, len(algorithms)))
            axes.set_title(threat if side == "normal" else f"{threat} (adversary)")
            axes.margins(x=0.02)
        _label_curves(figure, "Strength", "Perturbed team's return", algorithms, title=scenario_label(env))
    return figure


def robustness(curves: pd.DataFrame, env: str, stem: str | Path) -> list[Path]:
    """`draw_robustness` to `<stem>.png` and `<stem>.pdf`."""
    return save(draw_robustness(curves, env), stem)
