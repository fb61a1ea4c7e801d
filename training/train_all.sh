#!/usr/bin/env bash
# Train all six categories from scratch (or resume): `icaps datagen` writes each category's
# data set unless it is already there, then train_category.py trains, evaluates and exports
# into models/<category>. Restartable: every call passes --resume, so an interrupted run
# continues from training/runs/<category>/checkpoint_*.pt.
#
#   training/train_all.sh [extra train_category.py arguments, e.g. --steps-ae 30000]
#
# On a 2-core machine the fastest way through all six is JOBS=2: two categories side by side,
# one torch thread each (the default). JOBS=1 trains one at a time with --threads 2.
#
# Environment:
#   ICAPS         command that runs the icaps binary (default: target/release/icaps if built,
#                 else "cargo run --release --quiet --")
#   DATA_ROOT     where the data sets go (default: data/train)
#   MODELS        model root (default: models)
#   RUNS          checkpoint root, one folder per category (default: training/runs)
#   CATEGORIES    space-separated subset (default: all six)
#   JOBS          categories trained at the same time (default 2); each gets --threads
#                 (cores / JOBS) unless the arguments name --threads
#   DATAGEN_ARGS  extra arguments for icaps datagen (e.g. "--seed 2")
#   PYTHON        interpreter with the requirements (default: training/.venv/bin/python)
#
# With JOBS > 1 each category's output goes to $RUNS/<category>/train_all.log and one line per
# category says when it started and how it ended; the script fails if any category failed.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
if [ -z "${ICAPS:-}" ]; then
    if [ -x target/release/icaps ]; then ICAPS=target/release/icaps; else ICAPS="cargo run --release --quiet --"; fi
fi
DATA_ROOT="${DATA_ROOT:-data/train}"
MODELS="${MODELS:-models}"
RUNS="${RUNS:-training/runs}"
CATEGORIES="${CATEGORIES:-bottle bowl camera can laptop mug}"
JOBS="${JOBS:-2}"
PYTHON="${PYTHON:-training/.venv/bin/python}"
[ -x "$PYTHON" ] || PYTHON=python3
case "$JOBS" in '' | *[!0-9]* | 0) echo "JOBS must be a positive integer, not '$JOBS'" >&2; exit 2 ;; esac
THREADS=()
case " $* " in
    *" --threads "*) ;;
    *) THREADS=(--threads "$(( $(nproc) / JOBS > 0 ? $(nproc) / JOBS : 1 ))") ;;
esac

train_one() {
    local category="$1"
    shift
    local data="$DATA_ROOT/$category"
    echo "=== $category ($(date -u +%H:%M:%S))"
    if [ ! -f "$data/meta.json" ]; then
        # shellcheck disable=SC2086  # ICAPS and DATAGEN_ARGS are word lists on purpose
        $ICAPS datagen --category "$category" --out "$data" ${DATAGEN_ARGS:-}
    fi
    "$PYTHON" training/train_category.py --data "$data" --out "$MODELS/$category" \
        --run-dir "$RUNS/$category" --resume "${THREADS[@]}" "$@"
}

started=$(date +%s)
if [ "$JOBS" -eq 1 ]; then
    for category in $CATEGORIES; do train_one "$category" "$@"; done
else
    failed=0
    running=0
    for category in $CATEGORIES; do
        if [ "$running" -ge "$JOBS" ]; then
            wait -n || failed=1
            running=$((running - 1))
        fi
        mkdir -p "$RUNS/$category"
        log="$RUNS/$category/train_all.log"
        echo "=== $category started ($(date -u +%H:%M:%S)), log $log"
        ( s=$(date +%s)
          if train_one "$category" "$@" >> "$log" 2>&1; then
              echo "=== $category done in $(( $(date +%s) - s )) s ($(date -u +%H:%M:%S))"
          else
              echo "=== $category FAILED after $(( $(date +%s) - s )) s, see $log"; exit 1
          fi ) &
        running=$((running + 1))
    done
    while [ "$running" -gt 0 ]; do
        wait -n || failed=1
        running=$((running - 1))
    done
    [ "$failed" -eq 0 ] || { echo "=== some categories failed" >&2; exit 1; }
fi
echo "=== all done in $(( $(date +%s) - started )) s ($(date -u +%H:%M:%S))"
