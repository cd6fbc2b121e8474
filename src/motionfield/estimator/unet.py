"""Multi-head U-Net of the paper's appendix A, shared by the Phase I estimator and the Phase II policy.

Architecture: ``len(channel_mults)`` levels (paper: 5 levels = 4 downsample + 4 upsample blocks), each block two
3x3 convolutions, each followed by ReLU and GroupNorm (``group_size`` channels per group); 2x2 max-pool down,
bilinear up, skip concatenation, no attention. The heads share everything up to the last ``separate_up_blocks``
upsample blocks, which (with a 1x1 output convolution) are duplicated per head (paper: 2, "dual head").
Optional diffusion conditioning: a sinusoidal embedding of the timestep followed by a 2-layer MLP, projected
and broadcast-added to the feature maps of every block.
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from motionfield.estimator.config import UNetConfig


def sinusoidal_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Transformer-style embedding of timesteps ``t`` (B,) (any real values) -> (B, dim) float32."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None, :]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=1)
    if dim % 2:
        emb = F.pad(emb, (0, 1))
    return emb


class TimeEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion timestep + 2-layer MLP: (B,) -> (B, dim)."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.SiLU(), nn.Linear(4 * dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(sinusoidal_embedding(t, self.dim))


class ConvBlock(nn.Module):
    """Two (3x3 conv -> ReLU -> GroupNorm); with ``emb_dim`` the projected embedding is added after the first."""

    def __init__(self, c_in: int, c_out: int, group_size: int, emb_dim: int | None = None):
        super().__init__()
        groups = max(1, c_out // group_size)
        self.conv1 = nn.Conv2d(c_in, c_out, 3, padding=1)
        self.norm1 = nn.GroupNorm(groups, c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.norm2 = nn.GroupNorm(groups, c_out)
        self.emb = nn.Linear(emb_dim, c_out) if emb_dim else None

    def forward(self, x: torch.Tensor, emb: torch.Tensor | None = None) -> torch.Tensor:
        h = self.norm1(F.relu(self.conv1(x)))
        if self.emb is not None:
            if emb is None:
                raise ValueError("this U-Net was built with a time embedding: pass t")
            h = h + self.emb(emb)[:, :, None, None]
        return self.norm2(F.relu(self.conv2(h)))


class UpBlock(nn.Module):
    """Bilinear 2x upsample, concatenate the skip, ConvBlock."""

    def __init__(self, c_in: int, c_skip: int, c_out: int, group_size: int, emb_dim: int | None):
        super().__init__()
        self.block = ConvBlock(c_in + c_skip, c_out, group_size, emb_dim)

    def forward(self, x: torch.Tensor, skip: torch.Tensor, emb: torch.Tensor | None) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.block(torch.cat([x, skip], dim=1), emb)


class UNet(nn.Module):
    """U-Net with named output heads.

    Args:
        in_channels: input channels.
        heads: head name -> output channels, e.g. ``{"depth": 1, "motion": 3}``.
        cfg: sizes (``UNetConfig``).
        time_embedding: add the diffusion timestep conditioning (``forward(x, t)``).

    ``forward(x (B, in_channels, H, W), t (B,) | None) -> {head: (B, C_head, H, W)}``; H and W must be
    multiples of ``cfg.multiple`` (callers pad).
    """

    def __init__(self, in_channels: int, heads: dict[str, int], cfg: UNetConfig, time_embedding: bool = False):
        super().__init__()
        if not heads:
            raise ValueError("UNet needs at least one head")
        self.cfg = cfg
        self.head_names = tuple(heads)
        chans = [cfg.base_channels * m for m in cfg.channel_mults]
        gs = cfg.group_size
        emb_dim = 4 * cfg.base_channels if time_embedding else None
        self.time_embed = TimeEmbedding(emb_dim) if emb_dim else None

        self.down = nn.ModuleList()
        c_prev = in_channels
        for c in chans:
            self.down.append(ConvBlock(c_prev, c, gs, emb_dim))
            c_prev = c
        # Up block i (i = 0 .. n_up-1) goes from level n-1-i to level n-2-i.
        n_up = len(chans) - 1
        n_sep = cfg.separate_up_blocks

        def up(i: int) -> UpBlock:
            lvl = n_up - 1 - i
            c_in = chans[-1] if i == 0 else chans[lvl + 1]
            return UpBlock(c_in, chans[lvl], chans[lvl], gs, emb_dim)

        self.shared_up = nn.ModuleList(up(i) for i in range(n_up - n_sep))
        self.head_up = nn.ModuleDict(
            {name: nn.ModuleList(up(i) for i in range(n_up - n_sep, n_up)) for name in self.head_names})
        self.head_out = nn.ModuleDict({name: nn.Conv2d(chans[0], c, 1) for name, c in heads.items()})

    def forward(self, x: torch.Tensor, t: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        m = self.cfg.multiple
        if x.shape[-1] % m or x.shape[-2] % m:
            raise ValueError(f"UNet input {tuple(x.shape[-2:])} must be a multiple of {m} (pad first)")
        emb = None
        if self.time_embed is not None:
            if t is None:
                raise ValueError("this U-Net was built with a time embedding: pass t")
            emb = self.time_embed(t.reshape(-1).to(x.device))
        skips = []
        h = x
        for i, block in enumerate(self.down):
            if i:
                h = F.max_pool2d(h, 2)
            h = block(h, emb)
            skips.append(h)
        n_shared = len(self.shared_up)
        for i, block in enumerate(self.shared_up):
            h = block(h, skips[-2 - i], emb)
        out = {}
        for name in self.head_names:
            g = h
            for j, block in enumerate(self.head_up[name]):
                g = block(g, skips[-2 - n_shared - j], emb)
            out[name] = self.head_out[name](g)
        return out


def num_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
