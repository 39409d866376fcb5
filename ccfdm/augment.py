"""Batched image augmentations on the device, on uint8 or float tensors [B, C, H, W].

One crop per sample, shared by its stacked frames (the channels of one sample), as CURL/RAD/DrQ.
Each function is a single gather, so no per-sample Python loop and no host round trip.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def crop_at(x: torch.Tensor, top: torch.Tensor, left: torch.Tensor, size: int) -> torch.Tensor:
    """Crop each sample b of x to [top_b : top_b+size, left_b : left_b+size] (all channels)."""
    b = x.shape[0]
    ar = torch.arange(size, device=x.device)
    rows = (top.view(b, 1) + ar.view(1, size)).view(b, 1, size, 1)
    cols = (left.view(b, 1) + ar.view(1, size)).view(b, 1, 1, size)
    batch = torch.arange(b, device=x.device).view(b, 1, 1, 1)
    chan = torch.arange(x.shape[1], device=x.device).view(1, -1, 1, 1)
    return x[batch, chan, rows, cols]


def random_crop(x: torch.Tensor, size: int = 84) -> torch.Tensor:
    """CURL/RAD random crop: offsets uniform in 0..H-size (0..16 for 100 -> 84)."""
    b, _, h, w = x.shape
    if h < size or w < size:
        raise ValueError(f"crop_size: {size} exceeds the image {h}x{w}")
    top = torch.randint(0, h - size + 1, (b,), device=x.device)
    left = torch.randint(0, w - size + 1, (b,), device=x.device)
    return crop_at(x, top, left, size)


def random_shift(x: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """DrQ random shift: replicate-pad by `pad`, then a random crop back to the input size.

    DrQ-v2's bilinear grid_sample version lands on pixel centres, i.e. it is this integer shift.
    """
    b, c, h, w = x.shape
    padded = F.pad(x.float() if x.dtype == torch.uint8 else x, (pad, pad, pad, pad), mode="replicate")
    out = random_crop(padded, h) if h == w else None
    if out is None:
        raise ValueError("random_shift: expects square images")
    return out.to(x.dtype)


def center_crop(x: torch.Tensor, size: int = 84) -> torch.Tensor:
    """Deterministic centre crop for acting and evaluation (offset (H-size)//2: 8 for 100 -> 84)."""
    h, w = x.shape[-2:]
    top, left = (h - size) // 2, (w - size) // 2
    return x[..., top : top + size, left : left + size]


AUGMENTATIONS = {
    "crop": random_crop,
    "shift": lambda x, size=None: random_shift(x),
    "none": lambda x, size=None: x,
}
