#!/usr/bin/env python3
"""Convert NOCS-REAL275, as its authors publish it, into an icaps dataset.

    python3 scripts/nocs_to_icaps.py --nocs DIR --detections gt|mrcnn:DIR|cass:DIR --out OUT

`icaps track --dataset OUT` and `icaps eval --dataset OUT` then read it like one of our suites.

What is read, under --nocs DIR (each folder can be named on its own instead):

* the test images, `real_test.zip` unpacked: `real_test/scene_N/XXXX_{depth,mask}.png` and
  `XXXX_meta.txt` (also found as `Real/test` or `real/test`, the layouts NOCS's and
  object-deformnet's code expect), --real-test;
* the ground truth, `gts.zip`: `gts/real_test/results_real_test_scene_N_XXXX.pkl`, --gts;
* the object meshes, `obj_models.zip`: `obj_models/real_test/<model>.obj` and `<model>.txt`,
  --obj-models.

The ground truth is read the way NOCS's own evaluation reads it (`detect_eval.py` and
`dataset.py:NOCSDataset.process_data` in hughw19/NOCS_CVPR2019): a gt pickle holds only
`gt_RTs` (and, for some frames, `handle_visibility`); its entries are the frame's instances in
the order `process_data` lists them: the ids of `XXXX_mask.png` (its red channel; 255 is
background) in ascending order, keeping those whose `XXXX_meta.txt` line has a class other than
0. Class ids (1 bottle ... 6 mug) come from the meta lines, the box proportions from
`obj_models/real_test/<model>.txt`, normalised to unit length as `process_data` does.

* `gt_RTs[i]` (4x4) maps the NOCS-normalised model (tight-box diagonal 1, y up) into the camera
  frame in metres: `p_cam = sR . p_nocs + t`. So s = cbrt(det(sR)) is the box diagonal in metres
  (our `size_m`), R = sR / s, and t is in metres. An RT whose R is not a rotation after that
  (det <= 0, or R^T R off the identity by more than 1e-3) is reported and the object skipped.
* extents in metres are `scale / |scale| * s`, `scale` from the model's `.txt`, so that their
  diagonal is exactly `size_m` as our schema defines it.
* `handle_visibility` has no field in our schema: iCaps scores every mug as asymmetric, and so
  does `icaps eval`. The frames whose pickle says a mug's handle is hidden are counted and
  printed.

Detections, each with its mask, from one of (--detections):

* `gt`: the instance masks themselves (the "oracle" detections that papers name as such), box =
  the mask's extent, score 1, track_id = instance id.
* `mrcnn:DIR`: the Mask R-CNN results that object-deformnet (SPD) published and later work uses:
  `DIR/results_test_scene_N_XXXX.pkl` with `class_ids`, `rois` (`y1, x1, y2, x2`), `scores` and
  `masks` (H x W x M booleans); NOCS's own `pred_class_ids`, `pred_bboxes`, `pred_scores`,
  `pred_masks` keys are read too.
* `cass:DIR`: the CASS segmentation iCaps used (its `datasets/nocs_real_dataset.py`):
  `DIR/scene_N/XXXX_nocs_segmentation.png` and `XXXX_nocs_bbox.txt`, lines
  `instance_id y1 y2 x1 x2`; the mask is the label that is most common in the 20 x 20 pixels
  around the box centre (255: no detection), as iCaps takes it.

A detection's `track_id` says which object it is, so that `icaps track --dataset` knows which
detection to start each target from (the user's pick) and single-frame mode can start afresh
from it: for `mrcnn` it is the instance id of the same-class ground-truth box (the mask's
extent) with the highest IoU >= 0.5, each box used once, in score order; `cass` files carry the
instance id themselves. This is the association the REAL275 tracking protocol uses (iCaps and
6-PACK take each target's box by its ground-truth id); the tracker itself picks its detection by
box overlap after the start.

What the data does not say, and what is written instead: `visible_fraction` -1 (unknown: there
are no unoccluded renders); `camera_from_world` the identity (no camera trajectory);
`timestamp_s` = NOCS frame index / 30 Hz (the sequences carry no time stamps). Frames are
numbered 0, 1, 2 ... in NOCS order; a missing NOCS index shows as a gap in `timestamp_s`.

Written under --out: `dataset.json`, `models/<model>.obj`, and per scene `XXXX_depth.png`
(the NOCS file, hard-linked where the file system allows, else copied; `--copy` always copies),
`XXXX_mask.png` and `XXXX_det_mask.png` (8-bit grey), `XXXX_meta.txt` (the frame's annotated
objects) and `annotations.json`. Needs numpy and Pillow.
"""

