#!/usr/bin/env python3
"""synth275 beside the suites the configuration was never tuned on (a Markdown table).

    python3 scripts/results_suites.py out/results

Reads `track_k10.eval.json` (synth275), `unseen_k10.eval.json` (synth275's recipe with another
seed: new camera paths, placements, noise and distractors) and `meshes_k10.eval.json` (synth275's
scenes with the objects of `scripts/make_meshes.py --variety` as targets), all written by
`scripts/results.sh`. A figure is within tolerance when it is within 5 points (percentages), 1°
(rotation) or 0.5 cm (translation) of synth275's.
"""
import json
import sys
from pathlib import Path

FIGURES = [
    # key, label, scale, tolerance
    ("pct_5deg_5cm", "5°5cm (%)", 1.0, 5.0),
    ("pct_iou25_legacy", "IoU25 (%)", 1.0, 5.0),
    ("rot_err_deg", "R_err (°)", 1.0, 1.0),
    ("trans_err_m", "T_err (cm)", 100.0, 0.5),
]


def main() -> int:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/results")
    suites = [("synth275", "track_k10"), ("unseen seed", "unseen_k10"),
              ("your meshes (`make_meshes.py --variety`)", "meshes_k10")]
    reports = {}
    for label, name in suites:
        path = out / f"{name}.eval.json"
        if path.exists():
            reports[label] = json.loads(path.read_text())["overall"]
    if "synth275" not in reports:
        print("(synth275 not measured)")
        return 0
    base = reports["synth275"]
    print("| suite | " + " | ".join(f[1] for f in FIGURES) + " | CD (×10⁻³ m²) | within tolerance |")
    print("|---|" + "---:|" * (len(FIGURES) + 1) + "---|")
    for label, _ in suites:
        if label not in reports:
            continue
        r = reports[label]
        cells, ok = [], True
        for key, _, scale, tol in FIGURES:
            v, b = r[key] * scale, base[key] * scale
            cells.append(f"{v:.2f}" if label == "synth275" else f"{v:.2f} ({v - b:+.2f})")
            ok &= abs(v - b) <= tol
        cd = r.get("chamfer_m2")
        cells.append(f"{cd * 1e3:.3f}" if cd is not None else "–")
        verdict = "" if label == "synth275" else ("yes" if ok else "**no**")
        print(f"| {label} | " + " | ".join(cells) + f" | {verdict} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
