#!/usr/bin/env python3
"""Six everyday objects as mesh files, modelled here with numpy alone (not by icaps' generators):
the fixtures of `icaps synth --meshes` (tests/fixtures/meshes).

    python3 scripts/make_meshes.py OUT_DIR

Writes OUT_DIR/<category>/<name>.{obj,stl}: a flat tuna can (binary STL), a pump-head soap bottle
(OBJ), a deep thick-walled bowl (binary STL), a mug with a large handle (OBJ), a compact camera
(ASCII STL) and an open laptop (OBJ). Metres, y up, in the categories' canonical orientations
(mug handle on +x, camera lens along +z with the grip on -x, laptop hinge at -z). Each part is a
closed surface, wound counter-clockwise seen from outside; parts may overlap.
"""
import math
import struct
import sys
from pathlib import Path

import numpy as np

SEGMENTS = 40


class Mesh:
    def __init__(self):
        self.v = []
        self.f = []

    def add(self, vertices, faces):
        """Add one closed part, turning its faces outward (positive enclosed volume)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        a, b, c = (vertices[faces[:, k]] for k in range(3))
        volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
        if volume < 0:
            faces = faces[:, ::-1]
        base = len(self.v)
        self.v.extend(vertices.tolist())
        self.f.extend((faces + base).tolist())
        return self


def revolve(profile, segments=SEGMENTS):
    """A closed solid of revolution about y: `profile` is (r, y) from the axis back to the axis."""
    verts, faces, rings = [], [], []
    for r, y in profile:
        if r == 0.0:
            rings.append([len(verts)] * segments)
            verts.append((0.0, y, 0.0))
        else:
            ring = []
            for j in range(segments):
                t = 2 * math.pi * j / segments
                ring.append(len(verts))
                verts.append((r * math.cos(t), y, r * math.sin(t)))
            rings.append(ring)
    for i in range(len(rings) - 1):
        a, b = rings[i], rings[i + 1]
        for j in range(segments):
            k = (j + 1) % segments
            for tri in ((a[j], b[j], b[k]), (a[j], b[k], a[k])):
                if len(set(tri)) == 3:
                    faces.append(tri)
    return verts, faces


def closed_profile(outer, inner):
    """A shell's profile: up the outer wall from the axis, then down the inner wall to the axis."""
    return [(0.0, outer[0][1])] + outer + inner + [(0.0, inner[-1][1])]


def box(size, centre=(0, 0, 0), rotation=np.eye(3), pivot=(0, 0, 0)):
    sx, sy, sz = (s / 2 for s in size)
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    corners = corners + np.asarray(centre)
    corners = (corners - pivot) @ np.asarray(rotation).T + pivot
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    return corners, faces


