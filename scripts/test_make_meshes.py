#!/usr/bin/env python3
"""Tests of scripts/make_meshes.py: every object is a set of closed parts wound outward, in
metres, y up and a tabletop object's size; the fixtures in tests/fixtures/meshes are what the
script writes.

    python3 scripts/test_make_meshes.py
"""
import sys
import tempfile
import unittest
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_meshes  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def objects():
    for category, name, make, kwargs, *_ in make_meshes.FIXTURES:
        yield category, name, make(**kwargs)
    for category, name, make, kwargs in make_meshes.VARIETY:
        yield category, name, make(**kwargs)


class MakeMeshesTest(unittest.TestCase):
    def test_every_edge_has_exactly_one_opposite(self):
        for category, name, mesh in objects():
            edges = Counter()
            for a, b, c in mesh.f:
                for e in ((a, b), (b, c), (c, a)):
                    edges[e] += 1
            bad = [e for e, n in edges.items() if n != 1 or edges.get(e[::-1]) != 1]
            self.assertEqual(bad, [], f"{category}/{name}")

    def test_parts_enclose_positive_volume_at_a_tabletop_size(self):
        for category, name, mesh in objects():
            v = np.asarray(mesh.v)
            f = np.asarray(mesh.f)
            a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
            volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
            self.assertGreater(volume, 0.0, f"{category}/{name}")
            extent = v.max(0) - v.min(0)
            self.assertTrue(0.05 < np.linalg.norm(extent) < 0.8, f"{category}/{name}: {extent}")
            # Standing on y = 0 or centred about it, never below the table by more than a lens.
            self.assertGreater(v[:, 1].min(), -0.06, f"{category}/{name}")

    def test_the_laptop_lid_leans_back_and_up(self):
        mesh = make_meshes.laptop()
        lid = np.asarray(mesh.v[8:])
        self.assertGreater(lid[:, 1].max(), 0.15)  # the lid stands up ...
        self.assertLess(lid[:, 2].min(), -0.11)  # ... behind the hinge at z = -d/2

    def test_the_fixtures_are_what_the_script_writes(self):
        with tempfile.TemporaryDirectory() as tmp:
            sys.argv = ["make_meshes.py", tmp]
            make_meshes.main()
            for path in sorted(Path(tmp).rglob("*.*")):
                rel = path.relative_to(tmp)
                fixture = ROOT / "tests/fixtures/meshes" / rel
                self.assertEqual(path.read_bytes(), fixture.read_bytes(), str(rel))


if __name__ == "__main__":
    unittest.main()
