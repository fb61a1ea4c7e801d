#!/usr/bin/env python3
"""Six everyday objects as mesh files, modelled here with numpy alone (not by icaps' generators):
the fixtures of `icaps synth --meshes` (tests/fixtures/meshes).

    python3 scripts/make_meshes.py OUT_DIR [--variety]

Writes OUT_DIR/<category>/<name>.{obj,stl}: a flat tuna can (binary STL), a pump-head soap bottle
(OBJ), a deep thick-walled bowl (binary STL), a mug with a large handle (OBJ), a compact camera
(ASCII STL) and an open laptop (OBJ). Metres, y up, in the categories' canonical orientations
(mug handle on +x, camera lens along +z with the grip on -x, laptop hinge at -z). Each part is a
closed surface, wound counter-clockwise seen from outside; parts may overlap. `--variety` adds two
more objects per category (a tall energy-drink can and a paint tin, a trigger spray and a squat
capped bottle, a shallow and a small bowl, a small-handled and a tall mug, a DSLR and an action
camera, an ultrabook at 95 degrees and a wide laptop at 125), as OBJ.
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


def can(r=0.043, h=0.035):
    """A can with rolled rims; the default is a tuna can, about 2.5 times wider than tall."""
    profile = [(0.0, 0.0), (r - 0.002, 0.0), (r, 0.002), (r, h - 0.002), (r - 0.002, h),
               (r - 0.004, h - 0.001), (0.0, h - 0.001)]
    return Mesh().add(*revolve(profile))


def bottle(rb=0.036, body=0.13, shoulder=0.025, head="pump"):
    """A bottle with a pump (default), a trigger spray or a screw cap."""
    profile = [(0.0, 0.0), (rb - 0.004, 0.0), (rb, 0.004), (rb, body)]
    for k in range(1, 6):
        t = k / 5
        profile.append((rb - (rb - 0.014) * math.sin(t * math.pi / 2), body + shoulder * t))
    top = body + shoulder
    profile += [(0.014, top + 0.012), (0.0, top + 0.012)]
    mesh = Mesh().add(*revolve(profile))
    collar = [(0.0, top + 0.008), (0.017, top + 0.008), (0.017, top + 0.024), (0.0, top + 0.024)]
    mesh.add(*revolve(collar))
    if head == "cap":
        return mesh
    if head == "spray":
        # A trigger sprayer: a block head with a nozzle on +x and a trigger hanging below it.
        mesh.add(*box((0.05, 0.03, 0.026), centre=(0.012, top + 0.04, 0.0)))
        mesh.add(*box((0.01, 0.035, 0.012), centre=(0.03, top + 0.012, 0.0)))
        return mesh
    # The pump: a stem and a head with a nozzle pointing along +x.
    stem = [(0.0, top + 0.02), (0.005, top + 0.02), (0.005, top + 0.05), (0.0, top + 0.05)]
    mesh.add(*revolve(stem))
    mesh.add(*box((0.03, 0.016, 0.024), centre=(0.004, top + 0.058, 0.0)))
    mesh.add(*tube([(0.015, top + 0.061, 0.0), (0.03, top + 0.061, 0.0), (0.042, top + 0.056, 0.0)],
                   0.0045))
    return mesh


def bowl(ro=0.075, h=0.085, wall=0.012):
    """A bowl of revolution; the default is deep with a thick wall."""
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


def mug(r=0.042, h=0.105, wall=0.005, reach=0.036, half_height=0.0375):
    """A mug with a D handle on +x reaching `reach` out of the wall; the default handle is large."""
    outer = [(r, 0.0), (r, h)]
    inner = [(r - wall, h), (r - wall, 0.008)]
    mesh = Mesh().add(*revolve(closed_profile(outer, inner)))
    path = []
    for k in range(0, 25):
        t = math.pi * (k / 24 - 0.5)
        path.append((r - 0.002 + reach * math.cos(t), h / 2 + half_height * math.sin(t), 0.0))
    return mesh.add(*tube(path, 0.006))


def camera(w=0.11, h=0.065, d=0.04, lens_r=0.028, lens_len=0.045):
    """A body with a lens along +z, a grip on -x and a flash housing on top."""
    mesh = Mesh().add(*box((w, h, d)))
    lens = [(0.0, 0.0), (lens_r, 0.0), (lens_r, 0.66 * lens_len), (0.85 * lens_r, 0.66 * lens_len),
            (0.85 * lens_r, lens_len), (0.0, lens_len)]
    v, f = revolve(lens)
    v = np.asarray(v) @ rot_x(math.pi / 2).T + [0.11 * w, 0.0, d / 2 - 0.001]  # y axis onto +z
    mesh.add(v, f)
    mesh.add(*box((0.025, 0.85 * h, 0.02), centre=(-0.36 * w, -0.002, d / 2 + 0.005)))  # grip
    mesh.add(*box((0.03, 0.012, 0.025), centre=(0.18 * w, h / 2 + 0.0045, 0.0)))  # flash
    return mesh


def laptop(w=0.32, d=0.22, t=0.018, angle_deg=110.0):
    """A base and a lid hinged at the back (-z); the lid opened by `angle_deg`."""
    mesh = Mesh().add(*box((w, t, d), centre=(0, t / 2, 0)))
    # The lid lies on the base and turns about the hinge line (y = t, z = -d/2).
    pivot = np.array([0.0, t, -d / 2])
    lid = box((w, 0.008, d), centre=(0, t + 0.004, 0), rotation=rot_x(math.radians(-angle_deg)),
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


# The fixtures (tests/fixtures/meshes): one object per category, in three file formats.
FIXTURES = [("can", "tuna", can, {}, write_stl_binary, "stl"),
            ("bottle", "soap_pump", bottle, {}, write_obj, "obj"),
            ("bowl", "deep_thick", bowl, {}, write_stl_binary, "stl"),
            ("mug", "big_handle", mug, {}, write_obj, "obj"),
            ("camera", "compact", camera, {}, write_stl_ascii, "stl"),
            ("laptop", "open_110", laptop, {}, write_obj, "obj")]

# With --variety, two more of each: everyday proportions the generators' ranges may not reach.
VARIETY = [("can", "tall_energy", can, dict(r=0.027, h=0.155)),
           ("can", "paint_tin", can, dict(r=0.055, h=0.075)),
           ("bottle", "trigger_spray", bottle, dict(rb=0.042, body=0.15, shoulder=0.03,
                                                   head="spray")),
           ("bottle", "squat_capped", bottle, dict(rb=0.045, body=0.09, shoulder=0.02,
                                                  head="cap")),
           ("bowl", "shallow_wide", bowl, dict(ro=0.1, h=0.045, wall=0.006)),
           ("bowl", "small_cereal", bowl, dict(ro=0.07, h=0.06, wall=0.008)),
           ("mug", "small_handle", mug, dict(r=0.04, h=0.095, wall=0.004, reach=0.02,
                                            half_height=0.025)),
           ("mug", "tall_latte", mug, dict(r=0.038, h=0.14, wall=0.005, reach=0.03,
                                          half_height=0.045)),
           ("camera", "dslr", camera, dict(w=0.14, h=0.1, d=0.075, lens_r=0.036, lens_len=0.08)),
           ("camera", "action_cam", camera, dict(w=0.065, h=0.045, d=0.035, lens_r=0.012,
                                                lens_len=0.012)),
           ("laptop", "ultrabook_95", laptop, dict(w=0.3, d=0.2, t=0.012, angle_deg=95.0)),
           ("laptop", "wide_125", laptop, dict(w=0.38, d=0.26, t=0.024, angle_deg=125.0))]


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    out = Path(args[0] if args else "tests/fixtures/meshes")
    items = list(FIXTURES)
    if "--variety" in sys.argv:
        items += [(c, n, make, kw, write_obj, "obj") for c, n, make, kw in VARIETY]
    for category, name, make, kwargs, write, ext in items:
        (out / category).mkdir(parents=True, exist_ok=True)
        mesh = make(**kwargs)
        write(mesh, out / category / f"{name}.{ext}")
        print(f"{category}/{name}.{ext}: {len(mesh.v)} vertices, {len(mesh.f)} triangles")


if __name__ == "__main__":
    main()
