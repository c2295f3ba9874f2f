#!/usr/bin/env bash
# The decisive record's last commands (results/reference/PLAN.md, 2026-12-17 (g) and 2026-12-18): once the 120
# members of purpose zoo and their disruption parts are in, the cross-play of the 10-seed zoo with the random team
# and the record's report, which read nothing else; once the whole plan is built and every new victim has its
# part, the alpha cross-play and the alpha report. Each result is committed as it lands. Safe to rerun: finished
# cells come back from the cache (runs/cache) and a step finished on this machine is skipped.
#     results/reference/record_final.sh          run what is ready, exit 3 at the first step that is not
#     results/reference/record_final.sh --wait   wait for the build and the parts (beside zoo_build.sh and
#                                                disrupt_victims.sh), then run everything
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/reference/record_plan.sh  # planned, listed, pending
ref=results/reference
wait=false
[ "${1:-}" = "--wait" ] && wait=true
scenarios=(covert-communication keep-away physical-deception predator-prey)

until_ready() {  # $1: a test command; waits for it with --wait, else exits 3
  until "$@"; do
    $wait || { echo "not ready: $(listed) of $planned members listed, $(pending | wc -l) parts missing"; exit 3; }
    sleep 600
  done
}
zoo_done() { [ "$(listed_zoo)" -ge "$planned_zoo" ] && [ -z "$(pending | grep -v '^alpha-sensitivity/')" ]; }
parts_done() { [ "$(listed)" -ge "$planned" ] && [ -z "$(pending)" ]; }
field() { python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))[sys.argv[2]])' "$1" "$2" 2>/dev/null || true; }
cells_in() { field "$1" cells; }
commit() {  # $1: message, then the paths; nothing if they did not change; retried while git's index is locked
  local message=$1; shift
  [ -z "$(git status --porcelain -- "$@")" ] && return
  git add -A -- "$@"
  for try in 1 2 3 4 5 6; do git commit -q -m "$message" -- "$@" && return; sleep 7; done
  return 1
}
crossplay() {  # $1: the record's folder name, $2: its cells (4 scenarios x teams^2), then the populations
  local name=$1 cells=$2; shift 2
  local out=runs/record/$name args=()
  for population in "$@"; do args+=(--population "$population"); done
  # the reports read the episodes, so a cross-play committed by an earlier session runs again (from the cache)
  if [ ! -f "$out/episodes.parquet" ] || [ "$(cells_in "$out/run.json")" != "$cells" ]; then
    ./run arena crossplay --envs all "${args[@]}" --no-report --out "$out"
  fi
  [ "$(cells_in "$out/run.json")" = "$cells" ] || { echo "$out has $(cells_in "$out/run.json") cells, not $cells"; exit 1; }
  [ "$(cells_in "$ref/$name/run.json")" = "$cells" ] && return  # committed already
  mkdir -p "$ref/$name" && cp "$out/matrix.csv" "$out/run.json" "$ref/$name/"
  commit "Record: $name of the 10-seed zoo, populations $* ($cells cells, $(field "$out/run.json" wall_time_s) s)" \
    "$ref/$name"
}
report() {  # $1: the record's folder name, then the runs it is made from
  local name=$1 start=$(date +%s); shift
  # runs/: a report committed by an earlier session runs again (results/reference/report/ holds the 3-seed one)
  [ -f "runs/record/$name.committed" ] && return
  rm -rf "runs/record/$name"
  ./run arena report "$@" --allow-mixed --out "runs/record/$name"
  rm -rf "${ref:?}/$name" && cp -r "runs/record/$name" "$ref/$name"
  commit "Record: $name, arena report of $1 and $(( $# - 1 )) disruption folders ($(( $(date +%s) - start )) s)" \
    "$ref/$name"
  touch "runs/record/$name.committed"
}

until_ready zoo_done
./run arena zoo verify
crossplay crossplay 3844 zoo random  # per scenario 30 zoo teams and the random team
# the record's report: the zoo's victims only (seeds 0-2 in the first parts, one folder per algorithm and scenario;
# seeds 3-9 one folder per victim), so no alpha-sensitivity team enters its tables and claims
zoo_parts=()
for env in "${scenarios[@]}"; do zoo_parts+=("$ref/disruption/$env"); for algo in ddpg maddpg m3ddpg; do
  zoo_parts+=("$ref/disruption/$algo-$env"); done; done
report report runs/record/crossplay "${zoo_parts[@]}"
until_ready parts_done
./run arena zoo verify  # again: every member of the plan, the sensitivity members' among them
crossplay crossplay-alpha 6400 zoo zoo-alpha  # per scenario 30 zoo teams and 10 alpha-sensitivity teams
# the alpha report: every team of both populations and every part, the alpha-sensitivity victims' with them
report alpha-report runs/record/crossplay-alpha "$ref/disruption"
echo "$(date -u) the record's commands are done: read $ref/report/REPORT.md and $ref/alpha-report/REPORT.md"
