"""Batched image augmentations on the device, on uint8 or float tensors [B, C, H, W].

One crop per sample, shared by its stacked frames (the channels of one sample), as CURL/RAD/DrQ.
Each function is a single gather, so no per-sample Python loop and no host round trip.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def crop_at(x: torch.Tensor, top: torch.Tensor, left: torch.Tensor, size: int) -> torch.Tensor:
    """Crop each sample b of x to [top_b : top_b+size, left_b : left_b+size] (all channels).

    `unfold` makes every size x size window a view, so the crop is one gather of whole windows
    (about 5x faster on a CPU than indexing rows and columns, and no host sync on a GPU)."""
    windows = x.unfold(2, size, 1).unfold(3, size, 1)  # [B, C, H-size+1, W-size+1, size, size], a view
    return windows[torch.arange(x.shape[0], device=x.device), :, top, left]


# Which top-left offsets a random crop draws from, uniformly, for an H x W image cropped to `size`:
CROP_OFFSETS = {
    "all": 1,        # 0..H-size, every window (RAD's code; DrQ's shift): 0..16 for 100 -> 84
    "curl_code": 0,  # 0..H-size-1, numpy randint(0, H-size) in the CURL / CCFDM code: 0..15 for 100 -> 84
}


def random_crop(x: torch.Tensor, size: int = 84, offsets: str = "all") -> torch.Tensor:
    """CURL/RAD random crop, one offset pair per sample, uniform over `CROP_OFFSETS[offsets]`."""
    b, _, h, w = x.shape
    if h < size or w < size:
        raise ValueError(f"crop_size: {size} exceeds the image {h}x{w}")
    extra = CROP_OFFSETS[offsets]
    top = torch.randint(0, max(h - size + extra, 1), (b,), device=x.device)
    left = torch.randint(0, max(w - size + extra, 1), (b,), device=x.device)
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
    "shift": lambda x, size=None, offsets=None: random_shift(x),
    "none": lambda x, size=None, offsets=None: x,
}