import argparse
import json
import math
import os
import pickle
import re
import shutil
import struct
import sys
import zlib

import numpy as np
from PIL import Image

CATEGORIES = ["bottle", "bowl", "camera", "can", "laptop", "mug"]  # NOCS class ids 1..6
RATE_HZ = 30.0
WIDTH, HEIGHT = 640, 480
INTRINSICS = {"fx": 591.0125, "fy": 590.16775, "cx": 322.525, "cy": 244.11084, "width": WIDTH, "height": HEIGHT}
FORMAT_VERSION = 1
BACKGROUND = 255
MAX_DETECTIONS = 254
MUG = 6


class ConversionError(Exception):
    """A problem with the input that stops the conversion; the message names the file."""


class Report:
    """Warnings, counted by kind, with the first few printed in full."""

    SHOWN = 5

    def __init__(self, stream=sys.stderr):
        self.counts = {}
        self.stream = stream

    def warn(self, kind, message):
        n = self.counts.get(kind, 0) + 1
        self.counts[kind] = n
        if n <= self.SHOWN:
            print(f"warning: {message}", file=self.stream)
        elif n == self.SHOWN + 1:
            print(f"warning: more of '{kind}' follow; counted, not shown", file=self.stream)

    def summary(self):
        return ", ".join(f"{n} {kind}" for kind, n in sorted(self.counts.items()))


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


def pose_from_rt(rt, where, report):
    """(pose dict, size s) from a scaled NOCS RT, or (None, None) if it is not a similarity."""
    rt = np.asarray(rt, dtype=np.float64)
    if rt.shape != (4, 4) or not np.all(np.isfinite(rt)):
        report.warn("bad RTs", f"{where}: the RT is not a finite 4x4 matrix; object skipped")
        return None, None
    sr, t = rt[:3, :3], rt[:3, 3]
    det = np.linalg.det(sr)
    if det <= 0.0:
        report.warn("bad RTs", f"{where}: det of the RT rotation block is {det:.3g}; object skipped")
        return None, None
    s = float(np.cbrt(det))
    r = sr / s
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-3:
        report.warn("bad RTs", f"{where}: RT / cbrt(det) is not a rotation; object skipped")
        return None, None
    pose = {"rotation_wxyz": quaternion_wxyz(r), "translation_m": t.tolist(), "size_m": s}
    return pose, s


def read_meta(path):
    """{instance_id: (class_id, model)} of a meta file."""
    out = {}
    try:
        f = open(path)
    except OSError as e:
        raise ConversionError(f"{path}: {e.strerror}") from None
    with f:
        for number, line in enumerate(f, 1):
            fields = line.split()
            if not fields:
                continue
            try:
                if len(fields) != 3:
                    raise ValueError
                instance, class_id = int(fields[0]), int(fields[1])
            except ValueError:
                raise ConversionError(f"{path}: line {number}: expected 'instance_id class_id model_name'") from None
            if not 1 <= instance <= 254:
                raise ConversionError(f"{path}: line {number}: instance id {instance} outside 1..254")
            if instance in out:
                raise ConversionError(f"{path}: line {number}: instance {instance} listed twice")
            out[instance] = (class_id, fields[2])
    return out


def read_label_image(path, what):
    """An 8-bit label image as a 2D uint8 array: a grey PNG, or the red channel of a colour one
    (NOCS's loader takes channel 2 of OpenCV's BGR, the red one)."""
    try:
        with Image.open(path) as im:
            if im.size != (WIDTH, HEIGHT):
                raise ConversionError(f"{path}: {what} is {im.size[0]}x{im.size[1]}, expected {WIDTH}x{HEIGHT}")
            if im.mode == "P":
                im = im.convert("RGB")
            a = np.asarray(im)
    except FileNotFoundError:
        raise ConversionError(f"{path}: {what} missing") from None
    except (OSError, SyntaxError, ValueError) as e:
        raise ConversionError(f"{path}: {what} is not a readable PNG ({e})") from None
    if a.ndim == 3:
        a = a[:, :, 0]
    if a.dtype != np.uint8:
        raise ConversionError(f"{path}: {what} must be 8-bit, found {a.dtype}")
    return a


