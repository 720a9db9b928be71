#!/usr/bin/env bash
# C2 at 96,000 steps, the ledger across sittings (docs/benchmark.md, decision 4, "C2 at 96,000
# steps"): training seeds 20, 21, ... 44 in order, one at a time, each the three single horizons and
# MoH{10,20,30} on 200 episodes per task from 400,000, one worker, from a worktree of the pinned
# commit. A sitting runs the next seed; when it must stop, `save` commits what it has, so the next
# sitting (on any machine) goes on from there:
#
#   nohup benchmarks/c2_ledger.sh run > /dev/null 2>&1 &   # restores results/c2-96000/state/, trains
#   benchmarks/c2_ledger.sh save                            # before the sitting ends (or after a seed):
#   git add results/c2-96000 && git commit                  #   state, finished seeds' results and logs
#
# `run` after a killed segment goes on from the partial states (checkpoints.Partial); each segment's
# log is kept (runs/c2-96000-sS.log.1, .2, ...) and `save` joins them beside the landed seed.
# (Notes go below the case, never above it: a running bash reads this file at its old offset.)
set -euo pipefail
PIN=ab1afef  # the commit that adds the plan; fingerprint 60e1a8ff47c3c273 (results/plan.json: certified)
root=$(cd "$(dirname "$0")/.." && pwd)
state=$root/results/c2-96000/state; ckpt=$root/runs/c2-96000-checkpoints; wt=${C2_WORKTREE:-/tmp/c2-$PIN}
next_seed() {
  for s in $(seq 20 44); do [ -e "$root/results/c2-96000/s$s.json" ] || { echo "$s"; return; }; done
  echo none
}
s=$(next_seed)
case "${1:-}" in
  run)
    [ "$s" = none ] && { echo "all 25 seeds are in results/c2-96000/" >&2; exit 0; }
    [ -d "$wt" ] || git -C "$root" worktree add -q "$wt" "$PIN"
    mkdir -p "$ckpt" "$root/runs"
    if [ -d "$state" ]; then cp -p "$state"/* "$ckpt"/ 2>/dev/null || true; fi
    log=$root/runs/c2-96000-s$s.log; n=1
    while [ -e "$log.$n" ]; do n=$((n + 1)); done
    if [ -e "$log" ]; then mv "$log" "$log.$n"; fi
    (cd "$wt" && "$root/.venv/bin/python" train_toy.py --policies H=10 H=20 H=30 'MoH{10,20,30}' \
       --train-steps 96000 --seeds "$s" --eval-seed 400000 --episodes-per-task 200 --jobs 1 \
       --ckpt-dir "$ckpt" --out "$root/runs/c2-96000-s$s") > "$log" 2>&1 ;;
  save)
    [ "$s" = none ] && exit 0
    mkdir -p "$state"
    if [ -e "$root/runs/c2-96000-s$s/results.json" ]; then  # the seed is done: land it, drop its state
      cp "$root/runs/c2-96000-s$s/results.json" "$root/results/c2-96000/s$s.json"
      cat $(ls "$root"/runs/c2-96000-s$s.log.* 2>/dev/null | sort -t. -k3 -n) "$root/runs/c2-96000-s$s.log" \
        > "$root/results/c2-96000/s$s.log"
      rm -f "$state"/*-seed$s.*
      echo "landed seed $s: results/c2-96000/s$s.json"
    else  # part-way: the finished policies and the partial states of this seed
      rm -f "$state"/*
      cp -p "$ckpt"/*-seed$s.pt "$ckpt"/*-seed$s.partial "$state"/ 2>/dev/null || true
      echo "saved seed $s part-way: $(ls "$state" | tr '\n' ' ')"
    fi ;;
  *) echo "usage: benchmarks/c2_ledger.sh run|save" >&2; exit 2 ;;
esac
