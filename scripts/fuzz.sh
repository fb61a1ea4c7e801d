#!/usr/bin/env bash
# Coverage-guided fuzzing of every parser of untrusted bytes (fuzz/, src/fuzz.rs) with libFuzzer.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     (default: 60 s, every target)
#
# Each target starts from its corpus (fuzz/corpus/<target>/: the committed seeds and what earlier
# local runs kept; git keeps only the seeds), runs for the given time
# with libFuzzer's memory limits (an input that makes the process use more than 2 GB, or one
# allocation over 512 MB, is a crash), and merges what found new coverage back into that
# corpus. Crashing inputs land in fuzz/artifacts/<target>/. The run's executions,
# corpus size and crashes per target are written to fuzz/RESULTS.md (one row per target,
# replaced by its latest run). Needs cargo-fuzz (`cargo install cargo-fuzz`) and a nightly
# toolchain, or stable with RUSTC_BOOTSTRAP=1 and no sanitizer (what this script falls back to).
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET="${1:-60}"
shift || true
ALL=$(sed -n 's/^name = "\(.*\)"$/\1/p' fuzz/Cargo.toml | grep -v '^icaps-fuzz$')
TARGETS="${*:-$ALL}"

if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
    FUZZ=(cargo +nightly fuzz)
    BUILD_FLAGS=(-s address)
    TOOLCHAIN="nightly, AddressSanitizer"
else
    export RUSTC_BOOTSTRAP=1
    FUZZ=(cargo fuzz)
    BUILD_FLAGS=(-s none)
    TOOLCHAIN="stable (RUSTC_BOOTSTRAP), no sanitizer"
fi

RESULTS=fuzz/RESULTS.md
if [ ! -f "$RESULTS" ]; then
    cat > "$RESULTS" <<'HEAD'
# Fuzzing results

Written by `scripts/fuzz.sh SECONDS [TARGET...]`: one row per target, its latest run. Crashes
are the files libFuzzer left in `fuzz/artifacts/<target>/` during that run (0: none found).

| target | date | toolchain | seconds | executions | exec/s | corpus files | crashes |
|---|---|---|---|---|---|---|---|
HEAD
fi

for t in $TARGETS; do
    echo "== $t ($SECONDS_PER_TARGET s)"
    work="fuzz/target/work/$t"
    mkdir -p "$work" "fuzz/artifacts/$t"
    before=$(ls "fuzz/artifacts/$t" | wc -l)
    log="fuzz/target/$t.log"
    # -close_fd_mask=3: the readers' own messages (stderr) would drown libFuzzer's.
    "${FUZZ[@]}" run "${BUILD_FLAGS[@]}" --release "$t" "$work" "fuzz/corpus/$t" -- \
        -max_total_time="$SECONDS_PER_TARGET" -rss_limit_mb=2048 -malloc_limit_mb=512 \
        -timeout=10 -max_len=65536 -print_final_stats=1 -close_fd_mask=3 \
        > "$log" 2>&1 || true
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
    crashes=$(( $(ls "fuzz/artifacts/$t" | wc -l) - before ))
    # Keep what found new coverage (libFuzzer's merge adds only those inputs).
    "${FUZZ[@]}" run "${BUILD_FLAGS[@]}" --release "$t" "fuzz/corpus/$t" "$work" -- \
        -merge=1 -max_len=65536 -close_fd_mask=3 > "fuzz/target/$t.merge.log" 2>&1 || true
    corpus=$(ls "fuzz/corpus/$t" | wc -l)
    echo "   ${execs:-?} executions (${rate:-?}/s), corpus $corpus files, $crashes crashes"
    row="| $t | $(date -u +%Y-%m-%d) | $TOOLCHAIN | $SECONDS_PER_TARGET | ${execs:-?} | ${rate:-?} | $corpus | $crashes |"
    grep -v "^| $t |" "$RESULTS" > "$RESULTS.tmp" || true
    echo "$row" >> "$RESULTS.tmp"
    mv "$RESULTS.tmp" "$RESULTS"
    if [ "$crashes" -gt 0 ]; then
        echo "   crashing inputs in fuzz/artifacts/$t/ (reproduce: cargo fuzz run $t FILE)"
        tail -30 "$log"
    fi
done
