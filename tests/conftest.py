"""Fixtures shared by several test modules."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from nodtamp.ndf import NDFConfig, NDFModel
from nodtamp.planning.domain import load_domain

TABLETOP = Path(__file__).resolve().parents[1] / "domains" / "tabletop"


@pytest.fixture(scope="module")
def small_model() -> NDFModel:
    """A tiny untrained NDF (seeded): fast, for shape, invariance and plumbing checks."""
    torch.manual_seed(0)
    return NDFModel(NDFConfig(latent_channels=16, encoder_channels=16, edge_channels=8, hidden=32)).eval()


@pytest.fixture(scope="module")
def domain():
    """The shipped tabletop domain as loaded from domains/tabletop (a test file may define its own)."""
    return load_domain(TABLETOP)
