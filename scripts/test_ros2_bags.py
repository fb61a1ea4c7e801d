#!/usr/bin/env python3
"""Checks of the ROS 2 bags against independent tools (`rosbags`, `mcap-ros2-support`):

1. The committed test bags (tests/fixtures/ros2) are exactly what scripts/make_ros2_bags.py
   writes with those packages, so the Rust reader's tests read bags of other writers.
2. With ICAPS_BIN set (the icaps binary): a generated scene exported by `icaps export --format
   mcap` reads back with `rosbags` (its own MCAP reader and CDR decoder), every depth pixel equal
   to the dataset's PNG and every CameraInfo equal to the dataset's camera; and that bag tracked
   with `--sink mcap:FILE` gives a bag whose every message (`vision_msgs/Detection3DArray`,
   `tf2_msgs/TFMessage`, `geometry_msgs/PoseStamped`) decodes with `rosbags` from the bag's own
   schemas to the poses, sizes and classes of the prediction file, under the names asked for.

    python3 scripts/test_ros2_bags.py           (CI: ICAPS_BIN=target/debug/icaps)
"""

import json
import os
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).parent))
import make_ros2_bags  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures" / "ros2"


class CommittedBags(unittest.TestCase):
    def test_fixtures_are_what_the_independent_writers_write(self):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            sys.argv = ["make_ros2_bags.py", str(out)]
            self.assertEqual(make_ros2_bags.main(), 0)
            made = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
            committed = sorted(p.relative_to(FIXTURES) for p in FIXTURES.rglob("*") if p.is_file())
            self.assertEqual(made, committed)
            for rel in made:
                self.assertEqual(
                    (out / rel).read_bytes(), (FIXTURES / rel).read_bytes(), f"{rel} differs"
                )


def read_bag(path):
    """Every message of a bag, decoded by rosbags from the bag's own schemas: (topic, type,
    message) in log order."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        return [(c.topic, c.msgtype, reader.deserialize(raw, c.msgtype))
                for c, _, raw in reader.messages()]


@unittest.skipUnless(os.environ.get("ICAPS_BIN"), "set ICAPS_BIN to the icaps binary")
class ExportedBag(unittest.TestCase):
    def icaps(self, *args):
        return subprocess.run([os.environ["ICAPS_BIN"], *args], check=True, capture_output=True,
                              text=True).stdout

    def test_an_exported_bag_reads_back_and_its_tracking_bag_decodes(self):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            data = tmp / "smoke"
            self.icaps("synth", "--suite", "smoke", "--frames", "3", "--out", str(data))
            info = json.loads((data / "dataset.json").read_text())
            scene = next(s["name"] for s in info["scenes"]
                         if any(o["target"] and o["category"] == "can" for o in s["objects"]))
            bag = tmp / "scene.mcap"
            self.icaps("export", "--dataset", str(data), "--scene", scene, "--format", "mcap",
                       "--out", str(bag))
            k = info["intrinsics"]
            images, cameras = [], []
            for _, msgtype, msg in read_bag(bag):
                (images if msgtype.endswith("/Image") else cameras).append(msg)
            self.check_depth(data, scene, k, images, cameras)

            dets = tmp / "detections.jsonl"
            self.icaps("export", "--dataset", str(data), "--scene", scene, "--format",
                       "detections", "--out", str(dets))
            out = tmp / "out"
            self.icaps("track", "--source", f"mcap:{bag}", "--detections", str(dets),
                       "--categories", "can", "--out", str(out / "predictions.jsonl"),
                       "--sink", f"mcap:{out / 'ros.mcap'}", "--ros-namespace", "/robot1",
                       "--ros-frame-id", "head_camera_depth_optical_frame")
            self.check_tracking_bag(out)

    def check_tracking_bag(self, out):
        preds = [json.loads(line) for line in (out / "predictions.jsonl").read_text().splitlines()]
        self.assertEqual(len(preds), 3)
        by_topic = {}
        for topic, msgtype, msg in read_bag(out / "ros.mcap"):
            by_topic.setdefault((topic, msgtype), []).append(msg)
        track = f"can_{preds[0]['track_id']}"
        self.assertEqual(sorted(by_topic), [
            (f"/robot1/icaps/{track}/pose", "geometry_msgs/msg/PoseStamped"),
            ("/robot1/icaps/detections", "vision_msgs/msg/Detection3DArray"),
            ("/robot1/tf", "tf2_msgs/msg/TFMessage"),
        ])
        poses = by_topic[(f"/robot1/icaps/{track}/pose", "geometry_msgs/msg/PoseStamped")]
        arrays = by_topic[("/robot1/icaps/detections", "vision_msgs/msg/Detection3DArray")]
        tfs = by_topic[("/robot1/tf", "tf2_msgs/msg/TFMessage")]
        for p, pose, array, tf in zip(preds, poses, arrays, tfs, strict=True):
            w, x, y, z = p["rotation_wxyz"]
            t = p["translation_m"]
            for header in [pose.header, array.header, tf.transforms[0].header]:
                self.assertEqual(header.frame_id, "head_camera_depth_optical_frame")
            self.assertEqual(pose.header.stamp, array.header.stamp)
            q = pose.pose.orientation
            np.testing.assert_allclose([q.x, q.y, q.z, q.w], [x, y, z, w], rtol=1e-6)
            pos = pose.pose.position
            np.testing.assert_allclose([pos.x, pos.y, pos.z], t, rtol=1e-6)
            (det,) = array.detections
            self.assertEqual(det.id, track)
            self.assertEqual(det.results[0].hypothesis.class_id, "can")
            self.assertTrue(0.0 <= det.results[0].hypothesis.score <= 1.0)
            size = det.bbox.size
            np.testing.assert_allclose([size.x, size.y, size.z], p["extents_m"], rtol=1e-6)
            c = det.bbox.center.position
            np.testing.assert_allclose([c.x, c.y, c.z], t, rtol=1e-6)
            (transform,) = tf.transforms
            self.assertEqual(transform.child_frame_id, f"icaps/{track}")
            v = transform.transform.translation
            np.testing.assert_allclose([v.x, v.y, v.z], t, rtol=1e-6)

    def check_depth(self, data, scene, k, images, cameras):
        self.assertEqual(len(images), 3)
        self.assertEqual(len(cameras), 3)
        for i, img in enumerate(images):
            self.assertEqual((img.encoding, img.width, img.height),
                             ("16UC1", k["width"], k["height"]))
            depth = np.frombuffer(img.data, dtype="<u2").reshape(img.height, img.width)
            png = np.array(Image.open(data / scene / f"{i:04d}_depth.png"))
            np.testing.assert_array_equal(depth, png)
        for cam in cameras:
            # The camera is kept in f32: equal to its decimal text to f32 precision.
            expected = [k["fx"], 0.0, k["cx"], 0.0, k["fy"], k["cy"], 0.0, 0.0, 1.0]
            np.testing.assert_allclose(cam.k, expected, rtol=1e-6)
            self.assertEqual(cam.distortion_model, "plumb_bob")


if __name__ == "__main__":
    unittest.main()
