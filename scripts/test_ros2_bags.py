#!/usr/bin/env python3
"""Checks of the ROS 2 bags against independent tools (`rosbags`, `mcap-ros2-support`):

1. The committed test bags (tests/fixtures/ros2) are exactly what scripts/make_ros2_bags.py
   writes with those packages, so the Rust reader's tests read bags of other writers.
2. With ICAPS_BIN set (the icaps binary): a generated scene exported by `icaps export --format
   mcap` reads back with `rosbags` (its own MCAP reader and CDR decoder), every depth pixel equal
   to the dataset's PNG and every CameraInfo equal to the dataset's camera.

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


@unittest.skipUnless(os.environ.get("ICAPS_BIN"), "set ICAPS_BIN to the icaps binary")
class ExportedBag(unittest.TestCase):
    def test_an_exported_bag_reads_back_with_rosbags(self):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        icaps = os.environ["ICAPS_BIN"]
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            data = tmp / "smoke"
            subprocess.run(
                [icaps, "synth", "--suite", "smoke", "--frames", "3", "--out", str(data)],
                check=True,
                capture_output=True,
            )
            info = json.loads((data / "dataset.json").read_text())
            scene = info["scenes"][0]["name"]
            bag = tmp / "scene.mcap"
            subprocess.run(
                [icaps, "export", "--dataset", str(data), "--scene", scene, "--format", "mcap",
                 "--out", str(bag)],
                check=True,
                capture_output=True,
            )
            k = info["intrinsics"]
            typestore = get_typestore(Stores.ROS2_HUMBLE)
            images, cameras = [], []
            with AnyReader([bag], default_typestore=typestore) as reader:
                for conn, _, raw in reader.messages():
                    msg = reader.deserialize(raw, conn.msgtype)
                    (images if conn.msgtype.endswith("/Image") else cameras).append(msg)
            self.assertEqual(len(images), 3)
            self.assertEqual(len(cameras), 3)
            for i, img in enumerate(images):
                self.assertEqual((img.encoding, img.width, img.height), ("16UC1", k["width"], k["height"]))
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
