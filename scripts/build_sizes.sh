#!/usr/bin/env bash
# The robot build beside the full one: stripped binary sizes and the lines of Rust each
# compiles (run by .ci/run).
#   scripts/build_sizes.sh FULL_ICAPS ROBOT_ICAPS [ARM_ROBOT_ICAPS]
# The robot build is `--no-default-features`: it leaves out the `world` feature's files, listed
# here as the files behind `#[cfg(feature = "world")]` module declarations.
set -euo pipefail
cd "$(dirname "$0")/.."
FULL="$1"
ROBOT="$2"
ARM="${3:-}"
WORLD_ONLY=(src/world src/eval src/datagen src/app/bench.rs src/app/datagen.rs src/app/demo.rs
            src/app/eval.rs src/app/gates.rs src/app/soak.rs src/app/synth.rs src/source/synthetic.rs
            src/source/test_data.rs)
for f in "${WORLD_ONLY[@]}"; do
    [ -e "$f" ] || { echo "FAIL: $f (a world-only file) is missing: update this list"; exit 1; }
done
lines() { find "$@" -name '*.rs' -print0 | xargs -0 cat | wc -l; }
all=$(lines src)
world=$(lines "${WORLD_ONLY[@]}")
stripped() {  # binary [strip tool]
    local tmp
    tmp="$(mktemp)"
    "${2:-strip}" -o "$tmp" "$1"
    stat -c %s "$tmp"
    rm -f "$tmp"
}
mib() { awk -v b="$1" 'BEGIN { printf "%.1f MiB", b / 1048576 }'; }
echo "| build | lines of Rust in src/ | stripped binary |"
echo "|---|---:|---:|"
echo "| full (default features) | $all | $(mib "$(stripped "$FULL")") |"
echo "| robot (--no-default-features) | $((all - world)) | $(mib "$(stripped "$ROBOT")") |"
if [ -n "$ARM" ]; then
    echo "| robot, aarch64 release | $((all - world)) | $(mib "$(stripped "$ARM" aarch64-linux-gnu-strip)") |"
fi
