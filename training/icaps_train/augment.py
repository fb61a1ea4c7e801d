"""On-the-fly augmentation of the auto-encoder inputs (paper section III-A).

Applied to the noisy input crop only, never to the canonical target, in this order:

1. ellipse dropout on the object mask: Poisson(10) ellipses centred on random mask pixels, radii
   Gamma(5, 1) px at the reference's 128 px crops scaled to ours, dropped pixels set to 0 (a
   depth hole) and only inside the mask;
2. random shift and scale of the crop (``affine_grid``), i.e. RoI jitter; border replication
   outside the crop, because the scene goes on past the crop's edge;
3. additive background noise: a smooth random field on the non-object pixels (pseudo clutter)
   and per-pixel uniform noise ``U(0,1) * U(0, a_max)``; holes (exact 0) stay holes, since the
   sensor reports them as 0; values are clamped to [0, 1].

Every random draw comes from the caller's ``torch.Generator``, so a seed replays a run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation parameters; pixel quantities are in pixels of the ``crop_px`` crop."""

    crop_px: int = 64
    ellipse_rate: float = 10.0
    ellipse_gamma_shape: int = 5
    reference_crop_px: int = 128  # the Gamma(5, 1) px radii are for 128 px crops
    max_ellipses: int = 32
    min_radius_px: float = 0.5
    max_radius_px: float = 6.0  # Gamma(5, 1) exceeds 12 px at 128 px with probability ~0.008
    shift_px: float = 1.5
    scale_min: float = 0.9
    scale_max: float = 1.1
    field_probability: float = 0.5
    field_amplitude: float = 0.2
    field_cells: int = 4
    pixel_noise_max: float = 0.05

    @property
    def radius_scale_px(self) -> float:
        """Gamma scale in pixels of our crop (1 px at the reference resolution)."""
        return self.crop_px / self.reference_crop_px


def gamma_integer(shape: int, size: tuple[int, ...], gen: torch.Generator) -> torch.Tensor:
    """Gamma(k, 1) samples for an integer shape ``k``: the sum of ``k`` Exp(1) draws.

    Exact for integer ``k`` and drawn from ``gen`` (``torch.distributions`` cannot take one).
    """
    u = torch.rand((shape,) + size, generator=gen).clamp_min(1e-12)
    return -torch.log(u).sum(0)


