import pytest
import torch

from selvla.model.profiling import synthetic_normalizer

torch.set_num_threads(1)  # five engineers share two cores


@pytest.fixture
def normalizer():
    return synthetic_normalizer()


@pytest.fixture
def generator():
    return torch.Generator().manual_seed(0)
