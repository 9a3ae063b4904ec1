"""pi0's time embedding against its formula, computed independently in float64."""

import torch

from selvla.model.time_embedding import time_embedding


def test_time_embedding_is_sines_then_cosines_over_log_spaced_periods():
    t = torch.tensor([0.0, 0.3, 1.0])
    emb = time_embedding(t, 8, min_period=4e-3, max_period=4.0)
    assert emb.shape == (3, 8) and emb.dtype == torch.float32
    periods = 4e-3 * (4.0 / 4e-3) ** (torch.arange(4, dtype=torch.float64) / 3)
    angle = t.double()[:, None] * 2 * torch.pi / periods
    expected = torch.cat([angle.sin(), angle.cos()], dim=1).float()
    torch.testing.assert_close(emb, expected, rtol=0, atol=1e-7)
    assert emb[0].tolist() == [0.0] * 4 + [1.0] * 4
