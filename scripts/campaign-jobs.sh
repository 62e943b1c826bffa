#!/usr/bin/env bash
# The paper's campaign as independent runs (one trajectory and loop each), on WORKERS parallel
# single-threaded workers (on 2 cores, two single-threaded runs give ~1.7x the throughput of one
# run with two threads: measured 0.51 vs 0.44 s per virtual-rig step). A run whose log exists is
# skipped, so an interrupted campaign resumes (a log without its JSON summary, i.e. a run cut
# short or interrupted, is renamed *.incomplete-DATE and rerun). Usage:
#   scripts/campaign-jobs.sh [PLANT] [WORKERS] [OUT_DIR] [EXPERIMENTS...]
#   defaults: virtual 2 logs/virtual exp2 exp1 exp3 (all laps of the protocols)
# Environment: LOOPS (default "open closed"), CONTROLLER (e.g. ilc: the closed loop's
# --controller), CALIBRATION (--calibration FILE for the controller's model), BACKEND (pool, the
# default, or ray: one run per experiment and loop, whose trajectories go to a Ray cluster through
# `softbot run --backend ray`, ADDRESS its --address; WORKERS then bounds the runs at a time).
set -euo pipefail
cd "$(dirname "$0")/.."
case ${BACKEND:-pool} in pool|ray) ;; *) echo "BACKEND must be pool or ray, got ${BACKEND}" >&2; exit 2 ;; esac
plant=${1:-virtual}; workers=${2:-2}; out=${3:-logs/$plant}; shift $(( $# < 3 ? $# : 3 ))
exps=("$@"); [ ${#exps[@]} -eq 0 ] && exps=(exp2 exp1 exp3)
mkdir -p "$out"
jobs=()
for exp in "${exps[@]}"; do
  case $exp in
    exp1) trajs=(all) ;;
    exp2) trajs=(C30 C40 R20 R30) ;;
    exp3) trajs=(C80 R60) ;;
  esac
  [ "${BACKEND:-pool}" = ray ] && trajs=(all)  # the run sends its trajectories to the cluster
  for loop in ${LOOPS:-open closed}; do  # open-loop runs first: they are the faster ones
    for t in "${trajs[@]}"; do jobs+=("$exp $t $loop"); done
  done
done
run_one() {
  set -euo pipefail
  exp=$1; t=$2; loop=$3; plant=$4; out=$5
  stem="$exp-$loop"; tflag=(); extra=(--jobs 1)
  if [ "${BACKEND:-pool}" = ray ]; then extra=(--backend ray); [ -n "${ADDRESS:-}" ] && extra+=(--address "$ADDRESS"); fi
  [ "$t" != all ] && { stem="$exp-$t-$loop"; tflag=(--trajectory "$t"); }
  [ -n "${CONTROLLER:-}" ] && [ "$loop" = closed ] && extra+=(--controller "$CONTROLLER")
  [ -n "${CALIBRATION:-}" ] && extra+=(--calibration "$CALIBRATION")
  f="$out/$stem.mcap"
  if [ -f "$f" ]; then
    # a finished run has its JSON summary with "interrupted": false; any other log was cut short
    # (killed, or stopped by SIGTERM / Ctrl-C): keep it aside and rerun
    grep -q '"interrupted": false' "$out/$stem.json" 2>/dev/null && { echo "skip $f (done)"; return 0; }
    mv "$f" "$f.incomplete-$(date +%Y%m%d-%H%M%S)"
  fi
  start=$(date +%s)
  NUMBA_NUM_THREADS=1 MKL_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/softbot run "$exp" --"$loop"-loop \
    --plant "$plant" "${tflag[@]}" "${extra[@]}" --out "$f" --no-progress --json > "$out/$stem.json" 2> "$out/$stem.err" \
    && echo "$stem: $(( $(date +%s) - start )) s" >> "$out/times.txt" \
    || echo "$stem: FAILED after $(( $(date +%s) - start )) s" >> "$out/times.txt"
}
export -f run_one
printf '%s\n' "${jobs[@]}" | xargs -P "$workers" -L 1 bash -c 'run_one $0 $1 $2 '"$plant $out"
