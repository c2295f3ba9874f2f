#!/usr/bin/env bash
# The decisive record's zoo build (results/reference/PLAN.md, 2026-12-17): `arena zoo train` with the plan's
# defaults in the background, and every member it adds to the zoo committed on its own as soon as its manifest
# row appears. Safe to rerun: finished members are skipped, interrupted ones resume from runs/zoo.
#     results/reference/zoo_build.sh [ARGS...]   (ARGS go to arena zoo train; default --jobs 2 --batch 2)
set -uo pipefail
cd "$(dirname "$0")/../.."
zoo=agents/zoo
mkdir -p runs
args=("$@")
[ ${#args[@]} -eq 0 ] && args=(--jobs 2 --batch 2)
./run arena zoo train "${args[@]}" > runs/zoo_build.log 2>&1 &
build=$!
commit_new_members() {
  local new
  new=$(comm -13 <(git show HEAD:$zoo/manifest.csv | cut -d, -f8 | sort) <(cut -d, -f8 "$zoo/manifest.csv" | sort))
  [ -z "$new" ] && return
  local count=$(( $(wc -l < "$zoo/manifest.csv") - 1 ))
  local dirs=()
  for path in $new; do dirs+=("$zoo/$path"); done
  git add "$zoo/manifest.csv" "$zoo/plan.json" "${dirs[@]}"
  for try in 1 2 3 4 5 6; do  # another process may hold git's index lock for a moment
    git commit -q -m "Zoo: $(echo $new) ($count members listed)" -- "$zoo/manifest.csv" "$zoo/plan.json" "${dirs[@]}" \
      && break
    sleep 7
  done
}
while kill -0 "$build" 2>/dev/null; do
  sleep 60
  commit_new_members
done
wait "$build"; status=$?
commit_new_members
echo "$(date -u) arena zoo train exited with status $status (log: runs/zoo_build.log)"
exit "$status"
