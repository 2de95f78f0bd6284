#!/usr/bin/env bash
# The JaxUED parity bench: JaxUED's maze examples and evo-ued's equivalents, same seeds, same budget,
# one core each, side by side; then the table and figure (compare.py).
#
#   bench/parity/run.sh JAXUED_CHECKOUT OUT_DIR [SEEDS] [UPDATES]
#
# SEEDS default "0 1"; UPDATES (gradient updates per run) default 400. The two sides run as two queues
# at once, JaxUED's pinned to core 0 and evo-ued's to core 1, each with one thread, so every run has a
# core of its own and the s/update ratio compares like with like. JaxUED's ACCEL counts every branch
# (new, replay, mutate) as an update; only replay takes a gradient step, so it runs UPDATES*5/2 of its
# steps (~0.44 gradient steps each once the buffer is half full) and compare.py bins by gradient steps.
# On a 2-core machine 2 seeds x 400 updates take about 2 h. Set SIDES=jaxued or SIDES=evo to run one side.
set -euo pipefail
jaxued=${1:?usage: run.sh JAXUED_CHECKOUT OUT_DIR [SEEDS] [UPDATES]}
out=${2:?usage: run.sh JAXUED_CHECKOUT OUT_DIR [SEEDS] [UPDATES]}
seeds=${3:-0 1}
updates=${4:-400}
sides=${SIDES:-jaxued evo}
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
jpy=${JAXUED_PYTHON:-$jaxued/.venv-parity/bin/python}
epy=${EVO_PYTHON:-$repo/.venv/bin/python}
mkdir -p "$out"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
evals=(SixteenRooms Labyrinth StandardMaze)

jaxued_queue() {
  [ -x "$jpy" ] || { echo "run.sh: no JaxUED python at $jpy; run bench/parity/setup_jaxued.sh $jaxued first" >&2; exit 2; }
  local common="--checkpoint_save_interval 0 --eval_freq 100 --eval_num_attempts 100 --eval_levels ${evals[*]}"
  for s in $seeds; do
    (cd "$out" && taskset -c 0 "$jpy" "$here/jaxued_driver.py" --jaxued "$jaxued" --script maze_plr \
       --out "$out/jaxued-accel-s$s.jsonl" -- --use_accel --seed "$s" --num_updates $(( (updates * 5 / 2 + 99) / 100 * 100 )) \
       --run_name "accel-s$s" $common) > "$out/jaxued-accel-s$s.log" 2>&1
    (cd "$out" && taskset -c 0 "$jpy" "$here/jaxued_driver.py" --jaxued "$jaxued" --script maze_dr \
       --out "$out/jaxued-dr-s$s.jsonl" -- --seed "$s" --num_updates "$updates" --run_name "dr-s$s" $common) \
       > "$out/jaxued-dr-s$s.log" 2>&1
  done
}

evo_queue() {
  [ -x "$epy" ] || { echo "run.sh: no evo-ued python at $epy (README's set-up command makes .venv)" >&2; exit 2; }
  for s in $seeds; do
    for preset in jaxued-accel jaxued-dr; do
      taskset -c 1 "$epy" "$here/evo_run.py" --preset "$preset" --seed "$s" --updates "$updates" \
        --out "$out/evo-${preset#jaxued-}-s$s.csv" > "$out/evo-${preset#jaxued-}-s$s.log" 2>&1
    done
  done
}

pids=()
for side in $sides; do
  case $side in
    jaxued) jaxued_queue & pids+=($!) ;;
    evo) evo_queue & pids+=($!) ;;
    *) echo "run.sh: unknown side '$side'; allowed: jaxued, evo" >&2; exit 2 ;;
  esac
done
for p in "${pids[@]}"; do wait "$p"; done
"$epy" "$here/compare.py" "$out"
