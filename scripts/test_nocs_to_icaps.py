#!/usr/bin/env python3
"""Tests of nocs_to_icaps.py on a tiny NOCS-REAL275 tree built to NOCS's published layout.

    python3 scripts/test_nocs_to_icaps.py            # ICAPS_BIN=target/debug/icaps also scores it

The tree has what the downloads hold: `real_test/scene_1/XXXX_{depth,mask}.png` and
`XXXX_meta.txt`, gt pickles with `gt_RTs` (and `handle_visibility`) only, written by Python's
pickle protocol 2 as NOCS's Python 2 code wrote them, `obj_models/real_test/<model>.{obj,txt}`,
object-deformnet's Mask R-CNN pickles and CASS's segmentation files. The conversion of that tree
with Mask R-CNN detections is kept in tests/fixtures/nocs_converted/, which the Rust tests open
as a dataset; the test here checks that a fresh conversion gives the same bytes (set
UPDATE_FIXTURE=1 to rewrite it after a deliberate change). With ICAPS_BIN, the converted dataset
is scored by `icaps eval` against its own ground truth (`icaps oracle`).
"""

import io
import json
import math
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import unittest

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import nocs_to_icaps as conv  # noqa: E402

FIXTURE = os.path.join(HERE, "..", "tests", "fixtures", "nocs_converted")

# Instance 2 is background furniture (class 0) and instance 4 a mug that is in no frame.
META = "1 1 bottle_a_norm\n2 0 table_thing\n3 6 mug_b_norm\n4 6 mug_c_norm\n5 4 can_d_norm\n"
MODELS = {"bottle_a_norm": [0.06, 0.2, 0.06], "mug_b_norm": [0.12, 0.09, 0.1],
          "mug_c_norm": [0.1, 0.1, 0.1], "can_d_norm": [0.07, 0.12, 0.07]}
# Pixel boxes (y0, y1, x0, x1) of the instances in the masks.
BOXES = {1: (100, 200, 50, 120), 2: (400, 480, 0, 640), 3: (150, 250, 300, 420), 5: (260, 330, 500, 560)}


def rotation(yaw, pitch):
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    return ry @ rx


def rt(r, s, t):
    m = np.eye(4)
    m[:3, :3] = s * r
    m[:3, 3] = t
    return m


def quat_to_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


R_BOTTLE, R_MUG, R_CAN = rotation(0.5, 0.3), rotation(-2.0, 0.1), rotation(1.0, -0.2)
POSES = {1: (R_BOTTLE, 0.21, [0.1, -0.05, 0.8]), 3: (R_MUG, 0.18, [-0.2, 0.02, 0.9]), 5: (R_CAN, 0.14, [0.15, 0.1, 0.7])}

CUBE_OBJ = "".join(f"v {x} {y} {z}\n" for x in (-0.29, 0.29) for y in (-0.29, 0.29) for z in (-0.29, 0.29)) + (
    "f 1 3 4\nf 1 4 2\nf 5 6 8\nf 5 8 7\nf 1 2 6\nf 1 6 5\nf 3 7 8\nf 3 8 4\nf 1 5 7\nf 1 7 3\nf 2 4 8\nf 2 8 6\n")


def label_image(instances):
    mask = np.full((480, 640), 255, dtype=np.uint8)
    for i in instances:
        y0, y1, x0, x1 = BOXES[i]
        mask[y0:y1, x0:x1] = i
    return mask


