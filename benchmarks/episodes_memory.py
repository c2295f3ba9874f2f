"""Memory of a stress episodes table a row: its labels as categories (`tournaments.crossplay.block_table`, today)
against a pandas string a row (the table as it was built before 1c283d4), on a synthetic predator-prey run.

    python benchmarks/episodes_memory.py [--cells 400]

Each cell is 2500 configurations of one (normal, adversary) pair of a 9 x 9 population under one threat, its
labels as `arena stress` writes them. Prints bytes a row, pandas' deep memory usage of each table.
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from arena.configs import SET_SIZE
from tournaments.crossplay import block_table
from tournaments.stress import EPISODE_COLUMNS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=int, default=400)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    blocks = [{"env": "predator-prey", "threat": "obs-noise", "variant": "obs-noise", "side": "normal",
               "strength": 0.1 * (cell % 5), "normal_checkpoint": f"zoo/predator-prey/maddpg/seed-{cell % 9}",
               "normal_algo": "maddpg", "adversary_checkpoint": f"zoo/predator-prey/m3ddpg/seed-{cell // 9 % 9}",
               "adversary_algo": "m3ddpg", "config": np.arange(SET_SIZE), "normal_reward": rng.random(SET_SIZE),
               "adversary_reward": rng.random(SET_SIZE), "normal_sha256": f"{cell % 9:064x}",
               "adversary_sha256": f"{cell // 9 % 9 + 9:064x}"} for cell in range(args.cells)]
    strings = pd.concat([pd.DataFrame(block) for block in blocks], ignore_index=True)[EPISODE_COLUMNS]
    categories = block_table(blocks, EPISODE_COLUMNS)
    for name, table in [("a string a row (before)", strings), ("categories (block_table)", categories)]:
        print(f"{name:26} {len(table):>11,} rows {table.memory_usage(deep=True).sum() / len(table):6.0f} bytes a row")


if __name__ == "__main__":
    main()
