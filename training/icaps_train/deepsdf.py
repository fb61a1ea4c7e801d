"""DeepSDF auto-decoder (paper section III-C), sized for CPU refinement.

``f(z, x) -> sdf``: an MLP on ``[z (latent_dim), x, y, z (canonical units)]``. Default
(latent 64, width 128, 5 hidden layers, skip concat of the input into hidden layer 2)::

    layer 0   67 -> 128      8,576 MAC
    layer 1  128 -> 128     16,384 MAC
    layer 2  195 -> 128     24,960 MAC   (input: layer-1 output ++ [z, x])
    layer 3  128 -> 128     16,384 MAC
    layer 4  128 -> 128     16,384 MAC
    output   128 -> 1          128 MAC   total 82,816 MAC per query point

Of those, ``64 * 128 * 2 = 16,384`` multiply the latent, which is constant during a pose
refinement: Rust can fold ``W_z z + b`` into the biases once per refinement, leaving 66 kMAC.

Choices, and what the Rust side must do:

* **ReLU**, not softplus: ``f`` is piecewise linear in ``x``, so its input gradient is exact and
  cheap (``grad = W_out D_4 W_4 D_3 ... W_0[:, x]`` with ``D_i`` the 0/1 diagonal of active
  units, the skip adding its own path), tract runs it natively, and Gauss-Newton needs nothing
  more than first derivatives.
* **No final tanh**: the output is linear and is trained with L1 against the *clamped* target
  ``clamp(s, -delta, delta)``, ``delta = 0.1`` canonical units (10 % of the box diagonal). So the
  network is itself a truncated SDF: accurate inside the band, pinned near ``+-delta`` outside it
  with the right sign. (DeepSDF clamps the prediction as well; that leaves no gradient for a
  point predicted far on the wrong side, so spurious surfaces far from the shape never get
  corrected.) Rust should clamp the output to ``[-delta, delta]``, which the truncated-L1
  refinement objective does anyway; a point with ``|f| >= delta`` carries no pose information.
* Latent codes start at ``N(0, 0.01^2)`` with an L2 prior ``lambda |z|^2``, ``lambda = 1e-4``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .data import ShapeSplit
from .geometry import chamfer_distance
from .loop import make_generator, step_decay


@dataclass(frozen=True)
class SdfConfig:
    """Decoder architecture and the truncation ``clamp`` (canonical units)."""

    latent_dim: int = 64
    width: int = 128
    hidden_layers: int = 5
    skip_layer: int | None = 2
    clamp: float = 0.1

    @property
    def input_dim(self) -> int:
        return self.latent_dim + 3


class SdfDecoder(nn.Module):
    """``[Q, latent_dim + 3]`` (latent first, then x, y, z) to ``[Q, 1]``."""

    def __init__(self, cfg: SdfConfig):
        super().__init__()
        self.cfg = cfg
        layers = []
        for i in range(cfg.hidden_layers):
            fan_in = cfg.input_dim if i == 0 else cfg.width
            if i == cfg.skip_layer:
                fan_in += cfg.input_dim
            layers.append(nn.Linear(fan_in, cfg.width))
        self.hidden = nn.ModuleList(layers)
        self.out = nn.Linear(cfg.width, 1)

    def forward(self, latent_xyz: torch.Tensor) -> torch.Tensor:
        h = latent_xyz
        for i, layer in enumerate(self.hidden):
            if i == self.cfg.skip_layer:
                h = torch.cat([h, latent_xyz], dim=-1)
            h = torch.relu(layer(h))
        return self.out(h)

    def sdf(self, latent: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """SDF ``[..., P]`` at points ``[..., P, 3]`` for latents ``[..., L]`` (one per leading index)."""
        z = latent[..., None, :].expand(*xyz.shape[:-1], latent.shape[-1])
        return self(torch.cat([z, xyz], dim=-1))[..., 0]


def sdf_loss(pred: torch.Tensor, target: torch.Tensor, clamp: float) -> torch.Tensor:
    """Mean L1 between the prediction and the target clamped to ``[-clamp, clamp]``."""
    return (pred - target.clamp(-clamp, clamp)).abs().mean()


@dataclass(frozen=True)
class SdfTrainConfig:
    """Auto-decoder training: separate Adam learning rates for the decoder and the codes."""

    shapes_per_batch: int = 16
    points_per_shape: int = 1024
    lr_decoder: float = 5e-4
    lr_latent: float = 1e-3
    latent_init_std: float = 0.01
    code_reg: float = 1e-4
    seed: int = 0


class SdfTrainer:
    """Jointly optimises the decoder and one latent code per training shape."""

    name = "sdf"

    def __init__(self, decoder: SdfDecoder, split: ShapeSplit, cfg: SdfTrainConfig):
        self.decoder = decoder
        self.cfg = cfg
        self.points = np.asarray(split.sdf_points)  # loaded once: random access every step
        self.values = np.asarray(split.sdf_values)
        self.gen = make_generator(cfg.seed)
        self.latents = nn.Parameter(
            torch.randn(split.shape_count, decoder.cfg.latent_dim, generator=self.gen)
            * cfg.latent_init_std)
        self.opt = torch.optim.Adam([{"params": decoder.parameters(), "lr": cfg.lr_decoder},
                                     {"params": [self.latents], "lr": cfg.lr_latent}])

    def train_step(self, step: int, total: int) -> dict[str, float]:
        factor = step_decay(step, total)
        self.opt.param_groups[0]["lr"] = self.cfg.lr_decoder * factor
        self.opt.param_groups[1]["lr"] = self.cfg.lr_latent * factor
        s, m = self.values.shape
        b = min(self.cfg.shapes_per_batch, s)
        shapes = torch.randperm(s, generator=self.gen)[:b].numpy()
        idx = torch.randint(m, (b, self.cfg.points_per_shape), generator=self.gen).numpy()
        pts = torch.from_numpy(self.points[shapes[:, None], idx])
        vals = torch.from_numpy(self.values[shapes[:, None], idx])
        z = self.latents[torch.from_numpy(shapes)]
        self.decoder.train()
        fit = sdf_loss(self.decoder.sdf(z, pts), vals, self.decoder.cfg.clamp)
        reg = self.cfg.code_reg * z.pow(2).sum(1).mean()
        loss = fit + reg
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return {"loss": loss.item(), "l1": fit.item()}

    def state_dict(self) -> dict:
        return {"decoder": self.decoder.state_dict(), "latents": self.latents.detach().clone(),
                "opt": self.opt.state_dict(), "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.decoder.load_state_dict(state["decoder"])
        with torch.no_grad():
            self.latents.copy_(state["latents"])
        self.opt.load_state_dict(state["opt"])
        self.gen.set_state(state["gen"])


@dataclass(frozen=True)
class ReconstructConfig:
    """Latent optimisation for an unseen shape (DeepSDF inference: Adam, lr x0.1 at half-way)."""

    steps: int = 400
    lr: float = 5e-3
    points_per_step: int = 4096
    latent_init_std: float = 0.01
    code_reg: float = 1e-4
    seed: int = 0


def reconstruct(decoder: SdfDecoder, points: np.ndarray, values: np.ndarray,
                cfg: ReconstructConfig = ReconstructConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Fit a fresh latent to each of ``K`` shapes with the decoder frozen.

    ``points`` ``[K, M, 3]`` and ``values`` ``[K, M]`` (unclamped SDF samples). All shapes are
    optimised together (one batched MLP call per step); their losses are summed, so each latent
    sees only its own gradient. Returns the latents ``[K, L]`` and each shape's final L1 ``[K]``.
    """
    gen = make_generator(cfg.seed)
    k, m = values.shape
    pts_all = torch.from_numpy(np.asarray(points, dtype=np.float32))
    vals_all = torch.from_numpy(np.asarray(values, dtype=np.float32))
    z = (torch.randn(k, decoder.cfg.latent_dim, generator=gen) * cfg.latent_init_std).requires_grad_()
    opt = torch.optim.Adam([z], lr=cfg.lr)
    decoder.eval()
    frozen = [p.requires_grad for p in decoder.parameters()]
    for p in decoder.parameters():
        p.requires_grad_(False)
    fit = torch.zeros(k)
    try:
        for step in range(cfg.steps):
            opt.param_groups[0]["lr"] = cfg.lr * (0.1 if step >= cfg.steps // 2 else 1.0)
            idx = torch.randint(m, (k, min(cfg.points_per_step, m)), generator=gen)
            pts = torch.gather(pts_all, 1, idx[..., None].expand(-1, -1, 3))
            vals = torch.gather(vals_all, 1, idx)
            pred = decoder.sdf(z, pts)
            fit = (pred - vals.clamp(-decoder.cfg.clamp, decoder.cfg.clamp)).abs().mean(1)
            loss = (fit + cfg.code_reg * z.pow(2).sum(1)).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    finally:
        for p, flag in zip(decoder.parameters(), frozen):
            p.requires_grad_(flag)
    return z.detach().numpy(), fit.detach().numpy()


@torch.no_grad()
def _grid_sdf(decoder: SdfDecoder, latent: torch.Tensor, axis: torch.Tensor,
              chunk: int = 65536) -> torch.Tensor:
    g = axis.shape[0]
    xs, ys, zs = torch.meshgrid(axis, axis, axis, indexing="ij")
    pts = torch.stack([xs, ys, zs], -1).reshape(-1, 3)
    out = torch.cat([decoder.sdf(latent, pts[s:s + chunk]) for s in range(0, pts.shape[0], chunk)])
    return out.reshape(g, g, g)


def extract_surface(decoder: SdfDecoder, latent: np.ndarray, resolution: int = 48,
                    bound: float = 0.55, max_points: int = 4096, seed: int = 0) -> np.ndarray:
    """Points on the zero level set of ``f(latent, .)``, ``[n, 3]`` canonical units.

    Marching-cubes vertices without the triangles: on a ``resolution^3`` grid over
    ``[-bound, bound]^3`` every grid edge whose end values change sign yields the linearly
    interpolated crossing; one Newton projection ``x - f grad f / |grad f|^2`` then moves each
    point onto the zero set. At most ``max_points`` points are kept (a seeded random subset).
    Returns an empty array when the level set does not cross the grid.
    """
    decoder.eval()
    z = torch.as_tensor(np.asarray(latent, dtype=np.float32))
    axis = torch.linspace(-bound, bound, resolution)
    step = float(axis[1] - axis[0])
    f = _grid_sdf(decoder, z, axis)
    found = []
    for dim in range(3):
        a = f.narrow(dim, 0, resolution - 1)
        b = f.narrow(dim, 1, resolution - 1)
        cross = (a < 0) != (b < 0)
        idx = cross.nonzero()
        if idx.shape[0] == 0:
            continue
        fa, fb = a[cross], b[cross]
        t = fa / (fa - fb)
        p = axis[idx]  # grid coordinates of the edge's first end
        p[:, dim] += t * step
        found.append(p)
    if not found:
        return np.zeros((0, 3), dtype=np.float32)
    pts = torch.cat(found)
    if pts.shape[0] > max_points:
        gen = make_generator(seed)
        pts = pts[torch.randperm(pts.shape[0], generator=gen)[:max_points]]
    pts = pts.clone().requires_grad_()
    val = decoder.sdf(z, pts)
    (grad,) = torch.autograd.grad(val.sum(), pts)
    norm2 = grad.pow(2).sum(1, keepdim=True).clamp_min(1e-12)
    projected = pts - val[:, None] * grad / norm2
    # A step longer than a grid cell means a degenerate gradient: keep the interpolated point.
    ok = (projected - pts).norm(dim=1, keepdim=True) < step
    return torch.where(ok, projected, pts).detach().numpy()


def chamfer_of_latents(decoder: SdfDecoder, latents: np.ndarray, surfaces: np.ndarray,
                       resolution: int = 48, max_points: int = 4096) -> np.ndarray:
    """Chamfer distance (canonical units squared) between each decoded latent and its surface
    samples: ``latents`` ``[K, L]``, ``surfaces`` ``[K, N, 3]`` -> ``[K]`` (``inf`` if empty)."""
    return np.array([chamfer_distance(extract_surface(decoder, z, resolution, max_points=max_points), s)
                     for z, s in zip(latents, surfaces)])
