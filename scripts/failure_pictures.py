#!/usr/bin/env python3
"""One picture of a typical case of each failure class, for docs/FAILURES.md.

    scripts/failure_pictures.py --icaps target/release/icaps --dataset data/synth275 \
        --pred out/track.jsonl --failures out/track_failures.json --out docs/failures

`--failures` is the JSON that `icaps eval --failures OUT.md` writes beside OUT.md. For every
class, the track with the most frames of that class is taken, and its middle frame of that
class is drawn by `icaps view` (ground truth green, predictions red). With Pillow installed the
picture keeps only the boxes panel, halved and reduced to 64 colours (about 40 kB instead of
1.4 MB); without it the full picture is kept.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path


def typical_frames(report):
    """{class: (scene, instance_id, frame, count)} from the failure report."""
    best = {}
    for seq in report["sequences"]:
        by_class = {}
        for f in seq["failed"]:
            by_class.setdefault(f["class"], []).append(f["frame"])
        for cls, frames in by_class.items():
            if cls == "no_prediction":
                continue
            if cls not in best or len(frames) > best[cls][3]:
                best[cls] = (seq["scene"], seq["instance_id"], frames[len(frames) // 2], len(frames))
    return best


def shrink(path):
    try:
        from PIL import Image
    except ImportError:
        return False
    im = Image.open(path).convert("RGB")
    w, h = im.size
    im = im.crop((w // 2, 0, w, h)).resize((w // 4, h // 2))
    im.quantize(colors=64).save(path, optimize=True)
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--icaps", default="target/release/icaps")
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--pred", required=True)
    ap.add_argument("--failures", required=True, help="the failure report's JSON")
    ap.add_argument("--out", required=True, help="folder of the pictures")
    args = ap.parse_args()
    report = json.loads(Path(args.failures).read_text())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for cls, (scene, instance, frame, count) in sorted(typical_frames(report).items()):
        png = out / f"{cls}.png"
        subprocess.run(
            [args.icaps, "view", "--dataset", args.dataset, "--scene", scene,
             "--frame", str(frame), "--pred", args.pred, "--out", str(png)],
            check=True, stdout=subprocess.DEVNULL)
        small = shrink(png)
        print(f"{cls}: {scene}/{instance} frame {frame} ({count} frames of the class) -> {png}"
              f"{'' if small else ' (full size: Pillow not installed)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
