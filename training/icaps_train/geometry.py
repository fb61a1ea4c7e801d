"""Small geometry helpers shared by data generation, training and evaluation.

Quaternions are ``(w, x, y, z)``; rotation matrices act on column vectors (``p' = R p``).
"""

from __future__ import annotations

import numpy as np
import torch


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` of unit quaternions ``[..., 4]`` (w, x, y, z).

    The quaternions are normalised first, so slightly denormalised input is accepted.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def random_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations uniform on SO(3) as unit quaternions ``[n, 4]`` with ``w >= 0``.

    Normalised 4D Gaussians are uniform on S^3, hence uniform on SO(3).
    """
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices ``[..., 3, 3]`` of rotation vectors ``[..., 3]`` (radians)."""
    v = np.asarray(axis_angle, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = v / np.maximum(angle, 1e-12)
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -axis[..., 2], axis[..., 1]
    k[..., 1, 0], k[..., 1, 2] = axis[..., 2], -axis[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -axis[..., 1], axis[..., 0]
    s = np.sin(angle)[..., None]
    c = np.cos(angle)[..., None]
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + s * k + (1 - c) * (k @ k)


def rotation_error_deg(q_a: np.ndarray, q_b: np.ndarray, y_symmetric: bool) -> np.ndarray:
    """Angle between rotations ``[..., 4]`` in degrees.

    For categories symmetric about the object y axis (bottle, bowl, can) only the angle between
    the rotated y axes counts, as in the NOCS evaluation that iCaps uses.
    """
    if y_symmetric:
        ya = quat_to_matrix(q_a)[..., :, 1]
        yb = quat_to_matrix(q_b)[..., :, 1]
        cos = np.clip(np.sum(ya * yb, axis=-1), -1.0, 1.0)
        return np.degrees(np.arccos(cos))
    qa = np.asarray(q_a, dtype=np.float64)
    qb = np.asarray(q_b, dtype=np.float64)
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    qb = qb / np.linalg.norm(qb, axis=-1, keepdims=True)
    dot = np.clip(np.abs(np.sum(qa * qb, axis=-1)), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dot))


def farthest_point_sampling(points: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` points chosen by farthest point sampling.

    Starts at index 0 and repeatedly takes the point farthest (Euclidean) from the chosen set,
    the first maximum on ties, as the PointNet++ sampling of the authors' iCaps code does. With
    fewer than ``count`` points, every point is taken once and the rest are repeats of the FPS
    order (index ``i % n``), so the result always has ``count`` entries.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = pts.shape[0]
    if n == 0:
        raise ValueError("farthest_point_sampling: empty point set")
    take = min(count, n)
    # Per-component arrays: numpy reductions over a length-3 axis are slow.
    x, y, z = (np.ascontiguousarray(pts[:, k]) for k in range(3))
    chosen = np.empty(take, dtype=np.int64)
    chosen[0] = 0
    dist = (x - x[0]) ** 2 + (y - y[0]) ** 2 + (z - z[0]) ** 2
    for i in range(1, take):
        nxt = int(np.argmax(dist))
        chosen[i] = nxt
        np.minimum(dist, (x - x[nxt]) ** 2 + (y - y[nxt]) ** 2 + (z - z[nxt]) ** 2, out=dist)
    if take < count:
        chosen = chosen[np.arange(count) % take]
    return chosen


def chamfer_distance(a: np.ndarray | torch.Tensor, b: np.ndarray | torch.Tensor,
                     chunk: int = 4096) -> float:
    """Chamfer distance ``(sum_a min_b |a-b|^2 + sum_b min_a |b-a|^2) / (N_a + N_b)``.

    Squared distances, one sum over the union of both clouds (the definition of the iCaps
    evaluation code: chamferdist's bidirectional sum), in the units of the input squared.
    Returns ``inf`` when either cloud is empty.
    """
    ta = torch.as_tensor(np.array(a, dtype=np.float32))  # a copy: inputs may be read-only memmaps
    tb = torch.as_tensor(np.array(b, dtype=np.float32))
    if ta.shape[0] == 0 or tb.shape[0] == 0:
        return float("inf")

    def one_way(x: torch.Tensor, y: torch.Tensor) -> float:
        total = 0.0
        for start in range(0, x.shape[0], chunk):
            d = torch.cdist(x[start:start + chunk].double(), y.double())
            total += float((d.min(dim=1).values ** 2).sum())
        return total

    return (one_way(ta, tb) + one_way(tb, ta)) / (ta.shape[0] + tb.shape[0])
