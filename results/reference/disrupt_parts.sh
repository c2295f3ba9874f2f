#!/usr/bin/env bash
# The record's disruption runs (results/reference/PLAN.md), one (victim algorithm, scenario) part at a time:
# each part missing from results/reference/disruption/ is run once its three zoo members are in the manifest,
# then its run.json, curves.csv and final.csv are copied there and committed. Safe to rerun: finished parts are
# skipped, and an interrupted part's finished disruptor runs come back from the cache (runs/cache).
set -uo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
ready() {  # all three zoo members of $1 (algorithm) in $2 (scenario) are in the manifest
  [ "$(grep -c "^$2,$1,[012],.*,zoo," agents/zoo/manifest.csv)" = 3 ]
}
for algo in maddpg ddpg m3ddpg; do
  for env in keep-away physical-deception covert-communication predator-prey; do
    dest=results/reference/disruption/$algo-$env
    [ -f "$dest/final.csv" ] && continue
    until ready "$algo" "$env"; do sleep 60; done
    out=runs/record/disrupt-$algo-$env
    mkdir -p runs/record
    start=$(date +%s)
    if ! ./run arena disrupt --victim "$algo" --envs "$env" --seeds 0,1,2 --jobs 1 --no-report --out "$out" \
        > "$out.log" 2>&1; then
      echo "$(date) FAILED $algo $env (see $out.log)"
      continue
    fi
    mkdir -p "$dest" && cp "$out/run.json" "$out/curves.csv" "$out/final.csv" "$dest/"
    git add "$dest"
    for try in 1 2 3 4 5 6; do  # another process may hold git's index lock for a moment
      git commit -q -m "Record: disruption of the $algo zoo members in $env, 3 disruptor seeds each \
($(( $(date +%s) - start )) s)" -- "$dest" && break
      sleep 7
    done
    echo "$(date) done $algo $env"
  done
done
