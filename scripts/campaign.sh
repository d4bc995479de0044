#!/usr/bin/env bash
# The Point Maze reproduction runs (issue 24): starts or resumes each run detached at the lowest
# priority with one thread, then prints where each stands. Idempotent: a run that is already
# training, or finished (evaluated and checkpointed at 400,000 env steps), is left alone. Run it
# whenever work on the project resumes.
#   scripts/campaign.sh           start/resume every run and the reproduction watcher, then print
#                                 the status
#   scripts/campaign.sh status    only print the status
#   scripts/campaign.sh save      copy what the results need (config.yaml, metrics.jsonl, logs,
#                                 the reach, the PEG fitness map and the open-loop measure at
#                                 each milestone) to
#                                 docs/results/raw/issue24-campaign/ with coverage, goal maps and
#                                 the stop rule's table, and redraw
#                                 the results index and the reproduction figure, for committing
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
RUNS="${PEG_CAMPAIGN_DIR:-runs/repro}"
STEPS=400000
# The code every campaign run trains and is evaluated with, a worktree of one commit, so that
# later commits to main never enter a curve. The runs started on b2381fa; training and
# evaluation are the same at this commit (`git diff b2381fa c345a10 -- src/peg` changes reports,
# the run lock, the progress line, config writes and a --compile setting only).
CODE_COMMIT=c345a10
CODE="$(realpath -m "${RUNS}-code")"
# name | peg train arguments (besides --logdir and --steps)
CAMPAIGN=(
  "pointmaze-peg-s0|--env pointmaze --method peg --preset cpu --seed 0"
  "pointmaze-novelty-s0|--env pointmaze --method novelty --novelty.generations 1 --preset cpu --seed 0"
)

# Detached at the lowest priority. nice alone is not enough: setsid gives the process its own
# scheduler autogroup, and the kernel shares the CPU between autogroups by each group's own nice
# value (0 by default), so the new group is reniced from inside it too.
LOWEST=(setsid bash -c 'echo 19 >/proc/self/autogroup 2>/dev/null; exec nice -n 19 "$@"' lowest)

running() {  # the pid of the peg train holding logdir $1's run lock, if any
  .venv/bin/python -c 'import sys; from peg.run.rundir import lock_holder
print(lock_holder(sys.argv[1]) or "")' "$1"
}

finished() {  # whether run $1 was evaluated and checkpointed at its last step (peg.sweep's test)
  .venv/bin/python -c 'import sys; from pathlib import Path; from peg.sweep import is_finished
sys.exit(0 if is_finished(Path(sys.argv[1]), int(sys.argv[2])) else 1)' "$1" "$STEPS"
}

probe_once() {  # $1: the output file, written once (a kept checkpoint does not change); then
  # the benchmark and its arguments
  local out="$1"; shift
  [ -f "$out" ] && return 0
  if OMP_NUM_THREADS=1 nice -n 19 .venv/bin/python "$@" >"$out.part"; then
    mv "$out.part" "$out"
  else
    rm -f "$out.part"; echo "campaign.sh: $1 on ${2:-} failed" >&2
  fi
}

