"""What the model zoo cost to train, read from its manifest (`agents.model_zoo`): the record's wall times.

The members of a batch (`tournaments.zoo_training`: trained as one in one process) share its wall time in their
manifest rows, so a batch is the members of one scenario and machine with the same wall time to the millisecond;
a lone run is a batch of one.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from agents.model_zoo import Entry, ZooError


def training_time(entries: Sequence[Entry]) -> pd.DataFrame:
    """What the members cost to train, per purpose and scenario, and in all: members, batches (one process each;
    a batch of two purposes counts in both rows), the process-seconds they took, and per member its batch's wall
    time over the batch's size (median, least, most). The builds ran their processes side by side, so the
    process-seconds exceed a build's own wall time."""
    if not entries:
        raise ZooError("no members: the zoo's manifest lists none")
    rows = pd.DataFrame([{"purpose": e.purpose, "env": e.env, "machine": e.machine, "wall": e.wall_time_s}
                         for e in entries])
    batches = rows.groupby(["env", "machine", "wall"])
    rows = rows.assign(batch=batches.ngroup(), per_member=rows.wall / batches.wall.transform("size"))

    def summary(group: pd.DataFrame) -> pd.Series:  # a batch's process-seconds are spread over its members
        return pd.Series({"members": len(group), "batches": group.batch.nunique(),
                          "process_s": group.per_member.sum(), "median_s": group.per_member.median(),
                          "least_s": group.per_member.min(), "most_s": group.per_member.max()})

    table = rows.groupby(["purpose", "env"], sort=False).apply(summary, include_groups=False).reset_index()
    total = pd.DataFrame([{"purpose": "all", "env": "all", **summary(rows)}])
    table = pd.concat([table, total], ignore_index=True)
    return table.astype({"members": int, "batches": int})
