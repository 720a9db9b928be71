#!/usr/bin/env bash
# The decisive runs of docs/decisions.md ("The decisive runs"): batches of training seeds, each
# trained and evaluated from one git worktree of one commit, so that every batch has the same code
# fingerprint and `python -m evidence.merge seeds` merges them. Checkpoints and outputs go to this checkout's runs/.
#
#   git worktree add /tmp/decisive 0452275          # the commit of results/decisive/s0-1.json
#   benchmarks/decisive.sh /tmp/decisive "2 3" "4 5"  # then copy runs/decisive-sS1-S2/results.json to
#                                                     # results/decisive/sS1-S2.json; python -m evidence.pages --update
#
# With STUDY set, each batch runs those studies instead (`--study $STUDY`), reusing the default
# batches' checkpoints where a study needs a default policy, into runs/decisive-STUDY-sS1-S2
# (spaces as dashes), copied to results/decisive/studies/sS1-S2.json for "ate l1-error" (C6, C7)
# and to results/decisive/studies-STUDY/sS1-S2.json for a study batched on its own (C8, C5):
#
#   STUDY="ate l1-error" benchmarks/decisive.sh /tmp/decisive "6"
#   STUDY=regression benchmarks/decisive.sh /tmp/decisive "2 3" "4 5" "6"
#
# With MAZE set (Medium or Large), each batch is the default run on PointMaze_$MAZE-v3
# (benchmarks/pointmaze.py, the optional extra), with checkpoints of its own, into
# runs/decisive-maze-$MAZE-sS1-S2, copied to results/decisive/mazes/$MAZE/sS1-S2.json:
#
#   MAZE=Medium benchmarks/decisive.sh /tmp/decisive "0 1" "2 3" "4"
#
# With STUDY=scale and POINTS set (labels of registry.SCALE_POINTS joined by '|'), each batch runs those
# scale points only (`--scale-points`), into runs/decisive-scale-sS1-S2-SLUG (SLUG: the labels'
# letters and digits), copied to results/decisive/studies-scale/sS1-S2-SLUG.json; batches of points
# and seeds merge like batches of seeds (merge.merge_scale):
#
#   STUDY=scale POINTS="W=16|W=32|W=64|W=32, 1/3 steps" benchmarks/decisive.sh /tmp/scale "0" "1"
#
# PRESET (default plateau, the 24,000-step recipe's name in the pinned commits these batches run
# from; a worktree of a commit from 2026-12-22 on calls it 24000-steps) is the --preset passed.
#
# A batch that is killed goes on when rerun: from the checkpoints of the policies it finished, and,
# from a worktree of a commit with checkpoints.Partial (docs/decisions.md, "The twice-the-steps point
# resumes"), from part-way through the ones it was training (`phase=resume` in its log; the
# earlier segments' logs stay beside it as NAME.log.1, NAME.log.2, ...).
set -euo pipefail
wt=$1; shift
root=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$root/runs"
if [ -n "${STUDY:-}" ] && [ -n "${MAZE:-}" ]; then echo "error: STUDY and MAZE: set one, not both" >&2; exit 2; fi
if [ -n "${POINTS:-}" ] && [ "${STUDY:-}" != scale ]; then echo "error: POINTS: only with STUDY=scale" >&2; exit 2; fi
for batch in "$@"; do
  ckpt=$root/runs/decisive-checkpoints; script=(train_toy.py); study=()
  if [ -n "${STUDY:-}" ]; then name=decisive-${STUDY// /-}-s${batch// /-}; study=(--study $STUDY)
    if [ -n "${POINTS:-}" ]; then
      IFS='|' read -r -a labels <<< "$POINTS"; study+=(--scale-points "${labels[@]}")
      slug=$(printf '%s-' "${labels[@]}" | tr -cd 'A-Za-z0-9-'); name=$name-${slug%-}
    fi
  elif [ -n "${MAZE:-}" ]; then name=decisive-maze-$MAZE-s${batch// /-}; ckpt=$root/runs/decisive-maze-checkpoints-$MAZE
    script=(benchmarks/pointmaze.py --env "PointMaze_$MAZE-v3")
  else name=decisive-s${batch// /-}; fi
  log=$root/runs/$name.log; n=1  # a rerun keeps the earlier logs (NAME.log.1, .2, ...): a resumed
  while [ -e "$log.$n" ]; do n=$((n + 1)); done  # batch's segments each say what they did and cost
  if [ -e "$log" ]; then mv "$log" "$log.$n"; fi
  (cd "$wt" && "$root/.venv/bin/python" "${script[@]}" --preset "${PRESET:-plateau}" "${study[@]}" --seeds $batch \
     --eval-seed 300000 --episodes-per-task 200 --ckpt-dir "$ckpt" \
     --out "$root/runs/$name") > "$log" 2>&1
done
# Landing a batch that resumed: every segment's log, in order, goes beside its results file, so that
# its cost row says it resumed (`page_sources._runs_of`; the file's own wall time is its last segment's):
#
#   cat $(ls runs/NAME.log.* | sort -t. -k3 -n) runs/NAME.log > results/decisive/studies-scale/sS-SLUG.log
#
# (Notes go below the loop, never above it: a running bash goes on reading this file at its old
# offset once the loop ends, so bytes added above it would run as commands.)