def make_tree(root):
    """A NOCS tree: NOCS frames 0, 1 and 3 of scene_1 (2 is missing), and the detections."""
    scene = os.path.join(root, "real_test", "scene_1")
    gts = os.path.join(root, "gts", "real_test")
    models = os.path.join(root, "obj_models", "real_test")
    mrcnn = os.path.join(root, "mrcnn_results", "real_test")
    cass = os.path.join(root, "real_test_cass_seg", "scene_1")
    for d in (scene, gts, models, mrcnn, cass):
        os.makedirs(d)
    for name, size in MODELS.items():
        with open(os.path.join(models, name + ".obj"), "w") as f:
            f.write(CUBE_OBJ)
        np.savetxt(os.path.join(models, name + ".txt"), np.array(size))
    depth = np.full((480, 640), 900, dtype=np.uint16)
    depth[100:200, 50:120] = 800
    present = {0: [1, 2, 3, 5], 1: [1, 2, 3], 3: [2, 3, 5]}
    for index, instances in present.items():
        stem = os.path.join(scene, f"{index:04d}")
        conv.write_png(stem + "_depth.png", depth)
        mask = label_image(instances)
        if index == 1:
            # A colour mask: the ids are in the red channel (NOCS's loader reads that one).
            rgb = np.stack([mask, np.zeros_like(mask), np.full_like(mask, 7)], axis=2)
            Image.fromarray(rgb, "RGB").save(stem + "_mask.png")
        else:
            Image.fromarray(mask, "L").save(stem + "_mask.png")
        with open(stem + "_meta.txt", "w") as f:
            f.write(META)
        ids = [i for i in instances if i != 2]
        gt = {"gt_RTs": np.stack([rt(*POSES[i]) for i in ids])}
        if index == 0:
            gt["handle_visibility"] = np.array([1, 0, 1])
        if index == 3:
            gt["gt_RTs"] = gt["gt_RTs"][:1]  # one RT for two instances: does not fit
        with open(os.path.join(gts, f"results_real_test_scene_1_{index:04d}.pkl"), "wb") as f:
            pickle.dump(gt, f, protocol=2)
        # Mask R-CNN: the mug first, a bottle box slightly off, a background detection.
        masks = np.zeros((480, 640, 3), dtype=bool)
        masks[150:250, 300:420, 0] = True
        masks[102:198, 52:121, 1] = True
        masks[0:10, 0:10, 2] = True
        result = {
            "class_ids": np.array([6, 1, 0]),
            "rois": np.array([[150, 300, 250, 420], [102, 52, 198, 121], [0, 0, 10, 10]]),
            "scores": np.array([0.97, 0.9, 0.5]),
            "masks": masks,
        }
        if index != 3:
            with open(os.path.join(mrcnn, f"results_test_scene_1_{index:04d}.pkl"), "wb") as f:
                pickle.dump(result, f, protocol=2)
        # CASS: a segmentation image (its own labels) and boxes by instance id.
        seg = np.full((480, 640), 255, dtype=np.uint8)
        seg[150:250, 300:420] = 4
        seg[100:200, 50:120] = 9
        Image.fromarray(seg, "L").save(os.path.join(cass, f"{index:04d}_nocs_segmentation.png"))
        with open(os.path.join(cass, f"{index:04d}_nocs_bbox.txt"), "w") as f:
            f.write("3 150 250 300 420\n1 100 200 50 120\n5 0 4 0 4\n")
    return root


def read_grey_png(path):
    with Image.open(path) as im:
        return np.asarray(im)


class ConvertTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.root = make_tree(self.tmp.name)
        self.out = os.path.join(self.root, "icaps")

    def tearDown(self):
        self.tmp.cleanup()

    def convert(self, detections):
        report = conv.Report(stream=io.StringIO())
        written = conv.convert(self.root, self.out, detections, report=report)
        self.assertEqual(written, {"scene_1": 3})
        with open(os.path.join(self.out, "scene_1", "annotations.json")) as f:
            frames = json.load(f)
        with open(os.path.join(self.out, "dataset.json")) as f:
            info = json.load(f)
        return frames, info, report

    def test_ground_truth_follows_the_mask_order_of_the_gt_pickles(self):
        frames, info, report = self.convert("gt")
        self.assertEqual([f["frame"] for f in frames], [0, 1, 2])
        # NOCS index 2 is missing: frame 2 is NOCS's 3, a gap in the time stamps.
        self.assertEqual([f["timestamp_s"] for f in frames], [0.0, 1 / 30, 3 / 30])
        self.assertEqual(report.counts["scenes with missing frames"], 1)
        f0 = frames[0]
        # Instances 1, 3 and 5 (not the class-0 instance 2, not the absent mug 4), in that order.
        self.assertEqual([o["instance_id"] for o in f0["objects"]], [1, 3, 5])
        self.assertEqual([o["category"] for o in f0["objects"]], ["bottle", "mug", "can"])
        self.assertEqual([o["model"] for o in f0["objects"]], ["bottle_a_norm", "mug_b_norm", "can_d_norm"])
        for o in f0["objects"]:
            r, s, t = POSES[o["instance_id"]]
            self.assertAlmostEqual(o["pose"]["size_m"], s, places=12)
            np.testing.assert_allclose(o["pose"]["translation_m"], t, atol=1e-12)
            np.testing.assert_allclose(quat_to_matrix(o["pose"]["rotation_wxyz"]), r, atol=1e-9)
            self.assertGreaterEqual(o["pose"]["rotation_wxyz"][0], 0.0)
            unit = np.array(MODELS[o["model"]]) / np.linalg.norm(MODELS[o["model"]])
            np.testing.assert_allclose(o["extents_m"], unit * s, atol=1e-12)
            y0, y1, x0, x1 = BOXES[o["instance_id"]]
            self.assertEqual(o["visible_px"], (y1 - y0) * (x1 - x0))
            self.assertEqual(o["visible_fraction"], -1.0)
        # The colour mask of frame 1 is read by its red channel.
        self.assertEqual([o["instance_id"] for o in frames[1]["objects"]], [1, 3])
        # Frame 2: one RT for two instances; no ground truth rather than a wrong one.
        self.assertEqual(frames[2]["objects"], [])
        self.assertEqual(report.counts["frames whose gt_RTs do not fit the mask"], 1)
        # Oracle detections: the masks' extents, tracked by instance id.
        dets = f0["detections"]
        self.assertEqual([(d["det_id"], d.get("track_id", 0), d["category"]) for d in dets],
                         [(1, 1, "bottle"), (2, 3, "mug"), (3, 5, "can")])
        self.assertEqual(dets[0]["bbox_px"], [50.0, 100.0, 120.0, 200.0])
        # The scene lists each annotated instance once; models carry the mean scale and a mesh.
        self.assertEqual([(o["instance_id"], o["model"]) for o in info["scenes"][0]["objects"]],
                         [(1, "bottle_a_norm"), (3, "mug_b_norm"), (5, "can_d_norm")])
        bottle = next(m for m in info["models"] if m["name"] == "bottle_a_norm")
        self.assertAlmostEqual(bottle["size_m"], 0.21, places=9)
        self.assertEqual(bottle["mesh"], "models/bottle_a_norm.obj")
        self.assertTrue(os.path.isfile(os.path.join(self.out, bottle["mesh"])))
        # Our masks hold only the annotated instances; the meta lists exactly them.
        mask = read_grey_png(os.path.join(self.out, "scene_1", "0000_mask.png"))
        self.assertEqual(sorted(np.unique(mask).tolist()), [1, 3, 5, 255])
        with open(os.path.join(self.out, "scene_1", "0000_meta.txt")) as f:
            self.assertEqual(f.read(), "1 1 bottle_a_norm\n3 6 mug_b_norm\n5 4 can_d_norm\n")
        # The depth image is the NOCS file itself.
        src = os.path.join(self.root, "real_test", "scene_1", "0003_depth.png")
        with open(src, "rb") as a, open(os.path.join(self.out, "scene_1", "0002_depth.png"), "rb") as b:
            self.assertEqual(a.read(), b.read())

    def test_mask_rcnn_detections_are_associated_by_box(self):
        frames, _, report = self.convert("mrcnn:" + os.path.join(self.root, "mrcnn_results", "real_test"))
        dets = frames[0]["detections"]
        # The class-0 detection is dropped; the off bottle box still overlaps instance 1.
        self.assertEqual([(d["det_id"], d.get("track_id", 0), d["category"]) for d in dets], [(1, 3, "mug"), (2, 1, "bottle")])
        self.assertEqual(dets[0]["bbox_px"], [300.0, 150.0, 420.0, 250.0])
        self.assertEqual(dets[0]["score"], 0.97)
        det_mask = read_grey_png(os.path.join(self.out, "scene_1", "0000_det_mask.png"))
        self.assertEqual(int((det_mask == 1).sum()), 100 * 120)
        self.assertEqual(int((det_mask == 2).sum()), 96 * 69)
        self.assertEqual(int((det_mask == 255).sum()), 480 * 640 - 100 * 120 - 96 * 69)
        # NOCS frame 3 has no pickle: no detections, counted.
        self.assertEqual(frames[2]["detections"], [])
        self.assertEqual(report.counts["frames without a detection pickle"], 1)

    def test_cass_segmentation_is_taken_as_icaps_takes_it(self):
        frames, _, report = self.convert("cass:" + os.path.join(self.root, "real_test_cass_seg"))
        dets = frames[0]["detections"]
        self.assertEqual([(d["det_id"], d.get("track_id", 0), d["category"]) for d in dets], [(1, 3, "mug"), (2, 1, "bottle")])
        self.assertEqual(dets[1]["bbox_px"], [50.0, 100.0, 120.0, 200.0])
        det_mask = read_grey_png(os.path.join(self.out, "scene_1", "0000_det_mask.png"))
        self.assertEqual(int((det_mask == 1).sum()), 100 * 120)
        self.assertEqual(int((det_mask == 2).sum()), 100 * 70)
        # The can's box centre is on the background label: no detection.
        self.assertEqual(report.counts["CASS boxes without a mask"], 3)

    def test_bad_input_is_refused_with_the_file_named(self):
        os.remove(os.path.join(self.root, "obj_models", "real_test", "can_d_norm.txt"))
        with self.assertRaises(conv.ConversionError) as e:
            self.convert("gt")
        self.assertIn("can_d_norm.txt", str(e.exception))
        np.savetxt(os.path.join(self.root, "obj_models", "real_test", "can_d_norm.txt"), np.array(MODELS["can_d_norm"]))
        with open(os.path.join(self.root, "real_test", "scene_1", "0001_meta.txt"), "w") as f:
            f.write("1 bottle\n")
        with self.assertRaises(conv.ConversionError) as e:
            self.convert("gt")
        self.assertIn("0001_meta.txt: line 1", str(e.exception))
        with self.assertRaises(conv.ConversionError) as e:
            self.convert("mrcnn")
        self.assertIn("expected gt, mrcnn:DIR or cass:DIR", str(e.exception))
        # The command line says it in one line and exits 1.
        out = subprocess.run([sys.executable, os.path.join(HERE, "nocs_to_icaps.py"), "--nocs", self.root,
                              "--out", self.out], capture_output=True, text=True)
        self.assertEqual(out.returncode, 1)
        self.assertIn("error: ", out.stderr)

    def test_fixture_and_scoring(self):
        out = subprocess.run(
            [sys.executable, os.path.join(HERE, "nocs_to_icaps.py"), "--nocs", self.root, "--out", self.out,
             "--detections", "mrcnn:" + os.path.join(self.root, "mrcnn_results", "real_test"), "--copy"],
            capture_output=True, text=True, check=True,
        )
        self.assertIn("scene_1: 3 frames", out.stdout)
        if os.environ.get("UPDATE_FIXTURE"):
            shutil.rmtree(FIXTURE, ignore_errors=True)
            shutil.copytree(self.out, FIXTURE)
        self.assertEqual(tree_bytes(self.out), tree_bytes(FIXTURE))
        icaps = os.environ.get("ICAPS_BIN")
        if not icaps:
            self.skipTest("ICAPS_BIN not set: the converted dataset is not scored")
        oracle = os.path.join(self.root, "oracle.jsonl")
        subprocess.run([icaps, "oracle", "--dataset", self.out, "--out", oracle], check=True, capture_output=True)
        report = os.path.join(self.root, "report.json")
        subprocess.run([icaps, "eval", "--dataset", self.out, "--pred", oracle, "--json", report],
                       check=True, capture_output=True)
        with open(report) as f:
            overall = json.load(f)["overall"]
        # Its own ground truth scores perfectly on every annotated frame of every target.
        self.assertEqual((overall["frames"], overall["missing_frames"]), (5, 0))
        self.assertEqual(overall["pct_5deg_5cm"], 100.0)
        self.assertEqual(overall["pct_iou25_legacy"], 100.0)


def tree_bytes(root):
    """{relative path: bytes} of every file under root."""
    out = {}
    for d, _, files in os.walk(root):
        for name in files:
            path = os.path.join(d, name)
            with open(path, "rb") as f:
                out[os.path.relpath(path, root)] = f.read()
    return out


if __name__ == "__main__":
    unittest.main(verbosity=2)
