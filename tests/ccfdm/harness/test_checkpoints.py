"""Checkpoint files: a flipped bit or a cut file is refused by name before torch reads it as other weights."""

import pytest
import torch

from ccfdm.harness.checkpoints import read_torch_file


def saved(tmp_path):
    path = tmp_path / "latest.pt"
    torch.save({"w": torch.arange(4096, dtype=torch.float32)}, path)
    return path


def test_a_whole_checkpoint_loads(tmp_path):
    assert torch.equal(read_torch_file(saved(tmp_path))["w"], torch.arange(4096, dtype=torch.float32))


def test_a_flipped_bit_in_the_weights_is_caught_by_the_crc(tmp_path):
    path = saved(tmp_path)
    data = bytearray(path.read_bytes())
    data[data.find(bytes(torch.tensor([2000.0]).numpy().tobytes()))] ^= 0x10  # inside the tensor's bytes
    path.write_bytes(bytes(data))
    assert torch.load(path, weights_only=False)["w"][2000] != 2000.0, "torch.load alone reads other weights"
    with pytest.raises(ValueError, match=r"latest\.pt is damaged: .* does not match its CRC-32"):
        read_torch_file(path)


def test_a_truncated_checkpoint_is_named(tmp_path):
    path = saved(tmp_path)
    path.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(ValueError, match=r"latest\.pt is not a whole checkpoint"):
        read_torch_file(path)
