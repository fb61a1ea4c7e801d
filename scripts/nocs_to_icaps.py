#!/usr/bin/env python3
"""Convert the NOCS-REAL275 ground-truth pickles into icaps annotations.

Reads   ROOT/real_test/scene_N/XXXX_meta.txt                       (instance ids, models)
        GTS/results_real_test_scene_N_XXXX.pkl                      (default GTS = ROOT/gts/real_test)
Writes  OUT/scene_N/annotations.json   [FrameAnnotation, ...]       (default OUT = ROOT/icaps)
        OUT/scene_N/XXXX_det_mask.png  where the pickle has pred_masks

which `icaps::dataset::NocsReal` reads next to the images. Needs only numpy (the pickles hold
numpy arrays) and the standard library.

    python3 scripts/nocs_to_icaps.py --root /data/NOCS [--gts DIR] [--out DIR] [--gt-association]

What the script assumes about the pickles (the NOCS evaluation code writes them; nothing here
is documented by NOCS itself, so each point is an assumption, checked where it can be):

* `gt_RTs[i]` (4x4) maps the NOCS-normalised model (tight-box diagonal 1, y up) into the camera
  frame in metres: `p_cam = sR . p_nocs + t`, the rotation block scaled by the object size s.
  So s = cbrt(det(sR)) is the box diagonal in metres (our `size_m`), R = sR / s (iCaps does
  `R /= cbrt(det R)`), and `t = gt_RTs[i][:3, 3]` is in metres (NOCS scores 5 cm as
  `norm(t1 - t2) * 100`). An RT whose R is not a rotation after that (det <= 0, or R^T R off the
  identity by more than 1e-3) is reported and the object skipped.
* `gt_scales[i]` are the side lengths of the NOCS-normalised tight box (diagonal ~1). Extents in
  metres are `gt_scales[i] / |gt_scales[i]| * s`, so that their diagonal is exactly `size_m`
  as our schema defines it; a norm off 1 by more than 5 % is reported.
* `gt_class_ids[i]` are NOCS class ids (1 bottle ... 6 mug). The gt entries are the frame's
  non-background instances of `XXXX_meta.txt` in ascending instance id, minus those absent
  from the frame; they are matched to meta lines in that order by class. Where a class has two
  instances and one is absent, the match is ambiguous: it is reported and the first is taken.
  (iCaps itself indexes `gt_RTs[instance_id - 1]`, which is only right when no instance is
  absent and none is background.)
* `gt_bboxes[i]` are `y1, x1, y2, x2` in pixels (Mask R-CNN's `extract_bboxes`, exclusive
  y2/x2); used only by --gt-association.
* `pred_bboxes`, `pred_class_ids`, `pred_scores` (when present): the detector's boxes (same
  `y1, x1, y2, x2`), classes and scores, written as detections with det_id 1.. in pickle order.
  `pred_masks` (H x W x M booleans, when present) become XXXX_det_mask.png (the first detection
  wins where masks overlap). Predicted poses (`pred_RTs`, `pred_scales`) are not used.

What the pickles do not say, and what is written instead:

* `visible_px`: 0 (icaps' reader counts the instance mask); `visible_fraction`: -1 (unknown:
  REAL275 has no unoccluded renders).
* `camera_from_world`: the identity (REAL275 has no camera trajectory); `timestamp_s`:
  frame / 30 (the sequences carry no time stamps; 30 Hz assumed).
* `track_id` of a detection: 0 (no association), or with --gt-association the instance id of the
  same-class ground-truth box with the highest IoU >= 0.5. That is the association by ground
  truth that the iCaps evaluation uses (the NOCS-REAL275 tracking protocol it inherits from
  6-PACK takes each target's detection box by its ground-truth instance id); it is not available
  at run time, so the flag exists only to reproduce the paper's numbers.
* `gt_handle_visibility`: not carried (the schema has no field; iCaps scores mugs as asymmetric).
"""

import argparse
import json
import math
import os
import pickle
import re
import struct
import sys
import zlib

import numpy as np

CATEGORIES = ["bottle", "bowl", "camera", "can", "laptop", "mug"]  # NOCS class ids 1..6
RATE_HZ = 30.0
PICKLE_NAME = re.compile(r"^results_real_test_(scene_\d+)_(\d+)\.pkl$")


def warn(message):
    print("warning: " + message, file=sys.stderr)


def category(class_id):
    """Our category name for a NOCS class id, or None (0 = background, others unknown)."""
    class_id = int(class_id)
    return CATEGORIES[class_id - 1] if 1 <= class_id <= 6 else None


