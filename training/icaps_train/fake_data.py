"""A small dataset in the exact ``icaps datagen`` format, made from analytic shapes.

Used by the smoke test and for development until (or besides) the Rust datagen. The instances
are "mugs" (a cylinder with a block handle) of random proportions, with analytic signed
distances, scaled to a unit box diagonal in the NOCS canonical frame (centred, y up); boxes,
cylinders and capsules are available as primitives. Depth is rendered by sphere tracing in
numpy with a pinhole camera looking down +z (OpenCV convention), the object on the optical axis
so the camera-from-object rotation is the allocentric one.

Run ``python -m icaps_train.fake_data --out DIR`` (``--help`` for the sizes).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .geometry import (axis_angle_to_matrix, farthest_point_sampling, quat_to_matrix,
                       random_quaternions)

# Camera: the crop spans CROP_WIDTH canonical units at the object-centre depth CAMERA_DISTANCE.
CAMERA_DISTANCE = 3.0
CROP_WIDTH = 1.0
TRACE_ITERATIONS = 64
HIT_EPS = 1e-3

LABEL_NONE, LABEL_OBJECT, LABEL_OCCLUDER, LABEL_PLANE = 0, 1, 2, 3


def _box_sdf(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor,
             half: tuple[float, float, float]) -> torch.Tensor:
    qx, qy, qz = x.abs() - half[0], y.abs() - half[1], z.abs() - half[2]
    outside = torch.sqrt(qx.clamp_min(0) ** 2 + qy.clamp_min(0) ** 2 + qz.clamp_min(0) ** 2)
    return outside + torch.maximum(torch.maximum(qx, qy), qz).clamp_max(0)


def _cylinder_sdf(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, radius: float,
                  half: float) -> torch.Tensor:
    dr = torch.sqrt(x * x + z * z) - radius
    dy = y.abs() - half
    outside = torch.sqrt(dr.clamp_min(0) ** 2 + dy.clamp_min(0) ** 2)
    return outside + torch.maximum(dr, dy).clamp_max(0)


def _box_surface(n: int, half: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    # Faces normal to axis a have area 4 h_b h_c; two of each.
    areas = np.array([half[1] * half[2], half[0] * half[2], half[0] * half[1]])
    axis = rng.choice(3, size=n, p=areas / areas.sum())
    pts = rng.uniform(-1.0, 1.0, (n, 3)) * half
    pts[np.arange(n), axis] = rng.choice([-1.0, 1.0], size=n) * half[axis]
    return pts


def _cylinder_surface(n: int, radius: float, half: float, rng: np.random.Generator) -> np.ndarray:
    side, cap = 2 * np.pi * radius * 2 * half, np.pi * radius**2
    on_side = rng.uniform(size=n) < side / (side + 2 * cap)
    theta = rng.uniform(0, 2 * np.pi, n)
    r = np.where(on_side, radius, radius * np.sqrt(rng.uniform(size=n)))
    y = np.where(on_side, rng.uniform(-half, half, n), rng.choice([-half, half], n))
    return np.stack([r * np.cos(theta), y, r * np.sin(theta)], 1)


@dataclass(frozen=True)
class Shape:
    """A closed analytic solid in the canonical frame (centred box, y up, box diagonal 1).

    ``kind`` and ``params``:

    * "box": half extents x, y, z;
    * "cylinder": radius, half height (axis y);
    * "capsule": radius, half length of the axis segment (axis y);
    * "mug": radius, half height, handle reach, handle thickness, handle half height: a
      cylinder with a solid block handle on its +x side, shifted by -reach/2 in x so that the
      box is centred. Not symmetric, so every rotation is observable.
    """

    kind: str
    params: tuple[float, ...]

    def _mug_parts(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Centre of the body and (centre x, half extent x, half extent z) of the handle."""
        radius, _, reach, thick, _ = self.params
        body_x = -reach / 2
        handle_cx = body_x + radius + (reach - thick) / 2
        return (body_x, 0.0, 0.0), (handle_cx, (reach + thick) / 2, thick / 2)

    def sdf(self, p: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """Signed distance at points ``[..., 3]`` (negative inside); numpy in, numpy out.

        Exact for the primitives; for "mug" the minimum of the two parts' distances, exact
        outside the union and a lower bound of the depth inside it.
        """
        if isinstance(p, np.ndarray):
            return self.sdf(torch.from_numpy(p)).numpy()
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        if self.kind == "box":
            return _box_sdf(x, y, z, self.params)
        if self.kind == "cylinder":
            return _cylinder_sdf(x, y, z, *self.params)
        if self.kind == "capsule":
            radius, half = self.params
            dy = y - y.clamp(-half, half)
            return torch.sqrt(x * x + dy * dy + z * z) - radius
        if self.kind == "mug":
            radius, half, _, _, handle_half = self.params
            (bx, _, _), (hx, hex_, hez) = self._mug_parts()
            body = _cylinder_sdf(x - bx, y, z, radius, half)
            return torch.minimum(body, _box_sdf(x - hx, y, z, (hex_, handle_half, hez)))
        raise ValueError(f"unknown shape kind {self.kind}")

    def sample_surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniform by area on the surface, ``[n, 3]`` float32."""
        if self.kind == "box":
            return _box_surface(n, np.asarray(self.params), rng).astype(np.float32)
        if self.kind == "cylinder":
            return _cylinder_surface(n, *self.params, rng).astype(np.float32)
        if self.kind == "capsule":
            radius, half = self.params
            side, caps = 2 * np.pi * radius * 2 * half, 4 * np.pi * radius**2
            on_side = rng.uniform(size=n) < side / (side + caps)
            theta = rng.uniform(0, 2 * np.pi, n)
            sphere = rng.standard_normal((n, 3))
            sphere *= radius / np.linalg.norm(sphere, axis=1, keepdims=True)
            sphere[:, 1] += np.sign(sphere[:, 1]) * half
            ring = np.stack([radius * np.cos(theta), rng.uniform(-half, half, n),
                             radius * np.sin(theta)], 1)
            return np.where(on_side[:, None], ring, sphere).astype(np.float32)
        if self.kind == "mug":
            # Both parts' full surfaces by area, then drop what lies inside the other part.
            radius, half, _, _, handle_half = self.params
            (bx, _, _), (hx, hex_, hez) = self._mug_parts()
            handle = np.array([hex_, handle_half, hez])
            side = 2 * np.pi * radius * 2 * half + 2 * np.pi * radius**2
            block = 8 * (handle[1] * handle[2] + handle[0] * handle[2] + handle[0] * handle[1])
            out = np.zeros((0, 3))
            while out.shape[0] < n:
                m = 2 * n
                on_body = rng.uniform(size=m) < side / (side + block)
                body_pts = _cylinder_surface(m, radius, half, rng) + [bx, 0.0, 0.0]
                handle_pts = _box_surface(m, handle, rng) + [hx, 0.0, 0.0]
                pts = np.where(on_body[:, None], body_pts, handle_pts)
                t = torch.from_numpy(pts)
                in_body = _cylinder_sdf(t[:, 0] - bx, t[:, 1], t[:, 2], radius, half) < -1e-9
                in_handle = _box_sdf(t[:, 0] - hx, t[:, 1], t[:, 2], tuple(handle)) < -1e-9
                keep = torch.where(torch.from_numpy(on_body), ~in_handle, ~in_body).numpy()
                out = np.concatenate([out, pts[keep]])
            return out[:n].astype(np.float32)
        raise ValueError(f"unknown shape kind {self.kind}")


def unit_mug(radius: float, half_height: float, reach: float, thickness: float,
             handle_half_height: float) -> Shape:
    """A mug with the given proportions, scaled to a unit box diagonal."""
    extent = np.array([2 * radius + reach, 2 * half_height, 2 * radius])
    k = 1.0 / np.linalg.norm(extent)
    return Shape("mug", tuple(float(v * k) for v in
                              (radius, half_height, reach, thickness, handle_half_height)))


def random_shape(rng: np.random.Generator) -> Shape:
    """A random instance of the fake category (a mug of random proportions), unit diagonal."""
    radius = rng.uniform(0.25, 0.45)
    half = rng.uniform(0.25, 0.55)
    reach = rng.uniform(0.12, 0.25)
    thickness = rng.uniform(0.05, min(0.1, reach))
    return unit_mug(radius, half, reach, thickness, rng.uniform(0.4, 0.8) * half)


# The category's canonical instance: every auto-encoder target shows it.
CANONICAL_SHAPE = unit_mug(0.35, 0.4, 0.18, 0.08, 0.26)


def camera_rays(crop_px: int) -> np.ndarray:
    """Unit ray directions ``[H*W, 3]`` of the crop camera (pixel centres at integer (u, v))."""
    focal = crop_px * CAMERA_DISTANCE / CROP_WIDTH
    centre = (crop_px - 1) / 2.0
    v, u = np.mgrid[0:crop_px, 0:crop_px].astype(np.float64)
    d = np.stack([(u - centre) / focal, (v - centre) / focal, np.ones_like(u)], -1).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass
class Clutter:
    """Per-crop clutter: an optional plane behind and an optional sphere in front (camera frame)."""

    plane_normal: np.ndarray  # [B, 3] unit, pointing at the camera; zero row = no plane
    plane_offset: np.ndarray  # [B]  plane: n.p + offset = 0
    sphere_centre: np.ndarray  # [B, 3]
    sphere_radius: np.ndarray  # [B]; 0 = no sphere


def _scene_sdf(p: torch.Tensor, shape: Shape, rot: torch.Tensor, trans: torch.Tensor,
               clutter: dict[str, torch.Tensor] | None) -> list[torch.Tensor]:
    """Distances of the scene components (object, sphere, plane) at camera points ``[B, R, 3]``."""
    dists = [shape.sdf(torch.bmm(p - trans[:, None, :], rot))]  # object-frame rows: R^T (p - t)
    if clutter is not None:
        sphere = (p - clutter["sphere_centre"][:, None]).norm(dim=-1) - clutter["sphere_radius"]
        dists.append(torch.where(clutter["sphere_radius"] > 0, sphere, torch.inf))
        plane = torch.bmm(p, clutter["plane_normal"][:, :, None])[..., 0] + clutter["plane_offset"]
        dists.append(torch.where(clutter["has_plane"], plane, torch.inf))
    return dists


def render(shape: Shape, rot: np.ndarray, trans: np.ndarray, crop_px: int,
           clutter: Clutter | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sphere-trace a batch of crops.

    ``rot`` ``[B, 3, 3]`` and ``trans`` ``[B, 3]`` are camera_from_object. Returns the depth
    (camera z, canonical units, 0 where nothing was hit) ``[B, H, W]``, the label of what was hit
    (``LABEL_*``) ``[B, H, W]`` and the camera-frame hit points ``[B, H*W, 3]``.
    """
    f32 = torch.float32
    rays = torch.as_tensor(camera_rays(crop_px), dtype=f32)
    rot_t = torch.as_tensor(rot, dtype=f32)
    trans_t = torch.as_tensor(trans, dtype=f32)
    b = rot_t.shape[0]
    extra = None
    if clutter is not None:
        extra = {
            "plane_normal": torch.as_tensor(clutter.plane_normal, dtype=f32),
            "plane_offset": torch.as_tensor(clutter.plane_offset, dtype=f32)[:, None],
            "has_plane": torch.as_tensor(np.abs(clutter.plane_normal).sum(1) > 0)[:, None],
            "sphere_centre": torch.as_tensor(clutter.sphere_centre, dtype=f32),
            "sphere_radius": torch.as_tensor(clutter.sphere_radius, dtype=f32)[:, None],
        }
    t = torch.full((b, rays.shape[0]), CAMERA_DISTANCE - 1.5)
    t_max = CAMERA_DISTANCE + 3.0
    with torch.no_grad():
        for i in range(TRACE_ITERATIONS):
            parts = _scene_sdf(t[..., None] * rays, shape, rot_t, trans_t, extra)
            d = parts[0]
            for other in parts[1:]:
                d = torch.minimum(d, other)
            t = (t + d).clamp_max(t_max)
            if i % 8 == 7 and bool(((d.abs() < 0.1 * HIT_EPS) | (t >= t_max)).all()):
                break  # every ray has converged onto a surface or left the scene
        pts = t[..., None] * rays
        d, label = torch.stack(_scene_sdf(pts, shape, rot_t, trans_t, extra), 0).min(0)
    hit = (d.abs() < HIT_EPS) & (t < t_max)
    depth = torch.where(hit, pts[..., 2], 0.0).numpy().astype(np.float64)
    label = torch.where(hit, label + 1, LABEL_NONE).numpy()
    shape_hw = (b, crop_px, crop_px)
    return depth.reshape(shape_hw), label.reshape(shape_hw), pts.numpy().astype(np.float64)


def normalise_depth(depth: np.ndarray, z: np.ndarray, size: float, missing: float) -> np.ndarray:
    """``clamp((d - z)/s + 0.5, 0, 1)`` x255 as uint8; pixels with depth 0 get ``missing``."""
    value = np.clip((depth - z[:, None, None]) / size + 0.5, 0.0, 1.0)
    value = np.where(depth > 0, value, missing)
    return np.round(value * 255.0).astype(np.uint8)


def _random_clutter(b: int, rng: np.random.Generator) -> Clutter:
    normal = np.zeros((b, 3))
    has_plane = rng.uniform(size=b) < 0.7
    tilt = rng.normal(0.0, 0.4, (b, 2))
    n = np.concatenate([tilt, -np.ones((b, 1))], 1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    normal[has_plane] = n[has_plane]
    behind = CAMERA_DISTANCE + rng.uniform(0.25, 0.9, b)
    offset = -np.einsum("bj,bj->b", normal, np.stack([np.zeros(b), np.zeros(b), behind], 1))
    has_sphere = rng.uniform(size=b) < 0.4
    angle = rng.uniform(0, 2 * np.pi, b)
    centre = np.stack([0.45 * np.cos(angle), 0.45 * np.sin(angle),
                       CAMERA_DISTANCE - rng.uniform(0.2, 0.5, b)], 1)
    radius = np.where(has_sphere, rng.uniform(0.1, 0.25, b), 0.0)
    return Clutter(normal, offset, centre, radius)


def render_ae_crops(shapes: list[Shape], count: int, crop_px: int, rng: np.random.Generator,
                    batch: int = 32) -> dict[str, np.ndarray]:
    """Auto-encoder pairs: noisy cluttered crops of random instances and canonical targets."""
    out = {k: [] for k in ("input", "target", "mask", "rotation")}
    for start in range(0, count, batch):
        b = min(batch, count - start)
        quats = random_quaternions(b, rng)
        rot = quat_to_matrix(quats)
        shape = shapes[int(rng.integers(len(shapes)))]
        # RoI jitter: the object is off the crop centre and the hypothesised depth is off.
        trans = np.stack([rng.normal(0, 0.03, b), rng.normal(0, 0.03, b),
                          CAMERA_DISTANCE + rng.normal(0, 0.03, b)], 1)
        depth, label, _ = render(shape, rot, trans, crop_px, _random_clutter(b, rng))
        depth = np.where(depth > 0, depth + rng.normal(0, 0.004, depth.shape), 0.0)
        holes = rng.uniform(size=depth.shape) < 0.02
        z_hyp = CAMERA_DISTANCE + rng.normal(0, 0.02, b)
        ae_in = normalise_depth(depth, z_hyp, 1.0, missing=1.0)
        ae_in[holes] = 0
        mask = ((label == LABEL_OBJECT) & ~holes).astype(np.uint8)
        centred = np.tile([0.0, 0.0, CAMERA_DISTANCE], (b, 1))
        t_depth, _, _ = render(CANONICAL_SHAPE, rot, centred, crop_px)
        target = normalise_depth(t_depth, np.full(b, CAMERA_DISTANCE), 1.0, missing=0.0)
        out["input"].append(ae_in)
        out["target"].append(target)
        out["mask"].append(mask)
        out["rotation"].append(quats.astype(np.float32))
    return {k: np.concatenate(v, 0) for k, v in out.items()}


def sdf_samples(shape: Shape, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """DeepSDF-style samples: 45 % at sigma 0.01 and 45 % at sigma 0.04 around the surface,
    10 % uniform in the cube [-0.6, 0.6]^3. Returns points ``[M, 3]`` and distances ``[M]``."""
    near = count * 9 // 10
    surf = shape.sample_surface(near, rng).astype(np.float64)
    sigma = np.where(np.arange(near) % 2 == 0, 0.01, 0.04)[:, None]
    pts = np.concatenate([surf + rng.standard_normal(surf.shape) * sigma,
                          rng.uniform(-0.6, 0.6, (count - near, 3))], 0)
    return pts.astype(np.float32), shape.sdf(pts).astype(np.float32)


def partial_clouds(shape: Shape, count: int, points: int, crop_px: int,
                   rng: np.random.Generator) -> np.ndarray:
    """Partial clouds ``[count, points, 3]`` of one shape in a perturbed object frame.

    Back-projected object pixels of a rendered view, depth noise, then moved into the object
    frame through a pose with a ~5 degree rotation error and a ~2 % size error, and farthest
    point sampled to ``points`` (repeats when fewer pixels hit the object).
    """
    quats = random_quaternions(count, rng)
    rot = quat_to_matrix(quats)
    trans = np.tile([0.0, 0.0, CAMERA_DISTANCE], (count, 1))
    _, label, hits = render(shape, rot, trans, crop_px)
    clouds = np.empty((count, points, 3), dtype=np.float32)
    for i in range(count):
        on_obj = label[i].reshape(-1) == LABEL_OBJECT
        pts = hits[i][on_obj]
        pts = pts * (1.0 + rng.normal(0, 0.004, (pts.shape[0], 1)) / pts[:, 2:3])
        axis_angle = rng.standard_normal(3)
        axis_angle *= np.radians(rng.normal(0, 5.0)) / np.linalg.norm(axis_angle)
        rot_est = rot[i] @ axis_angle_to_matrix(axis_angle)
        size_est = 1.0 + rng.normal(0, 0.02)
        obj = (pts - trans[i]) @ rot_est / size_est  # rows: R_est^T (p - t) / s
        clouds[i] = obj[farthest_point_sampling(obj, points)]
    return clouds


def write_fake_dataset(out: str | Path, category: str = "mug", seed: int = 1,
                       train_shapes: int = 8, val_shapes: int = 3, crops: int = 256,
                       val_crops: int = 64, sdf_points: int = 4096, clouds_per_shape: int = 4,
                       crop_px: int = 64, latent_dim: int = 64) -> Path:
    """Write a complete fake dataset to ``out`` and return the path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    shapes = {"": [random_shape(rng) for _ in range(train_shapes)],
              "val_": [random_shape(rng) for _ in range(val_shapes)]}
    for prefix, n in (("", crops), ("val_", val_crops)):
        crops_out = render_ae_crops(shapes[prefix], n, crop_px, rng)
        for key, arr in crops_out.items():
            np.save(out / f"{prefix}ae_{key}.npy", arr)
    for prefix, split in shapes.items():
        samples = [sdf_samples(s, sdf_points, rng) for s in split]
        np.save(out / f"{prefix}sdf_points.npy", np.stack([p for p, _ in samples]))
        np.save(out / f"{prefix}sdf_values.npy", np.stack([v for _, v in samples]))
        np.save(out / f"{prefix}surface_points.npy",
                np.stack([s.sample_surface(2048, rng) for s in split]))
        clouds = [partial_clouds(s, clouds_per_shape, 512, crop_px, rng) for s in split]
        np.save(out / f"{prefix}pc_points.npy", np.concatenate(clouds, 0))
        np.save(out / f"{prefix}pc_instance.npy",
                np.repeat(np.arange(len(split), dtype=np.int32), clouds_per_shape))
    meta = {
        "category": category,
        "crop_px": crop_px,
        "latent_dim": latent_dim,
        "z0": CAMERA_DISTANCE,
        "side_per_size": CROP_WIDTH,
        "seed": seed,
        "train_instances": [f"{category}_train_{i:03d}" for i in range(train_shapes)],
        "val_instances": [f"{category}_val_{i:03d}" for i in range(val_shapes)],
        "canonical": f"{category}_canonical",
        "generator": "icaps_train.fake_data (analytic boxes, cylinders, capsules)",
        "shapes": {prefix or "train_": [[s.kind, *s.params] for s in split]
                   for prefix, split in shapes.items()},
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="dataset directory to write")
    parser.add_argument("--category", default="mug", help="category label written to meta.json")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--train-shapes", type=int, default=8)
    parser.add_argument("--val-shapes", type=int, default=3)
    parser.add_argument("--crops", type=int, default=256)
    parser.add_argument("--val-crops", type=int, default=64)
    parser.add_argument("--sdf-points", type=int, default=4096)
    parser.add_argument("--clouds-per-shape", type=int, default=4)
    args = parser.parse_args()
    path = write_fake_dataset(args.out, args.category, args.seed, args.train_shapes,
                              args.val_shapes, args.crops, args.val_crops, args.sdf_points,
                              args.clouds_per_shape)
    print(f"fake dataset written to {path}")


if __name__ == "__main__":
    main()
