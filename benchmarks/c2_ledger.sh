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
#   benchmarks/c2_ledger.sh status                          # landed seeds, and how far the others are
#
# `run` trains the first planned seed not yet landed, `run SEED` another (a second core or a device
# trains more at once: each seed has its own checkpoint folder). After a killed segment it goes on from
# the partial states (checkpoints.Partial); each segment's log is kept (runs/c2-96000-sS.log.1, .2,
# ...) and `save` joins them beside the landed seed. `save` lands every finished seed and keeps the
# state of every unfinished one.
# (Notes go below the case, never above it: a running bash reads this file at its old offset.)
set -euo pipefail
PIN=ab1afef  # the commit that adds the plan; fingerprint 60e1a8ff47c3c273 (results/plan.json: certified)
root=$(cd "$(dirname "$0")/.." && pwd)
out=$root/results/c2-96000; state=$out/state; wt=${C2_WORKTREE:-/tmp/c2-$PIN}
planned=$(seq 20 44)
case "${1:-}" in
  run)
    s=${2:-}
    if [ -z "$s" ]; then for p in $planned; do [ -e "$out/s$p.json" ] || { s=$p; break; }; done; fi
    [ -z "$s" ] && { echo "all 25 seeds are in $out/" >&2; exit 0; }
    echo " $planned " | tr '\n' ' ' | grep -q " $s " || { echo "error: seed $s is not one of the plan's 20-44" >&2; exit 2; }
    [ -e "$out/s$s.json" ] && { echo "error: seed $s is already landed ($out/s$s.json)" >&2; exit 2; }
    [ -d "$wt" ] || git -C "$root" worktree add -q "$wt" "$PIN"
    ckpt=$root/runs/c2-96000-checkpoints-s$s; mkdir -p "$ckpt"
    if [ -d "$state" ]; then cp -p "$state"/*-seed$s.* "$ckpt"/ 2>/dev/null || true; fi
    log=$root/runs/c2-96000-s$s.log; n=1
    while [ -e "$log.$n" ]; do n=$((n + 1)); done
    if [ -e "$log" ]; then mv "$log" "$log.$n"; fi
    (cd "$wt" && "$root/.venv/bin/python" train_toy.py --policies H=10 H=20 H=30 'MoH{10,20,30}' \
       --train-steps 96000 --seeds "$s" --eval-seed 400000 --episodes-per-task 200 --jobs 1 \
       --ckpt-dir "$ckpt" --out "$root/runs/c2-96000-s$s") > "$log" 2>&1 ;;
  save)
    mkdir -p "$state"
    for s in $planned; do
      [ -e "$out/s$s.json" ] && continue
      if [ -e "$root/runs/c2-96000-s$s/results.json" ]; then  # the seed is done: land it, drop its state
        cp "$root/runs/c2-96000-s$s/results.json" "$out/s$s.json"
        cat $(ls "$root"/runs/c2-96000-s$s.log.* 2>/dev/null | sort -t. -k3 -n) "$root/runs/c2-96000-s$s.log" > "$out/s$s.log"
        rm -f "$state"/*-seed$s.*
        echo "landed seed $s: $out/s$s.json"
      else  # part-way: from its own checkpoint folder (or the shared one of seed 20's first segment)
        src=$root/runs/c2-96000-checkpoints-s$s; [ -d "$src" ] || src=$root/runs/c2-96000-checkpoints
        ls "$src"/*-seed$s.* > /dev/null 2>&1 || continue
        rm -f "$state"/*-seed$s.*
        cp -p "$src"/*-seed$s.* "$state"/
        echo "saved seed $s part-way: $(cd "$state" && ls *-seed$s.* | tr '\n' ' ')"
      fi
    done ;;
  status)  # what is landed, and how far each unlanded seed is (its own folder, else the committed state)
    for s in $planned; do
      if [ -e "$out/s$s.json" ]; then echo "seed $s: landed"; continue; fi
      src=$root/runs/c2-96000-checkpoints-s$s; ls "$src"/*-seed$s.* > /dev/null 2>&1 || src=$state
      ls "$src"/*-seed$s.* > /dev/null 2>&1 || continue
      "$root/.venv/bin/python" - "$src" "$s" <<'PY'
import pathlib, sys, torch
folder, seed = pathlib.Path(sys.argv[1]), sys.argv[2]
parts = [f"{f.name.split('-seed')[0]} " + (f"at step {torch.load(f, weights_only=True)['step']:,}"
         if f.suffix == ".partial" else "finished") for f in sorted(folder.glob(f"*-seed{seed}.*"))]
print(f"seed {seed}: " + ", ".join(parts) + f" ({folder})")
PY
    done ;;
  *) echo "usage: benchmarks/c2_ledger.sh run [SEED] | save | status" >&2; exit 2 ;;
esac
# (Notes go here, below the case.)