def ellipse_dropout(x: torch.Tensor, mask: torch.Tensor, cfg: AugmentConfig,
                    gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Drop random ellipses inside the object mask.

    ``x`` float ``[B, 1, H, W]`` in [0, 1], ``mask`` bool ``[B, 1, H, W]``. Returns the new input
    (dropped pixels 0) and the bool map of dropped pixels, which is always a subset of ``mask``.
    Each ellipse is tested only on the pixel window of its largest possible radius.
    """
    b, _, h, w = x.shape
    flat = mask.reshape(b, h * w).float()
    has_mask = flat.sum(1) > 0
    e = cfg.max_ellipses
    counts = torch.poisson(torch.full((b,), cfg.ellipse_rate), generator=gen).clamp_max(e)
    counts = torch.where(has_mask, counts, torch.zeros_like(counts))
    weights = torch.where(has_mask[:, None], flat, torch.ones_like(flat))
    centre = torch.multinomial(weights, e, replacement=True, generator=gen)  # [B, E]
    radii = gamma_integer(cfg.ellipse_gamma_shape, (2, b, e), gen) * cfg.radius_scale_px
    ra, rb = radii.clamp(cfg.min_radius_px, cfg.max_radius_px)[..., None]  # [B, E, 1] each
    angle = torch.rand((b, e, 1), generator=gen) * torch.pi
    cos, sin = torch.cos(angle), torch.sin(angle)
    # Inside the rotated ellipse: A du^2 + B du dv + C dv^2 <= 1.
    qa = (cos / ra) ** 2 + (sin / rb) ** 2
    qb = 2.0 * cos * sin * (ra.pow(-2) - rb.pow(-2))
    qc = (sin / ra) ** 2 + (cos / rb) ** 2
    reach = int(math.ceil(cfg.max_radius_px))
    off = torch.arange(-reach, reach + 1)
    dv, du = (g.reshape(-1) for g in torch.meshgrid(off, off, indexing="ij"))  # window [K]
    inside = qa * (du * du) + qb * (du * dv) + qc * (dv * dv) <= 1.0  # [B, E, K]
    inside &= (torch.arange(e)[None, :] < counts[:, None])[..., None]
    # Scatter onto a canvas padded by ``reach`` so that every window pixel has a slot.
    wp = w + 2 * reach
    slot = (centre // w + reach)[..., None] * wp + (centre % w + reach)[..., None] + dv * wp + du
    spare = (h + 2 * reach) * wp
    canvas = torch.zeros(b, spare + 1).scatter_(1, torch.where(inside, slot, spare).reshape(b, -1), 1.0)
    canvas = canvas[:, :spare].reshape(b, h + 2 * reach, wp)[:, reach:reach + h, reach:reach + w]
    dropped = (canvas > 0)[:, None] & mask
    return x.masked_fill(dropped, 0.0), dropped


def random_affine(x: torch.Tensor, mask: torch.Tensor, cfg: AugmentConfig,
                  gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Shift by up to ``shift_px`` and scale by ``U(scale_min, scale_max)``, input and mask.

    With ``align_corners=False`` one pixel is ``2 / W`` in normalised coordinates. Bilinear for
    the depth (blends edges, like the tracker's area-averaged RoI resampling), nearest for the mask.
    """
    b, _, h, w = x.shape
    scale = cfg.scale_min + (cfg.scale_max - cfg.scale_min) * torch.rand(b, generator=gen)
    shift = (torch.rand((b, 2), generator=gen) * 2.0 - 1.0) * cfg.shift_px
    theta = torch.zeros(b, 2, 3)
    theta[:, 0, 0] = scale
    theta[:, 1, 1] = scale
    theta[:, 0, 2] = shift[:, 0] * 2.0 / w
    theta[:, 1, 2] = shift[:, 1] * 2.0 / h
    grid = F.affine_grid(theta, [b, 1, h, w], align_corners=False)
    warped = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
    warped_mask = F.grid_sample(mask.float(), grid, mode="nearest", padding_mode="zeros",
                                align_corners=False) > 0.5
    return warped, warped_mask


def background_noise(x: torch.Tensor, mask: torch.Tensor, cfg: AugmentConfig,
                     gen: torch.Generator) -> torch.Tensor:
    """Smooth pseudo-clutter off the object plus per-pixel noise; holes stay 0; clamp to [0, 1]."""
    b, _, h, w = x.shape
    holes = x <= 0.0
    cells = torch.randn((b, 1, cfg.field_cells, cfg.field_cells), generator=gen)
    field = F.interpolate(cells, size=(h, w), mode="bicubic", align_corners=False)
    on = (torch.rand(b, generator=gen) < cfg.field_probability).float()
    amp = torch.rand(b, generator=gen) * cfg.field_amplitude * on
    x = x + amp[:, None, None, None] * field * (~mask).float()
    pixel_amp = torch.rand(b, generator=gen) * cfg.pixel_noise_max
    x = x + torch.rand(x.shape, generator=gen) * pixel_amp[:, None, None, None]
    return x.clamp(0.0, 1.0).masked_fill(holes, 0.0)


def augment_batch(inputs_u8: torch.Tensor, masks_u8: torch.Tensor, cfg: AugmentConfig,
                  gen: torch.Generator) -> torch.Tensor:
    """The full augmentation of a batch: uint8 ``[B, H, W]`` crops and masks to float ``[B, 1, H, W]``."""
    x = inputs_u8[:, None].float() / 255.0
    mask = masks_u8[:, None] > 0
    x, _ = ellipse_dropout(x, mask, cfg, gen)
    x, mask = random_affine(x, mask, cfg, gen)
    return background_noise(x, mask, cfg, gen)
