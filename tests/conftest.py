"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest
import torch

from nodtamp.ndf import NDFConfig, NDFModel


@pytest.fixture(scope="module")
def small_model() -> NDFModel:
    """A tiny untrained NDF (seeded): fast, for shape, invariance and plumbing checks."""
    torch.manual_seed(0)
    return NDFModel(NDFConfig(latent_channels=16, encoder_channels=16, edge_channels=8, hidden=32)).eval()
