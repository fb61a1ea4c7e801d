#!/usr/bin/env python3
"""The tracker's targets on synth275 against what `scripts/results.sh` measured (a Markdown table).

    python3 scripts/results_targets.py out/results

Reads the `icaps eval` JSON reports and `icaps track` logs that results.sh leaves in the folder.
"""
import json
import re
import sys
from pathlib import Path


def main() -> int:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/results")
    k10 = json.loads((out / "track_k10.eval.json").read_text())["overall"]
    k1 = json.loads((out / "track_k1.eval.json").read_text())["overall"]
    log = (out / "track_k10.log").read_text()
    p99 = re.search(r"p99 ([0-9.]+) ms", log)
    init = re.search(r"initialisation median ([0-9.]+) ms", log)
    rows = [
        # name, measured, target, higher is better, unit
        ("5°5cm (%)", k10["pct_5deg_5cm"], 40.0, True, ""),
        ("IoU25 (%)", k10["pct_iou25_legacy"], 99.0, True, ""),
        ("mean rotation error (°)", k10["rot_err_deg"], 8.0, False, ""),
        ("mean translation error (cm)", k10["trans_err_m"] * 100, 2.0, False, ""),
        ("Chamfer distance (×10⁻³ m²)", (k10["chamfer_m2"] or float("nan")) * 1e3, 0.3, False, ""),
        ("FPS, refinement every 10 frames", 1000 / k10["time_ms"], 30.0, True, ""),
        ("FPS, refinement every frame (first 60 frames)", 1000 / k1["time_ms"], 15.0, True, ""),
        ("first-frame initialisation, median (ms)",
         float(init.group(1)) if init else float("nan"), 1000.0, False, ""),
    ]
    print("| target (synth275, default configuration) | required | measured | |")
    print("|---|---:|---:|---|")
    for name, value, target, higher, _ in rows:
        ok = value >= target if higher else value <= target
        if value != value:  # NaN: not measured
            verdict = "not measured"
        elif ok:
            verdict = "met"
        else:
            gap = (target - value) if higher else (value - target)
            verdict = f"**missed** by {gap:.2f} ({gap / target * 100:.0f} % of the target)"
        sign = "≥" if higher else "≤"
        print(f"| {name} | {sign} {target:g} | {value:.2f} | {verdict} |")
    if p99:
        print(f"| p99 frame latency, refinement every 10 frames (ms) | reported | {float(p99.group(1)):.1f} | |")
    print("\nFPS here is 1000 / the mean per-frame tracker time over all frames (initialisation and "
          "keyframe refinements included). Peak memory: the particle-curve section below.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