def depth_needs_decoding(path):
    """False for a 16-bit grey 640x480 PNG (linked as is), True for NOCS's RGB-encoded depth."""
    try:
        with Image.open(path) as im:
            if im.format != "PNG" or im.size != (WIDTH, HEIGHT):
                raise ConversionError(f"{path}: depth image must be a {WIDTH}x{HEIGHT} PNG")
            if im.mode in ("I;16", "I;16B", "I"):
                return False
            if im.mode in ("RGB", "RGBA"):
                return True
            raise ConversionError(f"{path}: depth image must be 16-bit grey or NOCS-encoded RGB, found mode {im.mode}")
    except FileNotFoundError:
        raise ConversionError(f"{path}: depth image missing") from None
    except (OSError, SyntaxError) as e:
        raise ConversionError(f"{path}: depth image is not a readable PNG ({e})") from None


def decode_rgb_depth(path):
    """NOCS's 8-bit RGB depth encoding, mm = G * 256 + R (its `load_depth`)."""
    with Image.open(path) as im:
        a = np.asarray(im.convert("RGB")).astype(np.uint16)
    return a[:, :, 1] * 256 + a[:, :, 0]


def write_png(path, image):
    """Write a 2D uint8 or uint16 array as a grey PNG (filter 0 on every row, zlib level 6)."""
    h, w = image.shape
    if image.dtype == np.uint8:
        depth, rows = 8, image
    elif image.dtype == np.uint16:
        depth, rows = 16, image.astype(">u2")
    else:
        raise TypeError(image.dtype)
    raw = b"".join(b"\x00" + rows[v].tobytes() for v in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, depth, 0, 0, 0, 0)
    with open(path + ".tmp", "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    os.replace(path + ".tmp", path)


def place_file(src, dst, copy):
    """Hard-link src to dst (copy across file systems, or when asked)."""
    if os.path.lexists(dst):
        os.remove(dst)
    if not copy:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass
    shutil.copyfile(src, dst)


def load_pickle(path):
    try:
        with open(path, "rb") as f:
            # Python-2 pickles of numpy arrays need latin1 to load under Python 3.
            return pickle.load(f, encoding="latin1")
    except FileNotFoundError:
        return None
    except (pickle.UnpicklingError, EOFError, ValueError, AttributeError, ImportError) as e:
        raise ConversionError(f"{path}: not a readable pickle ({e})") from None


def mask_box(mask):
    """[x0, y0, x1, y1] of a boolean mask's pixels (x1, y1 exclusive), or None if it is empty."""
    rows, cols = np.any(mask, axis=1), np.any(mask, axis=0)
    if not rows.any():
        return None
    y0, y1 = np.flatnonzero(rows)[[0, -1]]
    x0, x1 = np.flatnonzero(cols)[[0, -1]]
    return [float(x0), float(y0), float(x1 + 1), float(y1 + 1)]


def box_iou(a, b):
    """IoU of two [x0, y0, x1, y1] boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def gt_instances(mask, meta):
    """The instance ids that the frame's gt_RTs describe, in their order (`process_data`)."""
    present = sorted(int(i) for i in np.unique(mask) if i != BACKGROUND)
    return [i for i in present if i in meta and meta[i][0] != 0]


# --- detections ------------------------------------------------------------------------------


def detections_gt(mask, objects):
    """The instance masks as detections: [(category, box, score, track_id, bool mask)]."""
    out = []
    for o in objects:
        m = mask == o["instance_id"]
        out.append((o["category"], mask_box(m), 1.0, o["instance_id"], m))
    return out


def associate(dets, objects, mask):
    """track_id of each (category, box, score, mask) detection: the instance id of the
    same-class ground-truth box with the highest IoU >= 0.5, each box used once, best score
    first; 0 where none fits."""
    boxes = {o["instance_id"]: (o["category"], mask_box(mask == o["instance_id"])) for o in objects}
    taken, tracks = set(), [0] * len(dets)
    for j in sorted(range(len(dets)), key=lambda j: -dets[j][2]):
        name, box = dets[j][0], dets[j][1]
        best, best_id = 0.5, 0
        for instance, (c, b) in boxes.items():
            if c == name and b is not None and instance not in taken:
                iou = box_iou(box, b)
                if iou >= best:
                    best, best_id = iou, instance
        if best_id:
            taken.add(best_id)
            tracks[j] = best_id
    return tracks


def detections_mrcnn(path, mask, objects, where, report):
    """Mask R-CNN results (object-deformnet's or NOCS's keys) as detections."""
    result = load_pickle(path)
    if result is None:
        report.warn("frames without a detection pickle", f"{path}: missing; the frame has no detections")
        return []
    keys = ("class_ids", "rois", "scores", "masks")
    if not all(k in result for k in keys):
        keys = ("pred_class_ids", "pred_bboxes", "pred_scores", "pred_masks")
    if not all(k in result for k in keys):
        raise ConversionError(f"{path}: needs class_ids, rois, scores and masks (or NOCS's pred_* keys)")
    classes = np.asarray(result[keys[0]], dtype=np.int64).reshape(-1)
    rois = np.asarray(result[keys[1]], dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(result[keys[2]], dtype=np.float64).reshape(-1)
    masks = np.asarray(result[keys[3]], dtype=bool)
    if masks.ndim == 2:
        masks = masks[:, :, None]
    if not (len(classes) == len(rois) == len(scores)) or masks.shape[:2] != (HEIGHT, WIDTH) or masks.shape[2] < len(classes):
        raise ConversionError(f"{path}: class ids, boxes, scores and {WIDTH}x{HEIGHT} masks do not agree in number")
    dets = []
    for j, (c, (y1, x1, y2, x2), score) in enumerate(zip(classes, rois, scores)):
        name = category(c)
        if name is None:
            continue
        if not (x1 < x2 and y1 < y2 and np.isfinite([x1, y1, x2, y2]).all()):
            report.warn("invalid detections", f"{where}: detection {j} has box {[y1, x1, y2, x2]}; dropped")
            continue
        if not masks[:, :, j].any():
            report.warn("invalid detections", f"{where}: detection {j} has an empty mask; dropped")
            continue
        dets.append((name, [float(x1), float(y1), float(x2), float(y2)], min(max(float(score), 0.0), 1.0), masks[:, :, j]))
    tracks = associate(dets, objects, mask)
    return [(n, b, s, t, m) for (n, b, s, m), t in zip(dets, tracks)]


def detections_cass(seg_path, box_path, meta, where, report):
    """CASS segmentation and boxes as detections, the mask taken as iCaps takes it."""
    if not os.path.isfile(box_path):
        report.warn("frames without CASS boxes", f"{box_path}: missing; the frame has no detections")
        return []
    seg = read_label_image(seg_path, "CASS segmentation")
    dets = []
    with open(box_path) as f:
        for number, line in enumerate(f, 1):
            fields = line.split()
            if not fields:
                continue
            try:
                instance = int(fields[0])
                y1, y2, x1, x2 = (float(v) for v in fields[1:5])
                if len(fields) != 5:
                    raise ValueError
            except ValueError:
                raise ConversionError(f"{box_path}: line {number}: expected 'instance_id y1 y2 x1 x2'") from None
            name = category(meta.get(instance, (0, ""))[0])
            if name is None:
                report.warn("CASS boxes of unknown instances", f"{box_path}: line {number}: instance {instance} is not a target in the meta file")
                continue
            if not (x1 < x2 and y1 < y2 and np.isfinite([x1, y1, x2, y2]).all()):
                report.warn("invalid detections", f"{box_path}: line {number}: empty box; dropped")
                continue
            u, v = int((x1 + x2) / 2.0), int((y1 + y2) / 2.0)
            patch = seg[max(v - 10, 0):max(v + 10, 0), max(u - 10, 0):max(u + 10, 0)].ravel()
            if patch.size == 0:
                report.warn("invalid detections", f"{box_path}: line {number}: box centre outside the image; dropped")
                continue
            values, counts = np.unique(patch, return_counts=True)
            label = int(values[np.argmax(counts)])
            if label == BACKGROUND:
                report.warn("CASS boxes without a mask", f"{where}: instance {instance}: no segment at the box centre; dropped")
                continue
            dets.append((name, [x1, y1, x2, y2], 1.0, instance, seg == label))
    return dets


# --- conversion ------------------------------------------------------------------------------


def find_real_test(nocs):
    for rel in ("real_test", os.path.join("Real", "test"), os.path.join("real", "test")):
        if os.path.isdir(os.path.join(nocs, rel)):
            return os.path.join(nocs, rel)
    raise ConversionError(f"{nocs}: no real_test/, Real/test/ or real/test/ (unpack NOCS's real_test.zip there)")


def scene_frames(scene_dir):
    """The NOCS frame indices of a scene, by `XXXX_depth.png`, ascending."""
    frames = []
    for name in os.listdir(scene_dir):
        m = re.fullmatch(r"(\d{4})_depth\.png", name)
        if m:
            frames.append(int(m.group(1)))
    return sorted(frames)


def model_scale(obj_models, model, cache):
    """The unit box proportions of a model, from `<model>.txt` (`process_data`)."""
    if model not in cache:
        path = os.path.join(obj_models, model + ".txt")
        try:
            scale = np.loadtxt(path, dtype=np.float64).reshape(-1)
        except (OSError, ValueError) as e:
            raise ConversionError(f"{path}: the model's box size cannot be read ({e})") from None
        norm = float(np.linalg.norm(scale)) if scale.shape == (3,) else 0.0
        if not (np.isfinite(norm) and norm > 0.0 and (scale > 0).all()):
            raise ConversionError(f"{path}: expected three positive box side lengths, found {scale.tolist()}")
        cache[model] = scale / norm
    return cache[model]


def progress(done, total, what):
    width = 30
    filled = width * done // max(total, 1)
    end = "\n" if done == total else ""
    print(f"\r{what} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}", end=end, file=sys.stderr, flush=True)


def convert(nocs=None, out=None, detections="gt", real_test=None, gts=None, obj_models=None,
            copy=False, report=None, show_progress=False):
    """Convert; returns {scene: frames written}. Raises ConversionError on unusable input."""
    report = report or Report()
    real_test = real_test or find_real_test(nocs)
    gts = gts or os.path.join(nocs, "gts", "real_test")
    obj_models = obj_models or os.path.join(nocs, "obj_models", "real_test")
    for path, what in ((real_test, "the test images (real_test.zip)"), (gts, "the gt pickles (gts.zip)"),
                       (obj_models, "the object meshes (obj_models.zip)")):
        if not os.path.isdir(path):
            raise ConversionError(f"{path}: missing; it should hold {what}")
    kind, _, det_dir = detections.partition(":")
    if kind not in ("gt", "mrcnn", "cass") or (kind == "gt") != (det_dir == ""):
        raise ConversionError(f"--detections {detections}: expected gt, mrcnn:DIR or cass:DIR")
    if det_dir and not os.path.isdir(det_dir):
        raise ConversionError(f"{det_dir}: missing; it should hold the {kind} detections")
    scenes = sorted(
        (d for d in os.listdir(real_test) if re.fullmatch(r"scene_\d+", d) and os.path.isdir(os.path.join(real_test, d))),
        key=lambda d: int(d[6:]),
    )
    if not scenes:
        raise ConversionError(f"{real_test}: no scene_N folders")
    os.makedirs(os.path.join(out, "models"), exist_ok=True)
    scales, sizes, scene_infos, written = {}, {}, [], {}
    handle_hidden = 0
    for scene in scenes:
        src = os.path.join(real_test, scene)
        dst = os.path.join(out, scene)
        os.makedirs(dst, exist_ok=True)
        frames = scene_frames(src)
        if not frames:
            raise ConversionError(f"{src}: no XXXX_depth.png")
        annotations, scene_objects = [], {}
        for k, index in enumerate(frames):
            stem = f"{index:04d}"
            where = f"{scene}/{stem}"
            meta = read_meta(os.path.join(src, stem + "_meta.txt"))
            mask = read_label_image(os.path.join(src, stem + "_mask.png"), "instance mask")
            ids = gt_instances(mask, meta)
            gt_path = os.path.join(gts, f"results_real_test_{scene}_{stem}.pkl")
            gt = load_pickle(gt_path)
            objects = []
            if gt is None:
                report.warn("frames without ground truth", f"{gt_path}: missing; the frame has no ground truth")
            else:
                rts = np.asarray(gt.get("gt_RTs", np.zeros((0, 4, 4))), dtype=np.float64)
                if rts.size == 0:
                    rts = rts.reshape(0, 4, 4)
                if rts.ndim != 3 or len(rts) != len(ids):
                    report.warn("frames whose gt_RTs do not fit the mask",
                                f"{gt_path}: {len(rts)} gt_RTs for {len(ids)} instances in the mask; the frame has no ground truth")
                    rts = []
                visibility = gt.get("handle_visibility")
                if visibility is not None and len(visibility) != len(ids):
                    report.warn("frames whose handle_visibility does not fit", f"{gt_path}: {len(visibility)} handle_visibility for {len(ids)} instances")
                    visibility = None
                for i, rt in enumerate(rts):
                    instance = ids[i]
                    class_id, model = meta[instance]
                    name = category(class_id)
                    if name is None:
                        report.warn("instances of unknown classes", f"{where}: instance {instance} has class {class_id}; skipped")
                        continue
                    pose, s = pose_from_rt(rt, f"{gt_path} entry {i}", report)
                    if pose is None:
                        continue
                    if name == CATEGORIES[MUG - 1] and visibility is not None and int(visibility[i]) == 0:
                        handle_hidden += 1
                    unit = model_scale(obj_models, model, scales)
                    objects.append({
                        "instance_id": instance,
                        "category": name,
                        "model": model,
                        "pose": pose,
                        "extents_m": (unit * s).tolist(),
                        "visible_px": int((mask == instance).sum()),
                        "visible_fraction": -1.0,
                    })
                    known = scene_objects.setdefault(instance, (name, model))
                    if known != (name, model):
                        raise ConversionError(f"{where}: instance {instance} is {name} {model} here, {known[0]} {known[1]} before")
                    sizes.setdefault(model, []).append(s)
            if kind == "gt":
                dets = detections_gt(mask, objects)
            elif kind == "mrcnn":
                dets = detections_mrcnn(os.path.join(det_dir, f"results_test_{scene}_{stem}.pkl"), mask, objects, where, report)
            else:
                dets = detections_cass(os.path.join(det_dir, scene, stem + "_nocs_segmentation.png"),
                                       os.path.join(det_dir, scene, stem + "_nocs_bbox.txt"), meta, where, report)
            if len(dets) > MAX_DETECTIONS:
                report.warn("detections over the limit", f"{where}: {len(dets)} detections, the first {MAX_DETECTIONS} kept")
                dets = dets[:MAX_DETECTIONS]
            det_mask = np.full((HEIGHT, WIDTH), BACKGROUND, dtype=np.uint8)
            records = []
            for j, (name, box, score, track, m) in enumerate(dets, 1):
                det_mask[m & (det_mask == BACKGROUND)] = j
                record = {"det_id": j, "track_id": track, "category": name, "bbox_px": box, "score": score}
                if not track:
                    del record["track_id"]  # no ground-truth box fits: no hint
                records.append(record)
            # Our layout: the frame's own number k, NOCS's index only in the time stamp.
            ours = f"{k:04d}"
            depth_src = os.path.join(src, stem + "_depth.png")
            depth_dst = os.path.join(dst, ours + "_depth.png")
            if depth_needs_decoding(depth_src):
                write_png(depth_dst, decode_rgb_depth(depth_src))
            else:
                place_file(depth_src, depth_dst, copy)
            ours_mask = np.where(np.isin(mask, [o["instance_id"] for o in objects]) | (mask == BACKGROUND), mask, BACKGROUND)
            write_png(os.path.join(dst, ours + "_mask.png"), ours_mask.astype(np.uint8))
            write_png(os.path.join(dst, ours + "_det_mask.png"), det_mask)
            with open(os.path.join(dst, ours + "_meta.txt"), "w") as f:
                for o in objects:
                    f.write(f"{o['instance_id']} {CATEGORIES.index(o['category']) + 1} {o['model']}\n")
            annotations.append({
                "frame": k,
                "timestamp_s": index / RATE_HZ,
                "camera_from_world": {"rotation_wxyz": [1.0, 0.0, 0.0, 0.0], "translation_m": [0.0, 0.0, 0.0], "size_m": 1.0},
                "objects": objects,
                "detections": records,
            })
            if show_progress:
                progress(k + 1, len(frames), scene)
        if frames[-1] - frames[0] + 1 != len(frames):
            report.warn("scenes with missing frames", f"{src}: {frames[-1] - frames[0] + 1 - len(frames)} NOCS frame indices missing; they show as gaps in timestamp_s")
        target = os.path.join(dst, "annotations.json")
        with open(target + ".tmp", "w") as f:
            json.dump(annotations, f, indent=1, allow_nan=False)
        os.replace(target + ".tmp", target)
        scene_infos.append({
            "name": scene,
            "frames": len(frames),
            "objects": [{"instance_id": i, "category": c, "model": m, "target": True}
                        for i, (c, m) in sorted(scene_objects.items())],
        })
        written[scene] = len(frames)
    models = []
    for model in sorted(sizes):
        mesh = os.path.join(obj_models, model + ".obj")
        if not os.path.isfile(mesh):
            raise ConversionError(f"{mesh}: missing (the mesh of model {model}, in obj_models.zip)")
        place_file(mesh, os.path.join(out, "models", model + ".obj"), copy)
        name = next(c for s in scene_infos for o in s["objects"] if o["model"] == model for c in [o["category"]])
        models.append({
            "name": model,
            "category": name,
            "split": "test",
            # The object's box diagonal: the mean of its ground-truth scales.
            "size_m": float(np.mean(sizes[model])),
            "canonical_extents": scales[model].tolist(),
            "mesh": f"models/{model}.obj",
        })
    if handle_hidden:
        print(f"{handle_hidden} mug instances with the handle hidden (handle_visibility 0); "
              "scored as asymmetric, as iCaps scores every mug", file=report.stream)
    info = {
        "format_version": FORMAT_VERSION,
        "suite": "nocs-real275",
        "seed": 0,
        "rate_hz": RATE_HZ,
        "intrinsics": INTRINSICS,
        "scenes": scene_infos,
        "models": models,
    }
    # dataset.json last: without it the dataset reads as unfinished.
    target = os.path.join(out, "dataset.json")
    with open(target + ".tmp", "w") as f:
        json.dump(info, f, indent=1, allow_nan=False)
    os.replace(target + ".tmp", target)
    return written


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="See the top of this file for what is read and what is assumed.")
    p.add_argument("--nocs", help="folder holding real_test/ (or Real/test/), gts/ and obj_models/")
    p.add_argument("--real-test", help="the scene_N folders (default: found under --nocs)")
    p.add_argument("--gts", help="the gt pickles (default NOCS/gts/real_test)")
    p.add_argument("--obj-models", help="the meshes and box sizes (default NOCS/obj_models/real_test)")
    p.add_argument("--detections", default="gt", help="gt, mrcnn:DIR or cass:DIR (default gt)")
    p.add_argument("--out", required=True, help="the icaps dataset to write")
    p.add_argument("--copy", action="store_true", help="copy the depth images and meshes instead of hard-linking")
    a = p.parse_args(argv)
    if not a.nocs and not (a.real_test and a.gts and a.obj_models):
        p.error("give --nocs, or all of --real-test, --gts and --obj-models")
    report = Report()
    try:
        written = convert(a.nocs, a.out, a.detections, a.real_test, a.gts, a.obj_models, a.copy, report,
                          show_progress=sys.stderr.isatty())
    except ConversionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    for scene, n in written.items():
        print(f"{scene}: {n} frames")
    print(f"wrote {a.out} ({sum(written.values())} frames); warnings: {report.summary() or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
