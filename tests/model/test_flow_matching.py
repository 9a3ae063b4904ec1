import torch

from selvla.model.flow_matching import euler_sample, interpolate, sample_time


def test_interpolation_endpoints_and_target(generator):
    actions = torch.randn(3, 4, 7, generator=generator)
    noise = torch.randn(3, 4, 7, generator=generator)
    x0, target = interpolate(actions, noise, torch.zeros(3))
    x1, _ = interpolate(actions, noise, torch.ones(3))
    torch.testing.assert_close(x0, actions)
    torch.testing.assert_close(x1, noise)
    torch.testing.assert_close(target, noise - actions)


def test_euler_recovers_the_data_for_the_exact_velocity(generator):
    actions = torch.randn(2, 5, 7, generator=generator)
    noise = torch.randn(2, 5, 7, generator=generator)
    calls = []

    def velocity(x, t):
        calls.append(t[0].item())
        return noise - actions  # the straight-line flow's velocity is constant

    torch.testing.assert_close(euler_sample(velocity, noise, steps=10), actions)
    assert len(calls) == 10 and calls[0] == 1.0


def test_times_follow_beta_1_5_1_in_range():
    torch.manual_seed(0)
    t = sample_time(20000, (1.5, 1.0), torch.device("cpu"))
    assert t.min() >= 0.001 and t.max() <= 1.0
    assert abs(t.mean().item() - (0.999 * 1.5 / 2.5 + 0.001)) < 0.01  # Beta mean a / (a + b)
