"""Losses more than one method uses: the contrastive similarity logits and InfoNCE (CURL, CCFDM)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def similarity_logits(queries: torch.Tensor, keys: torch.Tensor, W: torch.Tensor | None) -> torch.Tensor:
    """sim(q_i, k_j) for all pairs, [B, B]: bilinear q^T W k (W given) or dot product q^T k."""
    return queries @ (W @ keys.T) if W is not None else queries @ keys.T


def info_nce(queries: torch.Tensor, keys: torch.Tensor, W: torch.Tensor | None = None) -> torch.Tensor:
    """InfoNCE (CCFDM Eq. 6; CURL Eq. 2): -log exp(sim(q_i, k_i)) / sum_j exp(sim(q_i, k_j)), mean over i.

    Positives on the diagonal, the other samples of the batch as negatives. Logits minus their row
    maximum (as CURL) for stability; the loss is unchanged by it."""
    logits = similarity_logits(queries, keys, W)
    logits = logits - logits.max(dim=1, keepdim=True).values
    return F.cross_entropy(logits, torch.arange(logits.shape[0], device=logits.device))
