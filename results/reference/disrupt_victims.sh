#!/usr/bin/env bash
# The decisive record's disruption (results/reference/PLAN.md, 2026-12-17 (d)): one part per new victim, run
# as soon as the victim is in the zoo's manifest: zoo members of seeds 3-9 get disruptor seeds 0, 1, 2 and
# alpha-sensitivity members seed 0, with the plan's budget and stopping rule (the defaults of arena disrupt).
# Each part's run.json, curves.csv and final.csv go to results/reference/disruption/<member path>/ and are
# committed on their own. Safe to rerun: finished parts are skipped, an interrupted part's finished disruptor
# runs come back from the cache (runs/cache). Exits when every member of the zoo's plan has its part.
set -uo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
source results/reference/record_plan.sh  # planned, listed, pending
while true; do
  todo=$(pending)
  if [ -z "$todo" ]; then
    [ "$(listed)" -ge "$planned" ] && break
    sleep 300
    continue
  fi
  for path in $todo; do
    case $path in alpha-sensitivity/*) seeds=0 ;; *) seeds=0,1,2 ;; esac
    out=runs/record/disrupt/$path dest=results/reference/disruption/$path
    mkdir -p "$(dirname "$out")"
    start=$(date +%s)
    if ! ./run arena disrupt --victim "agents/zoo/$path" --seeds "$seeds" --jobs 1 --no-report --out "$out" \
        > "$out.log" 2>&1; then
      echo "$(date -u) FAILED $path (see $out.log)"
      continue
    fi
    mkdir -p "$dest" && cp "$out/run.json" "$out/curves.csv" "$out/final.csv" "$dest/"
    git add "$dest"
    for try in 1 2 3 4 5 6; do  # another process may hold git's index lock for a moment
      git commit -q -m "Record: disruption of zoo/$path, disruptor seeds $seeds ($(( $(date +%s) - start )) s)" \
        -- "$dest" && break
      sleep 7
    done
    echo "$(date -u) done $path"
  done
done
echo "$(date -u) every planned victim has its disruption part"
