#!/usr/bin/env bash
# The record's stress run (README "Robustness beyond opponents"): the default suite (`--threat all`, every threat
# at its own five strengths where it applies) on the zoo's members of seeds 0-2 (PLAN.md, the stress record's
# entry), the normal teams perturbed; then its report. One run per scenario (runs/record/stress/<scenario>): the
# pinned sources hold a run's whole episode table in memory, about 25 GB for all four scenarios' 59 million rows,
# and predator-prey's alone fit (PLAN.md, 2026-12-18). The runs' small files and the report are copied
# to results/reference/stress/ and committed; the per-episode files stay in runs/record/stress. Safe to rerun:
# finished cells and traitors come back from the cache (runs/cache), and an interrupted run continues from them.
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
envs=(covert-communication keep-away physical-deception predator-prey)
start=$(date +%s)
for env in "${envs[@]}"; do
    population=()
    for algo in maddpg ddpg m3ddpg; do
        for seed in 0 1 2; do population+=(--population "agents/zoo/$env/$algo/seed-$seed"); done
    done
    [ -f "$out/$env/run.json" ] && continue  # this scenario's run finished in an earlier session
    ./run arena stress --envs "$env" "${population[@]}" --threat all --jobs 2 --no-report --out "$out/$env" \
        >> "$out.log" 2>&1
done
unset PYTHONPATH  # the report is made by the working tree's code
./run arena report "$out" --out "$dest/report"
for env in "${envs[@]}"; do
    mkdir -p "$dest/$env"
    cp "$out/$env/run.json" "$out/$env/stress_means.csv" "$out/$env/prepared_curves.csv" "$dest/$env/"
done
git add "$dest"
git commit -q -m "Record: the stress suite on the zoo's seeds 0-2 ($(( $(date +%s) - start )) s of this session)" -- "$dest"
