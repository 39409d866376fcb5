"""Batched crop / shift / centre crop: shapes, offsets in range, one crop per sample across its frames."""

import torch

from ccfdm.harness.augment import center_crop, crop_at, random_crop, random_shift


def coordinate_images(b, c, h, w):
    """Pixel value encodes (row, col) so the crop offset can be read back; same in every channel."""
    rows = torch.arange(h).view(1, 1, h, 1).expand(b, c, h, w)
    cols = torch.arange(w).view(1, 1, 1, w).expand(b, c, h, w)
    return (rows * 1000 + cols).float()


def test_random_crop_offsets_in_range_and_shared_by_stacked_frames():
    torch.manual_seed(0)
    x = coordinate_images(256, 9, 100, 100)
    out = random_crop(x, 84)
    assert out.shape == (256, 9, 84, 84)
    top, left = out[:, :, 0, 0] // 1000, out[:, :, 0, 0] % 1000
    assert torch.all(top == top[:, :1]) and torch.all(left == left[:, :1]), "one crop per sample"
    assert top.min() >= 0 and top.max() <= 16 and left.min() >= 0 and left.max() <= 16
    assert len(torch.unique(top[:, 0])) > 10, "offsets vary across the batch"
    # contiguous window: every pixel is offset + index
    idx = torch.arange(84).float()
    assert torch.equal(out[:, 0, :, 0] // 1000, top[:, :1] + idx)
    assert torch.equal(out[:, 0, 0, :] % 1000, left[:, :1] + idx)


def test_crop_offsets_curl_code_draws_0_to_15_and_all_draws_0_to_16():
    """CURL's numpy crop is randint(0, 16): offset 16 never occurs; RAD's crop reaches it."""
    torch.manual_seed(0)
    x = coordinate_images(4096, 3, 100, 100)
    for offsets, high in (("curl_code", 15), ("all", 16)):
        out = random_crop(x, 84, offsets)
        top, left = out[:, 0, 0, 0] // 1000, out[:, 0, 0, 0] % 1000
        assert set(top.long().tolist()) == set(range(high + 1)), offsets
        assert set(left.long().tolist()) == set(range(high + 1)), offsets


def test_presets_draw_the_offsets_of_their_code():
    from ccfdm.harness.hydra_config import compose

    offsets = {name: compose([f"agent={name}"]).agent.crop_offsets for name in ("curl", "ccfdm", "ccfdm_code", "rad")}
    assert offsets == {"curl": "curl_code", "ccfdm": "curl_code", "ccfdm_code": "curl_code", "rad": "all"}


def test_crop_at_matches_slicing():
    x = torch.randint(0, 255, (3, 6, 10, 10), dtype=torch.uint8)
    top, left = torch.tensor([0, 2, 3]), torch.tensor([1, 0, 3])
    out = crop_at(x, top, left, 7)
    for b in range(3):
        assert torch.equal(out[b], x[b, :, top[b] : top[b] + 7, left[b] : left[b] + 7])
    assert out.dtype == torch.uint8


def test_random_shift_is_pad4_integer_shift():
    torch.manual_seed(1)
    x = coordinate_images(128, 9, 84, 84)
    out = random_shift(x)
    assert out.shape == x.shape
    # interior pixel (40, 40) moves by at most 4 in each direction, same for all channels
    shift_r = out[:, :, 40, 40] // 1000 - 40
    shift_c = out[:, :, 40, 40] % 1000 - 40
    assert shift_r.abs().max() <= 4 and shift_c.abs().max() <= 4
    assert torch.all(shift_r == shift_r[:, :1])
    assert len(torch.unique(shift_r[:, 0])) == 9  # all 9 vertical positions occur
    # replicate padding: the corner clamps to the image border
    assert out[:, 0, 0, 0].min() >= 0


def test_random_shift_keeps_uint8():
    x = torch.randint(0, 255, (4, 3, 84, 84), dtype=torch.uint8)
    assert random_shift(x).dtype == torch.uint8


def test_center_crop_exact():
    x = coordinate_images(2, 9, 100, 100)
    out = center_crop(x, 84)
    assert out.shape == (2, 9, 84, 84)
    assert torch.equal(out, x[:, :, 8:92, 8:92])
    single = center_crop(x[0], 84)
    assert torch.equal(single, x[0, :, 8:92, 8:92])
