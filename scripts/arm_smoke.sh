#!/usr/bin/env bash
# Tracking smoke test of the aarch64 build under qemu-aarch64 user emulation (run by .ci/run):
# a short synthetic can sequence is made by the native binary, tracked by the ARM binary, and
# scored natively; the ARM run must track it (IoU25 and 10°5cm bounds a broken build fails).
# The codebook is built natively first and shared through ICAPS_CACHE (the file format is
# byte-order fixed), so emulation only runs the tracker itself.
#   scripts/arm_smoke.sh NATIVE_ICAPS ARM_ICAPS
set -euo pipefail
NATIVE="$1"
ARM="$2"
QEMU=(qemu-aarch64 -L /usr/aarch64-linux-gnu)
FRAMES=10
WORK="$(mktemp -d "${TMPDIR:-/tmp}/icaps_arm.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
export ICAPS_CACHE="$WORK/cache"

# ELF e_machine (bytes 18-19, little endian) is 183 for aarch64.
python3 -c 'import sys; b = open(sys.argv[1], "rb").read(20); sys.exit(0 if b[:4] == b"\x7fELF" and int.from_bytes(b[18:20], "little") == 183 else 1)' "$ARM" \
    || { echo "FAIL: $ARM is not an aarch64 executable"; exit 1; }
"${QEMU[@]}" "$ARM" --version

"$NATIVE" synth --suite smoke --frames "$FRAMES" --out "$WORK/smoke" > /dev/null
"$NATIVE" codebook --category can > /dev/null
start=$(date +%s)
"${QEMU[@]}" "$ARM" track --dataset "$WORK/smoke" --categories can --threads 1 \
    --max-frames "$FRAMES" --out "$WORK/arm.jsonl"
echo "aarch64 tracking under emulation: $(( $(date +%s) - start )) s (emulated time, not a speed measurement)"
"$NATIVE" eval --dataset "$WORK/smoke" --pred "$WORK/arm.jsonl" --max-frames "$FRAMES" \
    --json "$WORK/arm.eval.json" > /dev/null
python3 - "$WORK/arm.eval.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
row = next(c for c in r["categories"] if c["category"] == "can")
s = row["summary"] if "summary" in row else row
iou, ok10 = s["pct_iou25_legacy"], s["pct_10deg_5cm"]
print(f"aarch64 can: IoU25 {iou:.1f} %, 10°5cm {ok10:.1f} %")
# The native tracker gives IoU25 100 % and 10°5cm > 80 % on this sequence.
sys.exit(0 if iou >= 80 and ok10 >= 40 else 1)
PY
echo "aarch64 smoke test passed"
