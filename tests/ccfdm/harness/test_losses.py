"""InfoNCE (shared by CURL and CCFDM) by hand."""

import math

import pytest
import torch

from ccfdm.harness.losses import info_nce


def test_info_nce_dot_product_by_hand():
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    k = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    # logits [[1, 0], [0, 1]]: each row -log(e / (e + 1)) = log(1 + e^-1)
    assert info_nce(q, k).item() == pytest.approx(math.log(1 + math.exp(-1)), abs=1e-6)


def test_info_nce_bilinear_by_hand():
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    k = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    W = torch.tensor([[2.0, 0.0], [0.0, 1.0]])
    # logits q W k^T = [[2, 0], [0, 1]]
    expected = (math.log(1 + math.exp(-2)) + math.log(1 + math.exp(-1))) / 2
    assert info_nce(q, k, W).item() == pytest.approx(expected, abs=1e-6)
    # negatives matter: a key equal to another row's query raises the loss
    k_confusing = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    assert info_nce(q, k_confusing, W).item() > info_nce(q, k, W).item()
