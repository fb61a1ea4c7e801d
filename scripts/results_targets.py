#!/usr/bin/env python3
"""The tracker's targets on synth275 against what `scripts/results.sh` measured (a Markdown table).

    python3 scripts/results_targets.py out/results

Reads the `icaps eval` JSON reports and `icaps track` logs that results.sh leaves in the folder.
"""
import json
import re
import sys
from pathlib import Path


def categories(report):
    return {c["category"]: c["summary"] for c in report["categories"]}


def verdict(value, target, higher):
    if value != value:  # NaN: not measured
        return "not measured"
    if (value >= target) if higher else (value <= target):
        return "met"
    gap = (target - value) if higher else (value - target)
    # A miss that rounds to 0.00 is still a miss: say by how much.
    return f"**missed** by {gap:.2f}" if gap >= 0.005 else f"**missed** by {gap:.2g}"


def main() -> int:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/results")
    k10_report = json.loads((out / "track_k10.eval.json").read_text())
    k10 = k10_report["overall"]
    k1 = json.loads((out / "track_k1.eval.json").read_text())["overall"]
    log = (out / "track_k10.log").read_text()
    p99 = re.search(r"p99 ([0-9.]+) ms", log)
    init = re.search(r"initialisation median ([0-9.]+) ms", log)
    per_cat = categories(k10_report)
    worst = min(per_cat.items(), key=lambda kv: kv[1]["pct_iou25_legacy"])
    rows = [
        # name, measured, target, higher is better
        ("5°5cm (%)", k10["pct_5deg_5cm"], 55.0, True),
        ("IoU25 (%)", k10["pct_iou25_legacy"], 97.0, True),
        (f"IoU25 of the weakest category, {worst[0]} (%)", worst[1]["pct_iou25_legacy"], 85.0, True),
        ("mean rotation error (°)", k10["rot_err_deg"], 8.0, False),
        ("mean translation error (cm)", k10["trans_err_m"] * 100, 2.0, False),
        ("Chamfer distance (×10⁻³ m²)", (k10["chamfer_m2"] or float("nan")) * 1e3, 0.15, False),
        ("FPS, refinement every 10 frames", 1000 / k10["time_ms"], 30.0, True),
        ("FPS, refinement every frame (first 60 frames)", 1000 / k1["time_ms"], 15.0, True),
        ("first-frame initialisation, median (ms)",
         float(init.group(1)) if init else float("nan"), 1000.0, False),
    ]
    print("| target (synth275, default configuration) | required | measured | |")
    print("|---|---:|---:|---|")
    for name, value, target, higher in rows:
        sign = "≥" if higher else "≤"
        print(f"| {name} | {sign} {target:g} | {value:.2f} | {verdict(value, target, higher)} |")
    if p99:
        print(f"| p99 frame latency, refinement every 10 frames (ms) | reported | {float(p99.group(1)):.1f} | |")
    print("\nFPS here is 1000 / the mean per-frame tracker time over all frames (initialisation and "
          "keyframe refinements included). Peak memory: the particle-curve section below.")

    # Tracking against starting afresh from the detection on every frame, on the frames both
    # runs scored (the single-frame run covers the first 20 frames of each sequence).
    single_path = out / "single_frame.eval.json"
    first20_path = out / "track_k10.first20.eval.json"
    if single_path.exists() and first20_path.exists():
        single = categories(json.loads(single_path.read_text()))
        first20 = categories(json.loads(first20_path.read_text()))
        print("\nTracking (refinement every 10 frames) against the single-frame mode, first 20 "
              "frames of every sequence:\n")
        print("| category | IoU25 tracking | IoU25 single-frame | T_err tracking (cm) | "
              "T_err single-frame (cm) | tracking at least as good |")
        print("|---|---:|---:|---:|---:|---|")
        for c in sorted(single):
            t, s = first20[c], single[c]
            ok = (t["pct_iou25_legacy"] >= s["pct_iou25_legacy"]
                  and t["trans_err_m"] <= s["trans_err_m"])
            print(f"| {c} | {t['pct_iou25_legacy']:.2f} | {s['pct_iou25_legacy']:.2f} | "
                  f"{t['trans_err_m'] * 100:.2f} | {s['trans_err_m'] * 100:.2f} | "
                  f"{'yes' if ok else '**no**'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
