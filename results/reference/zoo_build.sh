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
  # The new rows are read from the manifest as staged, not as it is on disk: the build may append a row between
  # the two reads, and a row is only written once its member folder is complete, so every staged row has its
  # folder. (Reading the file on disk committed a row without its folder once: physical-deception/maddpg/seed-8.)
  local new
  git add "$zoo/manifest.csv"
  new=$(comm -13 <(git show HEAD:$zoo/manifest.csv | cut -d, -f8 | sort) <(git show :$zoo/manifest.csv | cut -d, -f8 | sort))
  [ -z "$new" ] && return
  local count=$(( $(git show :$zoo/manifest.csv | wc -l) - 1 ))
  local dirs=()
  for path in $new; do dirs+=("$zoo/$path"); done
  git add "$zoo/plan.json" "${dirs[@]}"
  for try in 1 2 3 4 5 6; do  # another process may hold git's index lock for a moment
    # Without pathspecs: `commit -- paths` would take the manifest from disk again, not as staged.
    git commit -q -m "Zoo: $(echo $new) ($count members listed)" && break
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
