import pytest
import torch

from selvla.model.profiling import synthetic_normalizer


@pytest.fixture
def normalizer():
    return synthetic_normalizer()


@pytest.fixture
def generator():
    return torch.Generator().manual_seed(0)
