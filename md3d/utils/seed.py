"""Seeding: one integer fixes numpy, Python and (when imported) torch randomness."""

from __future__ import annotations

import random

import numpy as np


def seed_everything(seed: int) -> np.random.Generator:
    """Seed Python, numpy and torch (if already importable) and return a numpy Generator for `seed`."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    try:
        import torch

        torch.manual_seed(seed)
    except ImportError:  # planning-only installs
        pass
    return np.random.default_rng(seed)
