#!/usr/bin/env python3
"""Write a Rerun recording (.rrd) of one tracked scene: depth, points, boxes and shapes.

    icaps track --dataset data/synth275 --categories mug --out out/pred.jsonl --shapes
    training/.venv/bin/pip install -r scripts/requirements.txt  # once: rerun-sdk, Pillow
    training/.venv/bin/python scripts/to_rerun.py --dataset data/synth275 --scene scene_1 \\
        --pred out/pred.jsonl --out out/scene_1.rrd [--max-frames N] [--stride 4]
    rerun out/scene_1.rrd                                       # the viewer (pip's `rerun`)

Per frame (timeline `frame`): the depth image under the camera's pinhole, the depth
back-projected to points (every `--stride`-th pixel), and for every predicted object its pose
(a transform), its 3D box (the predicted extents) and, when the prediction file names one
(`icaps track --shapes`), its reconstructed shape as a mesh. Everything is in the camera frame
(OpenCV: x right, y down, z forward), metres. Reads only the prediction file, the depth PNGs
and the dataset's intrinsics: no ground truth.

Why a script and not a Rust feature: the `rerun` crate (0.36, `sdk` only) pulls about 420 more
crates into the build (gRPC, TLS with a C library), which the tracker's embedded targets and
CI budget do not carry; the recording is an offline picture, so it is made from the tracker's
outputs.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices [N, 3] and triangles [M, 3] of a PLY as `icaps` writes it (binary little endian,
    float x y z, `list uchar uint` faces of three)."""
    data = path.read_bytes()
    end = data.find(b"end_header\n")
    if end < 0:
        raise ValueError(f"{path}: no PLY header")
    header = data[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(f"{path}: only binary little-endian PLY (as icaps writes) is read here")
    counts = {}
    for line in header:
        parts = line.split()
        if len(parts) == 3 and parts[0] == "element":
            counts[parts[1]] = int(parts[2])
    n, m = counts.get("vertex", 0), counts.get("face", 0)
    body = memoryview(data)[end + len(b"end_header\n"):]
    need = n * 12 + m * 13
    if len(body) < need:
        raise ValueError(f"{path}: truncated ({len(body)} bytes of body, {need} expected)")
    # Copies: the body starts wherever the header ends, and Rerun needs aligned arrays.
    vertices = np.frombuffer(body[: n * 12], dtype="<f4").reshape(n, 3).astype(np.float32)
    faces = np.frombuffer(body[n * 12: need], dtype=np.dtype([("k", "u1"), ("i", "<u4", 3)]))
    if m and not np.all(faces["k"] == 3):
        raise ValueError(f"{path}: faces that are not triangles")
    return vertices, faces["i"].astype(np.uint32)


def read_depth_mm(path: Path) -> np.ndarray:
    """A 16-bit depth PNG in millimetres (0 = no data)."""
    from PIL import Image

    with Image.open(path) as im:
        depth = np.asarray(im, dtype=np.uint16)
    if depth.ndim != 2:
        raise ValueError(f"{path}: not a single-channel depth image")
    return depth


def backproject(depth_mm: np.ndarray, k: dict, stride: int) -> np.ndarray:
    """Points [N, 3] in metres of every `stride`-th pixel with depth."""
    d = depth_mm[::stride, ::stride].astype(np.float32) * 1e-3
    v, u = np.mgrid[0: depth_mm.shape[0]: stride, 0: depth_mm.shape[1]: stride]
    ok = d > 0
    z = d[ok]
    x = (u[ok] - k["cx"]) / k["fx"] * z
    y = (v[ok] - k["cy"]) / k["fy"] * z
    return np.stack([x, y, z], axis=1)


def load_predictions(path: Path, scene: str) -> dict[int, list[dict]]:
    """The scene's predictions by frame."""
    by_frame: dict[int, list[dict]] = {}
    with path.open() as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                p = json.loads(line)
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}:{n}: {e}") from e
            if p.get("sequence") == scene:
                by_frame.setdefault(int(p["frame"]), []).append(p)
    return by_frame


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--pred", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-frames", type=int)
    ap.add_argument("--stride", type=int, default=4, help="pixel stride of the point cloud")
    args = ap.parse_args()
    try:
        import rerun as rr
    except ImportError:
        print("error: the rerun-sdk package is not installed (pip install rerun-sdk==0.41.0)",
              file=sys.stderr)
        return 2
    try:
        info = json.loads((args.dataset / "dataset.json").read_text())
        k = info["intrinsics"]
        by_frame = load_predictions(args.pred, args.scene)
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if not by_frame:
        print(f"error: {args.pred} has no predictions for scene `{args.scene}`", file=sys.stderr)
        return 1
    # Shapes: each sequence's final shape, named in its last prediction.
    shapes = {}
    for preds in by_frame.values():
        for p in preds:
            if p.get("shape_ply"):
                shapes[p["track_id"]] = read_ply(args.pred.parent / p["shape_ply"])

    rr.init("icaps", spawn=False)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rr.save(str(args.out))
    rr.log("camera", rr.ViewCoordinates.RDF, static=True)
    rr.log("camera/image", rr.Pinhole(focal_length=[k["fx"], k["fy"]],
                                      principal_point=[k["cx"], k["cy"]],
                                      width=k["width"], height=k["height"]), static=True)
    for track, (vertices, triangles) in shapes.items():
        rr.log(f"camera/objects/{track}/shape",
               rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles), static=True)
    frames = sorted(by_frame)
    if args.max_frames is not None:
        frames = frames[: args.max_frames]
    for frame in frames:
        path = args.dataset / args.scene / f"{frame:04d}_depth.png"
        try:
            depth = read_depth_mm(path)
        except (OSError, ValueError) as e:
            print(f"error: {path}: {e}", file=sys.stderr)
            return 1
        rr.set_time("frame", sequence=frame)
        rr.log("camera/image/depth", rr.DepthImage(depth, meter=1000.0))
        rr.log("camera/points", rr.Points3D(backproject(depth, k, args.stride), radii=0.002))
        for p in by_frame[frame]:
            w, x, y, z = p["rotation_wxyz"]
            entity = f"camera/objects/{p['track_id']}"
            rr.log(entity, rr.Transform3D(translation=p["translation_m"],
                                          quaternion=rr.Quaternion(xyzw=[x, y, z, w])))
            half = [e / 2 for e in p["extents_m"]]
            rr.log(f"{entity}/box", rr.Boxes3D(half_sizes=[half], labels=[p["category"]]))
    print(f"wrote {args.out}: {len(frames)} frames, {len(shapes)} shapes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