def quaternion_wxyz(r):
    """Unit quaternion [w, x, y, z] of a rotation matrix (Shepperd's method, w >= 0)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q) / np.linalg.norm(q)
    return (q if q[0] >= 0.0 else -q).tolist()


def pose_from_rt(rt, where):
    """(pose dict, size s) from a scaled NOCS RT, or (None, None) if it is not a similarity."""
    rt = np.asarray(rt, dtype=np.float64)
    sr, t = rt[:3, :3], rt[:3, 3]
    det = np.linalg.det(sr)
    if not np.isfinite(det) or det <= 0.0:
        warn(f"{where}: det of the RT rotation block is {det}; object skipped")
        return None, None
    s = float(np.cbrt(det))
    r = sr / s
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-3:
        warn(f"{where}: RT / cbrt(det) is not a rotation; object skipped")
        return None, None
    pose = {"rotation_wxyz": quaternion_wxyz(r), "translation_m": t.tolist(), "size_m": s}
    return pose, s


def read_meta(path):
    """[(instance_id, class_id, model)] of a meta file, in file order."""
    lines = []
    with open(path) as f:
        for number, line in enumerate(f, 1):
            fields = line.split()
            if not fields:
                continue
            if len(fields) != 3:
                raise SystemExit(f"{path}: line {number}: expected 'instance_id class_id model_name'")
            lines.append((int(fields[0]), int(fields[1]), fields[2]))
    return lines


def match_instances(meta, class_ids, where):
    """Instance (id, model) for each gt entry (None where none fits): the meta lines with one of
    the six classes, in ascending id, matched in order by class; a meta instance whose class
    does not match the next gt entry is taken as absent from the frame."""
    candidates = sorted((m for m in meta if category(m[1]) is not None), key=lambda m: m[0])
    for c in sorted(set(int(c) for c in class_ids)):
        n_meta = sum(1 for m in candidates if m[1] == c)
        n_gt = sum(1 for g in class_ids if int(g) == c)
        if 1 <= n_gt < n_meta:
            warn(f"{where}: {n_gt} of {n_meta} class-{c} instances present; "
                 "which ones is ambiguous, the lowest ids are taken")
    out, k = [], 0
    for i, c in enumerate(class_ids):
        while k < len(candidates) and candidates[k][1] != int(c):
            k += 1
        if k == len(candidates):
            warn(f"{where}: gt entry {i} (class {int(c)}) matches no meta line; skipped")
            out.append(None)
            continue
        out.append((candidates[k][0], candidates[k][2]))
        k += 1
    return out


def box_iou(a, b):
    """IoU of two [x0, y0, x1, y1] boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def xyxy(yxyx):
    y1, x1, y2, x2 = (float(v) for v in yxyx)
    return [x1, y1, x2, y2]


