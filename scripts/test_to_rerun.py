#!/usr/bin/env python3
"""Tests of scripts/to_rerun.py: the PLY reader, back-projection, the prediction reader, and a
recording of a two-frame scene written end to end (needs rerun-sdk and Pillow).

    python3 scripts/test_to_rerun.py
"""
import json
import struct
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import to_rerun  # noqa: E402

K = {"fx": 500.0, "fy": 500.0, "cx": 2.0, "cy": 1.0, "width": 4, "height": 3}


def write_ply(path: Path, vertices, triangles, truncate: int = 0) -> None:
    header = ("ply\nformat binary_little_endian 1.0\ncomment written by icaps\n"
              f"element vertex {len(vertices)}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {len(triangles)}\n"
              "property list uchar uint vertex_indices\nend_header\n").encode()
    body = b"".join(struct.pack("<3f", *v) for v in vertices)
    body += b"".join(struct.pack("<B3I", 3, *t) for t in triangles)
    path.write_bytes(header + body[: len(body) - truncate])


class ToRerunTest(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = Path(self.tmp.name)

    def tearDown(self):
        self.tmp.cleanup()

    def test_ply_round_trip(self):
        v = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
        t = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
        write_ply(self.dir / "a.ply", v, t)
        vertices, triangles = to_rerun.read_ply(self.dir / "a.ply")
        np.testing.assert_array_equal(vertices, np.array(v, dtype=np.float32))
        np.testing.assert_array_equal(triangles, np.array(t, dtype=np.uint32))

    def test_truncated_ply_is_an_error_naming_the_file(self):
        write_ply(self.dir / "b.ply", [(0, 0, 0)] * 3, [(0, 1, 2)], truncate=5)
        with self.assertRaisesRegex(ValueError, "b.ply: truncated"):
            to_rerun.read_ply(self.dir / "b.ply")

    def test_backprojection_puts_the_principal_point_on_the_axis(self):
        depth = np.zeros((3, 4), dtype=np.uint16)
        depth[1, 2] = 800  # the principal point, 0.8 m
        depth[1, 3] = 1000  # one pixel right, 1 m
        points = to_rerun.backproject(depth, K, stride=1)
        np.testing.assert_allclose(points, [[0.0, 0.0, 0.8], [1.0 / 500.0, 0.0, 1.0]])

    def test_predictions_of_other_scenes_are_left_out_and_bad_lines_named(self):
        p = self.dir / "pred.jsonl"
        p.write_text('{"sequence":"s1","frame":3,"track_id":1}\n'
                     '{"sequence":"s2","frame":3,"track_id":1}\n')
        self.assertEqual(list(to_rerun.load_predictions(p, "s1")), [3])
        p.write_text('{"sequence":"s1"\n')
        with self.assertRaisesRegex(ValueError, "pred.jsonl:1"):
            to_rerun.load_predictions(p, "s1")

    def test_a_two_frame_scene_makes_a_recording(self):
        from PIL import Image

        root = self.dir / "data"
        (root / "scene_1").mkdir(parents=True)
        (root / "dataset.json").write_text(json.dumps({"intrinsics": K}))
        for f in range(2):
            depth = np.full((3, 4), 900 + f, dtype=np.uint16)
            Image.fromarray(depth).save(root / "scene_1" / f"{f:04d}_depth.png")
        shapes = self.dir / "pred_shapes"
        shapes.mkdir()
        write_ply(shapes / "scene_1_1.ply", [(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0)], [(0, 1, 2)])
        lines = []
        for f in range(2):
            p = {"sequence": "scene_1", "frame": f, "track_id": 1, "category": "mug",
                 "rotation_wxyz": [1, 0, 0, 0], "translation_m": [0, 0, 0.9],
                 "extents_m": [0.1, 0.1, 0.1], "size_m": 0.17}
            if f == 1:
                p["shape_ply"] = "pred_shapes/scene_1_1.ply"
            lines.append(json.dumps(p))
        (self.dir / "pred.jsonl").write_text("\n".join(lines) + "\n")
        out = self.dir / "scene_1.rrd"
        run = subprocess.run([sys.executable, str(Path(to_rerun.__file__)), "--dataset", str(root),
                              "--scene", "scene_1", "--pred", str(self.dir / "pred.jsonl"),
                              "--out", str(out)], capture_output=True, text=True)
        self.assertEqual(run.returncode, 0, run.stderr)
        self.assertIn("2 frames, 1 shapes", run.stdout)
        self.assertGreater(out.stat().st_size, 1000)
        missing = subprocess.run([sys.executable, str(Path(to_rerun.__file__)), "--dataset",
                                  str(root), "--scene", "scene_9", "--pred",
                                  str(self.dir / "pred.jsonl"), "--out", str(out)],
                                 capture_output=True, text=True)
        self.assertEqual(missing.returncode, 1)
        self.assertIn("no predictions for scene `scene_9`", missing.stderr)


if __name__ == "__main__":
    unittest.main()