if [ "${1:-}" = "save" ]; then
  SAVE=docs/results/raw/issue24-campaign
  for entry in "${CAMPAIGN[@]}"; do
    name="${entry%%|*}"; dir="$RUNS/$name"
    [ -d "$dir" ] || continue
    mkdir -p "$SAVE/$name"
    cp "$dir/config.yaml" "$dir/metrics.jsonl" "$SAVE/$name/"
    cp "$RUNS/$name.log" "$SAVE/$name/train.log"
    for rings in "${RUNS}-milestones/$name"-*/rings.jsonl; do  # the reach at each milestone
      [ -f "$rings" ] || continue
      step="${rings%/rings.jsonl}"; cp "$rings" "$SAVE/$name/rings_${step##*-}.jsonl"
    done
    for kept in "${RUNS}-milestones/$name"-*/checkpoints; do
      [ -d "$kept" ] || continue
      kept="${kept%/checkpoints}"; step="${kept##*-}"
      # What PEG's fitness rewards there, and how its world model predicts the real episodes.
      probe_once "$SAVE/$name/fitness_$step.json" benchmarks/fitness_map.py "$kept" \
        --replay "$dir" --out "$SAVE/$name/fitness_$step.png"
      probe_once "$SAVE/$name/open_loop_reach_$step.jsonl" benchmarks/open_loop_reach.py "$kept"
    done
  done
  [ -f "$RUNS/reproduction_watch.log" ] && cp "$RUNS/reproduction_watch.log" "$SAVE/"
  # Coverage over time against random actions for as many steps as the longest run, and the
  # goal maps (paper Figure 9) at 1e5, 2e5 and 4e5 env steps; both read the replay files.
  runs=(); labels=()
  for entry in "${CAMPAIGN[@]}"; do
    name="${entry%%|*}"; [ -d "$RUNS/$name/replay" ] || continue
    runs+=("$RUNS/$name"); labels+=("${name#pointmaze-}=$RUNS/$name")
  done
  if [ ${#runs[@]} -gt 0 ]; then
    longest=$(.venv/bin/python -c 'import sys; from peg.report.goal_map import episode_ends
print(max((episode_ends(d) or [(0, None, 0)])[-1][2] for d in sys.argv[1:]))' "${runs[@]}")
    .venv/bin/python benchmarks/maze_coverage.py "$SAVE/coverage.png" "${labels[@]}" \
      --at 10000 25000 50000 100000 150000 200000 250000 300000 350000 400000 --random "$longest" \
      --json "$SAVE/coverage.json" >/dev/null
    .venv/bin/python benchmarks/stop_rule.py "$SAVE" >"$SAVE/stop_rule.md"
    .venv/bin/python benchmarks/campaign_table.py "$SAVE" --page docs/results/pointmaze.md
    .venv/bin/peg report "${runs[@]}" --goal-maps 100000 200000 400000 --out "$SAVE" >/dev/null
  fi
  .venv/bin/peg report --index docs/results --readme README.md >/dev/null  # the index reads raw/
  .venv/bin/peg report --reproduction docs/results/reproduction.csv --out docs/results/pointmaze \
    >/dev/null  # ours against the paper's points
  echo "saved to $SAVE (results index regenerated)"
  exit 0
fi

if [ "${1:-}" != "status" ]; then
  bash scripts/bootstrap.sh ""
  mkdir -p "$RUNS"
  if [ ! -d "$CODE" ]; then
    git worktree prune  # a worktree deleted by hand is still registered
    git worktree add --detach "$CODE" "$CODE_COMMIT" >/dev/null
  fi
  # CODE_COMMIT moves only by an edit of this file that keeps training and evaluation as they
  # were (see above); the worktree follows it when it is clean and nothing runs from it (a
  # running process would import the new code into the old).
  if [ "$(git -C "$CODE" rev-parse HEAD)" != "$(git rev-parse "$CODE_COMMIT^{commit}")" ]; then
    busy=""
    for entry in "${CAMPAIGN[@]}"; do [ -n "$(running "$RUNS/${entry%%|*}")" ] && busy=1; done
    pgrep -f "benchmarks/reproduction_watch.py" >/dev/null && busy=1
    if [ -n "$busy" ] || [ -n "$(git -C "$CODE" status --porcelain --untracked-files=no)" ]; then
      echo "campaign.sh: $CODE must move to $CODE_COMMIT, but campaign processes run from it" \
        "or it has local changes; stop them (kill -TERM) and rerun" >&2
      exit 1
    fi
    git -C "$CODE" checkout -q --detach "$CODE_COMMIT"
  fi
  for entry in "${CAMPAIGN[@]}"; do
    name="${entry%%|*}"; args="${entry#*|}"; dir="$RUNS/$name"
    if [ -n "$(running "$dir")" ] || finished "$dir"; then continue; fi
    # shellcheck disable=SC2086  # args is a list of flags
    PYTHONPATH="$CODE/src" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "${LOWEST[@]}" \
      .venv/bin/python -m peg.cli train $args --steps "$STEPS" --logdir "$dir" \
      >>"$RUNS/$name.log" 2>&1 </dev/null &
    echo "started $name (pid $!)"
  done
  sleep 2
  # One evaluation (5 episodes per goal) per 5e4 env steps of each run into reproduction.csv.
  if ! pgrep -f "benchmarks/reproduction_watch.py" >/dev/null; then
    dirs=(); for entry in "${CAMPAIGN[@]}"; do dirs+=("$RUNS/${entry%%|*}"); done
    PYTHONPATH="$CODE/src" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "${LOWEST[@]}" \
      .venv/bin/python "$CODE/benchmarks/reproduction_watch.py" "${dirs[@]}" \
      --keep "${RUNS}-milestones" \
      >>"$RUNS/reproduction_watch.log" 2>&1 </dev/null &
    echo "started the reproduction watcher (pid $!)"
  fi
fi

for entry in "${CAMPAIGN[@]}"; do
  name="${entry%%|*}"; dir="$RUNS/$name"; pid="$(running "$dir")"; ended=""
  [ -z "$pid" ] && finished "$dir" && ended=1
  .venv/bin/python - "$dir" "$name" "${pid:-}" "$ended" <<'EOF'
import json, sys
from pathlib import Path
logdir, name, pid, ended = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
steps, success, clock = 0, None, []
metrics = logdir / "metrics.jsonl"
if metrics.exists():
    for line in metrics.read_text().splitlines():
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            continue
        steps = max(steps, int(event.get("step", 0)))
        if "eval/success_mean" in event:
            success = (event["step"], event["eval/success_mean"])
        if "time/elapsed" in event:  # training wall time, summed over resumes
            clock.append((event["time/elapsed"], int(event["step"])))
state = f"running (pid {pid})" if pid else ("finished" if ended else "stopped")
last = "no evaluation yet" if success is None else f"success {success[1]:.2f} at {success[0]}"
pace = ""
recent = [c for c in clock if clock and c[0] >= clock[-1][0] - 3600]  # the last training hour
if len(recent) > 1 and recent[-1][0] > recent[0][0]:
    rate = (recent[-1][1] - recent[0][1]) / (recent[-1][0] - recent[0][0])
    milestone = (steps // 50_000 + 1) * 50_000
    if rate > 0 and steps < 400_000:
        hours = {m: (m - steps) / rate / 3600 for m in sorted({min(milestone, 400_000), 400_000})}
        eta = ", ".join(f"{m:,} in {h:.1f} h" for m, h in hours.items())
        pace = f"; {rate:.1f} env steps/s over the last training hour: {eta} of training"
print(f"{name}: {state}, {steps} env steps logged, {last}{pace}")
EOF
done
