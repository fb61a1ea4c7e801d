"""Category-level depth auto-encoder (paper section III-A).

The encoder is what the tracker runs per RoI crop (64 x 64 normalised depth in [0, 1], holes 0,
far background 1) and its 128-d code is compared by cosine similarity with a codebook of
canonical renders. The decoder exists only for training: it maps the code of a noisy crop of
any instance to the clean crop of the category's canonical instance at the same rotation.

Default encoder (no BatchNorm, ReLU, linear code), 64 x 64 input::

    conv 5x5/2  1 -> 16   64 -> 32     409,600 MAC
    conv 3x3/2 16 -> 32   32 -> 16   1,179,648 MAC
    conv 3x3/2 32 -> 64   16 ->  8   1,179,648 MAC
    conv 3x3/2 64 -> 128   8 ->  4   1,179,648 MAC
    linear 2048 -> 128                  262,144 MAC    total 4,210,688 MAC per crop
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from .augment import AugmentConfig, augment_batch
from .data import AeSplit
from .geometry import rotation_error_deg
from .loop import make_generator, step_decay


@dataclass(frozen=True)
class AeConfig:
    """Auto-encoder architecture."""

    crop_px: int = 64
    channels: tuple[int, ...] = (16, 32, 64, 128)
    first_kernel: int = 5
    code_dim: int = 128

    @property
    def bottleneck_px(self) -> int:
        """Side of the last feature map: every conv halves the crop."""
        return self.crop_px >> len(self.channels)


class Encoder(nn.Module):
    """Crop ``[B, 1, H, W]`` in [0, 1] to code ``[B, code_dim]`` (linear, not normalised)."""

    def __init__(self, cfg: AeConfig):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 1
        for i, c_out in enumerate(cfg.channels):
            k = cfg.first_kernel if i == 0 else 3
            layers += [nn.Conv2d(c_in, c_out, k, stride=2, padding=k // 2), nn.ReLU()]
            c_in = c_out
        self.features = nn.Sequential(*layers)
        self.fc = nn.Linear(c_in * cfg.bottleneck_px**2, cfg.code_dim)

    def forward(self, crop: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(crop).flatten(1))


class Decoder(nn.Module):
    """Code to a reconstructed canonical crop ``[B, 1, H, W]`` (linear output); training only."""

    def __init__(self, cfg: AeConfig):
        super().__init__()
        chans = list(reversed(cfg.channels))
        self.start_shape = (chans[0], cfg.bottleneck_px, cfg.bottleneck_px)
        self.expand = nn.Linear(cfg.code_dim, chans[0] * cfg.bottleneck_px**2)
        layers: list[nn.Module] = []
        for c_in, c_out in zip(chans, chans[1:] + [1]):
            layers += [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1), nn.ReLU()]
        self.upsample = nn.Sequential(*layers[:-1])  # no ReLU after the last layer

    def forward(self, code: torch.Tensor) -> torch.Tensor:
        return self.upsample(self.expand(code).reshape(-1, *self.start_shape))


class AutoEncoder(nn.Module):
    """Encoder and decoder; ``forward`` returns the reconstruction."""

    def __init__(self, cfg: AeConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)

    def forward(self, crop: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(crop))


def bootstrapped_l2(pred: torch.Tensor, target: torch.Tensor, fraction: float = 0.122) -> torch.Tensor:
    """Mean of the largest ``fraction`` of squared pixel errors per image, then over the batch.

    The paper's "L2 loss on the largest reconstruction errors": the reference keeps the top 2000
    of 16384 pixels (12.2 %) of each 128 x 128 image; here the same fraction of our crop.
    """
    err = (pred - target).pow(2).flatten(1)
    k = max(1, int(round(fraction * err.shape[1])))
    return err.topk(k, dim=1, sorted=False).values.mean()


def codebook_style(target_u8: np.ndarray) -> np.ndarray:
    """A canonical target crop in the convention of the tracker's crops and codebook renders.

    Targets have background 0; a crop (and hence a codebook render, which the encoder must map
    like a crop) shows "nothing behind the object" as far background, 1.0 (255).
    """
    return np.where(target_u8 == 0, np.uint8(255), target_u8)


@dataclass(frozen=True)
class AeTrainConfig:
    """Auto-encoder training settings (Adam at ``lr``, halved at 60 % and 85 % of the steps).

    ``clean_fraction`` of every batch gets the clean canonical target itself as input, in
    ``codebook_style``, so that codebook renders are in the encoder's training distribution.
    """

    batch: int = 64
    lr: float = 2e-4
    bootstrap_fraction: float = 0.122
    clean_fraction: float = 0.125
    seed: int = 0
    augment: AugmentConfig = field(default_factory=AugmentConfig)


def _to_unit(crops_u8: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(crops_u8, dtype=np.float32))[:, None] / 255.0


class AeTrainer:
    """One step = a random batch, augmented input, canonical target, bootstrapped L2."""

    name = "ae"

    def __init__(self, model: AutoEncoder, split: AeSplit, cfg: AeTrainConfig):
        self.model = model
        self.split = split
        self.cfg = cfg
        self.gen = make_generator(cfg.seed)
        self.opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)

    def train_step(self, step: int, total: int) -> dict[str, float]:
        for group in self.opt.param_groups:
            group["lr"] = self.cfg.lr * step_decay(step, total)
        idx = torch.randint(len(self.split), (self.cfg.batch,), generator=self.gen)
        idx = np.sort(idx.numpy())  # sorted reads are kinder to memory-mapped arrays
        inputs = torch.from_numpy(np.ascontiguousarray(self.split.input[idx]))
        masks = torch.from_numpy(np.ascontiguousarray(self.split.mask[idx]))
        x = augment_batch(inputs, masks, self.cfg.augment, self.gen)
        targets_u8 = self.split.target[idx]
        target = _to_unit(targets_u8)
        clean = int(round(self.cfg.clean_fraction * self.cfg.batch))
        if clean:
            x[:clean] = _to_unit(codebook_style(targets_u8[:clean]))
        self.model.train()
        loss = bootstrapped_l2(self.model(x), target, self.cfg.bootstrap_fraction)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return {"loss": loss.item()}

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "opt": self.opt.state_dict(),
                "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.opt.load_state_dict(state["opt"])
        self.gen.set_state(state["gen"])


@torch.no_grad()
def evaluate_reconstruction(model: AutoEncoder, split: AeSplit, fraction: float = 0.122,
                            batch: int = 256) -> dict[str, float]:
    """Bootstrapped L2 and plain MSE of the reconstructions of un-augmented crops."""
    model.eval()
    boot, mse, n = 0.0, 0.0, 0
    for start in range(0, len(split), batch):
        x = _to_unit(split.input[start:start + batch])
        t = _to_unit(split.target[start:start + batch])
        r = model(x)
        boot += float(bootstrapped_l2(r, t, fraction)) * x.shape[0]
        mse += float((r - t).pow(2).mean()) * x.shape[0]
        n += x.shape[0]
    return {"bootstrap_l2": boot / n, "mse": mse / n}


@torch.no_grad()
def encode(encoder: Encoder, crops_u8: np.ndarray, batch: int = 512) -> np.ndarray:
    """Codes ``[N, code_dim]`` of uint8 crops ``[N, H, W]``."""
    encoder.eval()
    codes = [encoder(_to_unit(crops_u8[s:s + batch])).numpy() for s in range(0, len(crops_u8), batch)]
    return np.concatenate(codes, 0)


def nearest_code(queries: np.ndarray, codebook: np.ndarray) -> np.ndarray:
    """Index of the codebook row with the highest cosine similarity for every query row."""
    q = queries / np.maximum(np.linalg.norm(queries, axis=1, keepdims=True), 1e-8)
    c = codebook / np.maximum(np.linalg.norm(codebook, axis=1, keepdims=True), 1e-8)
    return np.argmax(q @ c.T, axis=1)


def rotation_retrieval(query_codes: np.ndarray, query_rotations: np.ndarray,
                       codebook_codes: np.ndarray, codebook_rotations: np.ndarray,
                       y_symmetric: bool) -> dict[str, float]:
    """Rotation error of codebook retrieval: each query takes the rotation of its nearest code.

    A proxy for the tracker's codebook (rendered by Rust on a rotation grid): here the codebook
    is the encoded canonical targets of training crops (in ``codebook_style``), and the queries
    are validation inputs encoded at their true RoI. Returns the median error and the fractions under 15 and 30 degrees.
    """
    nearest = nearest_code(query_codes, codebook_codes)
    err = rotation_error_deg(query_rotations, codebook_rotations[nearest], y_symmetric)
    return {"median_deg": float(np.median(err)), "within_15deg": float(np.mean(err < 15.0)),
            "within_30deg": float(np.mean(err < 30.0)), "queries": int(err.size),
            "codebook_size": int(codebook_codes.shape[0])}
