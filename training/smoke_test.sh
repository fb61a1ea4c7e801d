#!/usr/bin/env bash
# Smoke test of the training pipeline: fake data -> a few steps of each net -> export ->
# onnxruntime checks -> manifest (hashes and golden pairs verified). Resuming is covered by
# tests/test_loop.py. One thread, small sizes: about 45 s of CPU time. Exits non-zero on any failure.
#   PYTHON=/path/to/venv/bin/python ICAPS_BIN=target/debug/icaps training/smoke_test.sh
# With ICAPS_BIN (the icaps binary; .ci/run sets it) the export is also loaded in tract and its
# golden pairs compared there (`icaps models check`), as the tracker would load it.
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
PYTHON="${PYTHON:-$HERE/.venv/bin/python}"
[ -x "$PYTHON" ] || PYTHON=python3
WORK="$(mktemp -d "${TMPDIR:-/tmp}/icaps_smoke.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
export OMP_NUM_THREADS=1 PYTHONWARNINGS=ignore
cd "$HERE"

echo "== fake dataset"
"$PYTHON" -m icaps_train.fake_data --out "$WORK/data" --category mug --train-shapes 6 \
    --val-shapes 2 --crops 96 --val-crops 16 --sdf-points 2048 --clouds-per-shape 2

SMALL=(--data "$WORK/data" --out "$WORK/models/mug" --run-dir "$WORK/run" --threads 1
       --ae-batch 16 --sdf-shapes 4 --sdf-points 256 --latent-batch 8
       --recon-steps 5 --recon-points 256 --eval-resolution 16 --eval-shapes 2 --eval-clouds 2
       --codebook-max 64 --calib-batches 2 --timing-runs 3 --log-every 5 --checkpoint-every 5)

echo "== train, export, check, manifest"
"$PYTHON" train_category.py "${SMALL[@]}" --steps-ae 10 --steps-sdf 10 --steps-latent 10

echo "== verify the manifest and the golden pairs"
"$PYTHON" - "$WORK/models/mug" <<'PY'
import sys, tomllib
from pathlib import Path
import numpy as np
from icaps_train import export, manifest
out = Path(sys.argv[1])
problems = manifest.verify_manifest(out / "manifest.toml")
doc = tomllib.loads((out / "manifest.toml").read_text())
for name, g in doc["golden"].items():
    if "tolerance" not in g:
        continue
    x = np.load(out / g["input_file"])
    y = np.load(out / g["output_file"])
    got = export.ort_run(out / g["net"], x)
    if got.shape != y.shape or np.max(np.abs(got - y)) > g["tolerance"]:
        problems.append(f"golden {name}: onnxruntime output differs from the recorded output")
for p in problems:
    print("FAIL:", p)
sys.exit(1 if problems else 0)
PY

if [ -n "${ICAPS_BIN:-}" ]; then
    echo "== load the export in tract and compare the golden pairs"
    "$ICAPS_BIN" models check "$WORK/models/mug"
else
    echo "== tract check skipped: set ICAPS_BIN to the icaps binary (.ci/run does)"
fi

echo "smoke test passed"
