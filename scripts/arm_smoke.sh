#!/usr/bin/env bash
# Smoke test of the aarch64 build under qemu-aarch64 user emulation (run by .ci/run):
# 1. tract on ARM reproduces every golden pair of the shipped can models (`icaps models check`);
# 2. a short generated can sequence, tracked with a small configuration (tract under emulation
#    is ~100x slower than native, so 16 particles, 3 frames, one keyframe refinement), gives
#    the same poses on ARM as the native build within 2 cm and 5° (the same code and seed; only
#    the float kernels differ), so a miscompiled or mislinked ARM binary fails.
# The codebook is built natively and shared through ICAPS_CACHE (the file format is byte-order
# fixed), so emulation runs only the tracker itself.
#   scripts/arm_smoke.sh NATIVE_ICAPS ARM_ICAPS
set -euo pipefail
NATIVE="$1"
ARM="$2"
HERE="$(cd "$(dirname "$0")/.." && pwd)"
QEMU=(qemu-aarch64 -L /usr/aarch64-linux-gnu)
FRAMES=3
WORK="$(mktemp -d "${TMPDIR:-/tmp}/icaps_arm.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
export ICAPS_CACHE="$WORK/cache"

# ELF e_machine (bytes 18-19, little endian) is 183 for aarch64.
python3 -c 'import sys; b = open(sys.argv[1], "rb").read(20); sys.exit(0 if b[:4] == b"\x7fELF" and int.from_bytes(b[18:20], "little") == 183 else 1)' "$ARM" \
    || { echo "FAIL: $ARM is not an aarch64 executable"; exit 1; }
"${QEMU[@]}" "$ARM" --version

echo "== tract on aarch64: the can models' golden pairs"
"${QEMU[@]}" "$ARM" models check "$HERE/models/can"

echo "== tracking: native and aarch64 on the same sequence"
"$NATIVE" synth --suite smoke --frames "$FRAMES" --out "$WORK/smoke" > /dev/null
"$NATIVE" codebook --category can > /dev/null
sed -e 's/^particles = 100$/particles = 16/' -e 's/^hypotheses = 300$/hypotheses = 16/' \
    -e 's/^steps = 3$/steps = 1/' -e 's/^refine_every_frames = 10$/refine_every_frames = 2/' \
    "$HERE/firmware_config/tracker.toml" > "$WORK/small.toml"
grep -q '^particles = 16$' "$WORK/small.toml" && grep -q '^hypotheses = 16$' "$WORK/small.toml" \
    || { echo "FAIL: the small configuration was not made (tracker.toml changed?)"; exit 1; }
ARGS=(track --dataset "$WORK/smoke" --categories can --threads 1 --max-frames "$FRAMES"
      --config "$WORK/small.toml")
"$NATIVE" "${ARGS[@]}" --out "$WORK/native.jsonl" > /dev/null
start=$(date +%s)
"${QEMU[@]}" "$ARM" "${ARGS[@]}" --out "$WORK/arm.jsonl" > /dev/null
echo "aarch64 tracking under emulation: $(( $(date +%s) - start )) s (emulated, not a speed measurement)"
python3 - "$WORK/native.jsonl" "$WORK/arm.jsonl" "$FRAMES" <<'PY'
import json, math, sys
native, arm = ([json.loads(l) for l in open(p)] for p in sys.argv[1:3])
frames = int(sys.argv[3])
assert len(native) == frames, f"native gave {len(native)} poses for {frames} frames"
assert len(arm) == len(native), f"aarch64 gave {len(arm)} poses, native {len(native)}"
worst_t = worst_r = 0.0
for a, n in zip(arm, native):
    assert (a["sequence"], a["frame"]) == (n["sequence"], n["frame"])
    worst_t = max(worst_t, math.dist(a["translation_m"], n["translation_m"]) * 100)
    dot = abs(sum(x * y for x, y in zip(a["rotation_wxyz"], n["rotation_wxyz"])))
    worst_r = max(worst_r, math.degrees(2 * math.acos(min(1.0, dot))))
print(f"aarch64 vs native over {len(arm)} frames: translation within {worst_t:.3f} cm, rotation within {worst_r:.3f}°")
sys.exit(0 if worst_t < 2.0 and worst_r < 5.0 else 1)
PY
echo "aarch64 smoke test passed"
