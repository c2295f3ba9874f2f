#!/usr/bin/env bash
# Does the current code compute the record's training numbers as commit BASE did? (results/reference/PLAN.md: a
# change to the learner, the rollout or the engine during the build is checked before the next part runs.)
#     results/reference/training_identity.sh BASE [OUT]
# Runs six short `arena train` runs (predator-prey MADDPG and M3DDPG, covert communication MADDPG and M3DDPG,
# keep-away DDPG, physical deception M3DDPG; 400 episodes, 20 worlds) and one `arena disrupt` run with BASE's code
# and with the working tree's, on this machine and its .venv, and compares the weights' sha256 and the disruptor's
# final returns. Prints IDENTICAL, or the runs that differ and exits 1. Float results are compared on one machine
# only: another CPU's kernels may round differently, so BASE is always rerun here rather than trusted from a file.
set -euo pipefail
cd "$(dirname "$0")/../.."
base=${1:?usage: training_identity.sh BASE [OUT]}
out=$(realpath -m "${2:-runs/training-identity}")
[ -x .venv/bin/python ] || ./run python -c "" > /dev/null  # ./run builds the environment on first use
rm -rf "$out" && mkdir -p "$out"
git worktree add -q --detach "$out/base-code" "$base"
trap 'git worktree remove --force "$out/base-code"' EXIT

fingerprint() {  # CODE RUNS: the sha256 lines of one code tree's runs
  local code=$1 runs=$2 pair env algo
  # -P: no current directory ahead of PYTHONPATH, so `code` is what is imported (not this checkout's packages)
  arena() { PYTHONPATH="$code" nice -n 5 .venv/bin/python -P -c "from arena.cli import main; main()" "$@" > /dev/null 2>&1; }
  for pair in predator-prey:maddpg predator-prey:m3ddpg covert-communication:maddpg covert-communication:m3ddpg \
              keep-away:ddpg physical-deception:m3ddpg; do
    env=${pair%%:*}; algo=${pair##*:}
    arena train --env "$env" --algo "$algo" --episodes 400 --num-envs 20 --batch-size 64 --buffer-size 20000 \
      --learning-starts 500 --log-every 200 --save-every 400 --out "$runs/$env-$algo"
    echo "train $env $algo $(sha256sum "$runs/$env-$algo/weights.safetensors" | cut -d' ' -f1)"
  done
  arena disrupt --victim "$runs/predator-prey-maddpg" --seeds 0 --jobs 1 --episodes 300 --eval-every 100 \
    --num-envs 50 --learning-starts 2000 --batch-size 128 --buffer-size 20000 --no-report --out "$runs/disrupt" \
    --cache "$runs/cache"
  PYTHONPATH="$code" .venv/bin/python -P -c "import arena, sys; assert arena.__file__.startswith(sys.argv[1])" "$code"
  echo "disruptor $(find "$runs/disrupt" -name weights.safetensors -exec sha256sum {} + | cut -d' ' -f1)"
  # the final returns by configuration, whatever columns a version adds beside them
  .venv/bin/python -c "import pandas as pd, sys; f = pd.read_csv(sys.argv[1]); \
print('returns', pd.util.hash_pandas_object(f[['config', 'normal_reward', 'adversary_reward']], index=False).sum())" \
    "$runs/disrupt/final_episodes.csv"
}

fingerprint "$out/base-code" "$out/base" > "$out/base.txt"
fingerprint "$PWD" "$out/current" > "$out/current.txt"
if diff "$out/base.txt" "$out/current.txt"; then
  echo "IDENTICAL: $(wc -l < "$out/current.txt") fingerprints of $base and the working tree"
else
  echo "DIFFERENT from $base (above: < $base, > the working tree)"
  exit 1
fi
