#!/usr/bin/env bash
# The record's stress run (README "Robustness beyond opponents"): the default suite (`--threat all`, every threat
# at its own five strengths where it applies) on the zoo's members of seeds 0-2 (PLAN.md, the stress record's
# entry), the normal teams perturbed; then its report. The run's small files and the report are copied to
# results/reference/stress/ and committed; the per-episode file (tens of millions of rows) stays in
# runs/record/stress. Safe to rerun: finished cells and traitors come back from the cache (runs/cache), and an
# interrupted run continues from them.
# The run may span sessions while the code moves on, so it runs on the sources of one commit (CODE_COMMIT, the
# one it started at): cache keys include the code version, and a later tree would recompute everything.
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
CODE_COMMIT=c0fa714
out=runs/record/stress
dest=results/reference/stress
code=runs/record/stress-code
mkdir -p runs/record "$code"
git archive "$CODE_COMMIT" arena agents tournaments ':(exclude)agents/zoo' | tar -x -C "$code"
ln -sfn "$PWD/agents/zoo" "$code/agents/zoo"  # the zoo itself is the working tree's (its members are named so)
export PYTHONPATH="$PWD/$code"  # ahead of the editable install: these sources, not the working tree's
population=()
for env in covert-communication keep-away physical-deception predator-prey; do
    for algo in maddpg ddpg m3ddpg; do
        for seed in 0 1 2; do population+=(--population "agents/zoo/$env/$algo/seed-$seed"); done
    done
done
start=$(date +%s)
./run arena stress --envs all "${population[@]}" --threat all --jobs 2 --no-report --out "$out" >> "$out.log" 2>&1
unset PYTHONPATH  # the report is made by the working tree's code
./run arena report "$out" --out "$dest/report"
cp "$out/run.json" "$out/stress_means.csv" "$out/prepared_curves.csv" "$dest/"
git add "$dest"
git commit -q -m "Record: the stress suite on the zoo's seeds 0-2 ($(( $(date +%s) - start )) s of this session)" -- "$dest"