def write_grey_png(path, image):
    """Write a 2D uint8 array as an 8-bit grey PNG (filter 0 on every row, zlib level 6)."""
    h, w = image.shape
    raw = b"".join(b"\x00" + image[v].tobytes() for v in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def convert_frame(result, meta, frame, where, gt_association):
    """(FrameAnnotation dict, detection mask or None) of one pickle."""
    class_ids = np.asarray(result.get("gt_class_ids", []), dtype=np.int64).reshape(-1)
    rts = np.asarray(result.get("gt_RTs", np.zeros((0, 4, 4))), dtype=np.float64).reshape(-1, 4, 4)
    scales = np.asarray(result.get("gt_scales", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    gt_boxes = np.asarray(result.get("gt_bboxes", np.zeros((0, 4))), dtype=np.float64).reshape(-1, 4)
    if not (len(class_ids) == len(rts) == len(scales)):
        raise SystemExit(f"{where}: gt_class_ids, gt_RTs and gt_scales differ in length")
    instances = match_instances(meta, class_ids, where)
    objects, gt_for_association = [], []
    for i, (c, rt, e, inst) in enumerate(zip(class_ids, rts, scales, instances)):
        if inst is None or category(c) is None:
            continue
        pose, s = pose_from_rt(rt, f"{where} gt entry {i}")
        if pose is None:
            continue
        norm = float(np.linalg.norm(e))
        if norm <= 0.0:
            warn(f"{where} gt entry {i}: gt_scales are zero; object skipped")
            continue
        if abs(norm - 1.0) > 0.05:
            warn(f"{where} gt entry {i}: |gt_scales| = {norm:.3f}, expected ~1; normalised")
        objects.append({
            "instance_id": inst[0],
            "category": category(c),
            "model": inst[1],
            "pose": pose,
            "extents_m": (e / norm * s).tolist(),
            "visible_px": 0,
            "visible_fraction": -1.0,
        })
        if i < len(gt_boxes):
            gt_for_association.append((inst[0], category(c), xyxy(gt_boxes[i])))
    detections = []
    det_mask = None
    if "pred_bboxes" in result:
        boxes = np.asarray(result["pred_bboxes"], dtype=np.float64).reshape(-1, 4)
        classes = np.asarray(result.get("pred_class_ids", []), dtype=np.int64).reshape(-1)
        scores = np.asarray(result.get("pred_scores", np.ones(len(boxes))), dtype=np.float64).reshape(-1)
        masks = result.get("pred_masks")
        if masks is not None:
            masks = np.asarray(masks, dtype=bool)
            det_mask = np.full(masks.shape[:2], 255, dtype=np.uint8)
        if not (len(boxes) == len(classes) == len(scores)):
            raise SystemExit(f"{where}: pred_bboxes, pred_class_ids and pred_scores differ in length")
        for j, (b, c, score) in enumerate(zip(boxes, classes, scores)):
            name = category(c)
            if name is None or len(detections) == 254:
                continue
            box = xyxy(b)
            track = 0
            if gt_association:
                best = max(
                    ((box_iou(box, g[2]), g[0]) for g in gt_for_association if g[1] == name),
                    default=(0.0, 0),
                )
                track = best[1] if best[0] >= 0.5 else 0
            det_id = len(detections) + 1
            detections.append({
                "det_id": det_id,
                "track_id": track,
                "category": name,
                "bbox_px": box,
                "score": min(max(float(score), 0.0), 1.0),
            })
            if det_mask is not None and j < masks.shape[2]:
                det_mask[masks[:, :, j] & (det_mask == 255)] = det_id
    annotation = {
        "frame": frame,
        "timestamp_s": frame / RATE_HZ,
        "camera_from_world": {"rotation_wxyz": [1.0, 0.0, 0.0, 0.0], "translation_m": [0.0, 0.0, 0.0], "size_m": 1.0},
        "objects": objects,
        "detections": detections,
    }
    return annotation, det_mask


def convert(root, gts, out, gt_association=False):
    """Convert every pickle in `gts`; returns {scene: frames written}."""
    by_scene = {}
    for name in sorted(os.listdir(gts)):
        m = PICKLE_NAME.match(name)
        if m:
            by_scene.setdefault(m.group(1), []).append((int(m.group(2)), os.path.join(gts, name)))
    if not by_scene:
        raise SystemExit(f"{gts}: no results_real_test_scene_N_XXXX.pkl files")
    written = {}
    for scene, frames in sorted(by_scene.items()):
        annotations = []
        os.makedirs(os.path.join(out, scene), exist_ok=True)
        for frame, path in sorted(frames):
            meta_path = os.path.join(root, "real_test", scene, f"{frame:04d}_meta.txt")
            if not os.path.isfile(meta_path):
                raise SystemExit(f"{meta_path}: missing (needed for the instance ids of {path})")
            with open(path, "rb") as f:
                # Python-2 pickles of numpy arrays need latin1 to load under Python 3.
                result = pickle.load(f, encoding="latin1")
            annotation, det_mask = convert_frame(result, read_meta(meta_path), frame, path, gt_association)
            annotations.append(annotation)
            if det_mask is not None:
                write_grey_png(os.path.join(out, scene, f"{frame:04d}_det_mask.png"), det_mask)
        target = os.path.join(out, scene, "annotations.json")
        with open(target + ".tmp", "w") as f:
            json.dump(annotations, f, indent=1, allow_nan=False)
        os.replace(target + ".tmp", target)
        written[scene] = len(annotations)
    return written


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", required=True, help="NOCS root holding real_test/")
    p.add_argument("--gts", help="folder of the gt pickles (default ROOT/gts/real_test)")
    p.add_argument("--out", help="output folder (default ROOT/icaps)")
    p.add_argument("--gt-association", action="store_true",
                   help="set each detection's track_id from the ground truth (the iCaps protocol's cheat)")
    a = p.parse_args(argv)
    gts = a.gts or os.path.join(a.root, "gts", "real_test")
    out = a.out or os.path.join(a.root, "icaps")
    for scene, n in convert(a.root, gts, out, a.gt_association).items():
        print(f"{scene}: {n} frames -> {os.path.join(out, scene, 'annotations.json')}")


if __name__ == "__main__":
    main()