def tube(path, radius, segments=16):
    """A closed tube of `radius` along the polyline `path` (3D points), capped at both ends."""
    path = np.asarray(path, dtype=np.float64)
    verts, faces, rings = [], [], []
    for i, p in enumerate(path):
        d = path[min(i + 1, len(path) - 1)] - path[max(i - 1, 0)]
        d /= np.linalg.norm(d)
        u = np.cross(d, [0.0, 0.0, 1.0])
        if np.linalg.norm(u) < 1e-6:
            u = np.cross(d, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(d, u)
        ring = []
        for j in range(segments):
            t = 2 * math.pi * j / segments
            ring.append(len(verts))
            verts.append(p + radius * (math.cos(t) * u + math.sin(t) * w))
        rings.append(ring)
    for a, b in zip(rings, rings[1:]):
        for j in range(segments):
            k = (j + 1) % segments
            faces += [(a[j], b[j], b[k]), (a[j], b[k], a[k])]
    for ring, p, flip in ((rings[0], path[0], False), (rings[-1], path[-1], True)):
        centre = len(verts)
        verts.append(p)
        for j in range(segments):
            k = (j + 1) % segments
            faces.append((centre, ring[k], ring[j]) if flip else (centre, ring[j], ring[k]))
    return verts, faces


def rot_x(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def can():
    r, h = 0.043, 0.035  # a tuna can: about 2.5 times wider than tall
    profile = [(0.0, 0.0), (r - 0.002, 0.0), (r, 0.002), (r, h - 0.002), (r - 0.002, h),
               (r - 0.004, h - 0.001), (0.0, h - 0.001)]
    return Mesh().add(*revolve(profile))


def bottle():
    rb, body, shoulder = 0.036, 0.13, 0.025
    profile = [(0.0, 0.0), (rb - 0.004, 0.0), (rb, 0.004), (rb, body)]
    for k in range(1, 6):
        t = k / 5
        profile.append((rb - (rb - 0.014) * math.sin(t * math.pi / 2), body + shoulder * t))
    top = body + shoulder
    profile += [(0.014, top + 0.012), (0.0, top + 0.012)]
    mesh = Mesh().add(*revolve(profile))
    # The pump: a collar, a stem and a head with a nozzle pointing along +x.
    collar = [(0.0, top + 0.008), (0.017, top + 0.008), (0.017, top + 0.024), (0.0, top + 0.024)]
    mesh.add(*revolve(collar))
    stem = [(0.0, top + 0.02), (0.005, top + 0.02), (0.005, top + 0.05), (0.0, top + 0.05)]
    mesh.add(*revolve(stem))
    mesh.add(*box((0.03, 0.016, 0.024), centre=(0.004, top + 0.058, 0.0)))
    mesh.add(*tube([(0.015, top + 0.061, 0.0), (0.03, top + 0.061, 0.0), (0.042, top + 0.056, 0.0)],
                   0.0045))
    return mesh


def bowl():
    ro, h, wall = 0.075, 0.085, 0.012  # deep, with a thick wall
    outer, inner = [], []
    for k in range(0, 9):
        t = k / 8
        outer.append((0.035 + (ro - 0.035) * math.sin(t * math.pi / 2), h * t))
    for k in range(8, -1, -1):
        t = k / 8
        inner.append((max(0.035 + (ro - 0.035) * math.sin(t * math.pi / 2) - wall, 0.0),
                      wall + (h - wall) * t))
    outer[0] = (0.035, 0.0)
    inner = [(r, y) for r, y in inner if r > 0.0]
    return Mesh().add(*revolve(closed_profile(outer, inner)))


def mug():
    r, h, wall = 0.042, 0.105, 0.005
    outer = [(r, 0.0), (r, h)]
    inner = [(r - wall, h), (r - wall, 0.008)]
    mesh = Mesh().add(*revolve(closed_profile(outer, inner)))
    # A large D handle on +x: 7.5 cm tall, reaching 3.6 cm out of the wall.
    path = []
    for k in range(0, 25):
        t = math.pi * (k / 24 - 0.5)
        path.append((r - 0.002 + 0.036 * math.cos(t), h / 2 + 0.0375 * math.sin(t), 0.0))
    return mesh.add(*tube(path, 0.006))


def camera():
    mesh = Mesh().add(*box((0.11, 0.065, 0.04)))
    lens = [(0.0, 0.0), (0.028, 0.0), (0.028, 0.03), (0.024, 0.03), (0.024, 0.045),
            (0.0, 0.045)]
    v, f = revolve(lens)
    v = np.asarray(v) @ rot_x(math.pi / 2).T + [0.012, 0.0, 0.019]  # y axis onto +z
    mesh.add(v, f)
    mesh.add(*box((0.025, 0.055, 0.02), centre=(-0.04, -0.002, 0.025)))  # the grip, on -x
    mesh.add(*box((0.03, 0.012, 0.025), centre=(0.02, 0.037, 0.0)))  # a flash housing
    return mesh


def laptop():
    w, d, t = 0.32, 0.22, 0.018
    mesh = Mesh().add(*box((w, t, d), centre=(0, t / 2, 0)))
    # The lid lies on the base and turns about the hinge line (y = t, z = -d/2) by 110 degrees.
    pivot = np.array([0.0, t, -d / 2])
    lid = box((w, 0.008, d), centre=(0, t + 0.004, 0), rotation=rot_x(math.radians(-110)),
              pivot=pivot)
    return mesh.add(*lid)


def write_obj(mesh, path):
    with open(path, "w") as out:
        out.write("# scripts/make_meshes.py\n")
        for x, y, z in mesh.v:
            out.write(f"v {x:.6f} {y:.6f} {z:.6f}\n")
        for a, b, c in mesh.f:
            out.write(f"f {a + 1} {b + 1} {c + 1}\n")


def facets(mesh):
    v = np.asarray(mesh.v)
    for a, b, c in mesh.f:
        n = np.cross(v[b] - v[a], v[c] - v[a])
        n = n / (np.linalg.norm(n) or 1.0)
        yield n, v[a], v[b], v[c]


def write_stl_binary(mesh, path):
    with open(path, "wb") as out:
        out.write(b"scripts/make_meshes.py".ljust(80, b" "))
        out.write(struct.pack("<I", len(mesh.f)))
        for n, a, b, c in facets(mesh):
            out.write(struct.pack("<12fH", *n, *a, *b, *c, 0))


def write_stl_ascii(mesh, path):
    with open(path, "w") as out:
        out.write("solid make_meshes\n")
        for n, a, b, c in facets(mesh):
            out.write(f"facet normal {n[0]:.6f} {n[1]:.6f} {n[2]:.6f}\n outer loop\n")
            for p in (a, b, c):
                out.write(f"  vertex {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}\n")
            out.write(" endloop\nendfacet\n")
        out.write("endsolid make_meshes\n")


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/meshes")
    items = [("can", "tuna", can, write_stl_binary, "stl"),
             ("bottle", "soap_pump", bottle, write_obj, "obj"),
             ("bowl", "deep_thick", bowl, write_stl_binary, "stl"),
             ("mug", "big_handle", mug, write_obj, "obj"),
             ("camera", "compact", camera, write_stl_ascii, "stl"),
             ("laptop", "open_110", laptop, write_obj, "obj")]
    for category, name, make, write, ext in items:
        (out / category).mkdir(parents=True, exist_ok=True)
        mesh = make()
        write(mesh, out / category / f"{name}.{ext}")
        print(f"{category}/{name}.{ext}: {len(mesh.v)} vertices, {len(mesh.f)} triangles")


if __name__ == "__main__":
    main()
