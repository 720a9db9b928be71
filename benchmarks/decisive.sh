#!/usr/bin/env bash
# The decisive runs of docs/decisions.md ("The decisive runs"): batches of training seeds, each
# trained and evaluated from one git worktree of one commit, so that every batch has the same code
# fingerprint and ledger.py merges them. Checkpoints and outputs go to this checkout's runs/.
#
#   git worktree add /tmp/decisive 0452275          # the commit of results/decisive/s0-1.json
#   benchmarks/decisive.sh /tmp/decisive "2 3" "4 5"  # then copy runs/decisive-sS1-S2/results.json to
#                                                     # results/decisive/sS1-S2.json and run pages.py --update
#
# With STUDY set, each batch runs those studies instead (`--study $STUDY`), reusing the default
# batches' checkpoints where a study needs a default policy, into runs/decisive-STUDY-sS1-S2
# (spaces as dashes), copied to results/decisive/studies/sS1-S2.json for "ate l1-error" (C6, C7)
# and to results/decisive/studies-STUDY/sS1-S2.json for a study batched on its own (C8, C5):
#
#   STUDY="ate l1-error" benchmarks/decisive.sh /tmp/decisive "6"
#   STUDY=regression benchmarks/decisive.sh /tmp/decisive "2 3" "4 5" "6"
set -euo pipefail
wt=$1; shift
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$root/runs"
for batch in "$@"; do
  if [ -n "${STUDY:-}" ]; then name=decisive-${STUDY// /-}-s${batch// /-}; study=(--study $STUDY)
  else name=decisive-s${batch// /-}; study=(); fi
  (cd "$wt" && "$root/.venv/bin/python" train_toy.py --preset plateau "${study[@]}" --seeds $batch \
     --eval-seed 300000 --episodes-per-task 200 --ckpt-dir "$root/runs/decisive-checkpoints" \
     --out "$root/runs/$name") > "$root/runs/$name.log" 2>&1
done
