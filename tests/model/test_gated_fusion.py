import torch

from selvla.model.gated_fusion import GatedChannelFusion


def test_shapes_and_gamma_initialised_to_one(generator):
    fusion = GatedChannelFusion(num_routed=3, width=8)
    assert torch.equal(fusion.gamma, torch.ones(3, 8))
    out = fusion(
        torch.randn(2, 5, 8, generator=generator),
        torch.randn(2, 3, 5, 8, generator=generator),
        torch.rand(2, 3),
    )
    assert out.shape == (2, 5, 8)


def test_gating_is_gamma_times_weight_times_features(generator):
    fusion = GatedChannelFusion(num_routed=2, width=4)
    with torch.no_grad():
        fusion.gamma.copy_(torch.rand(2, 4, generator=generator))
    anchor = torch.randn(1, 3, 4, generator=generator)
    routed = torch.randn(1, 2, 3, 4, generator=generator)
    weights = torch.tensor([[0.3, 0.7]])
    gated = fusion.gamma[None, :, None] * weights[:, :, None, None] * routed
    expected = fusion.project(torch.cat([anchor, gated[:, 0], gated[:, 1]], dim=-1))
    torch.testing.assert_close(fusion(anchor, routed, weights), expected)


def test_a_zero_weight_view_contributes_exactly_nothing(generator):
    fusion = GatedChannelFusion(num_routed=3, width=8)
    anchor = torch.randn(2, 4, 8, generator=generator)
    routed = torch.randn(2, 3, 4, 8, generator=generator)
    weights = torch.tensor([[0.5, 0.0, 0.5], [1.0, 0.0, 0.0]])
    blanked = routed.clone()
    blanked[:, 1] = 0
    blanked[1, 2] = 0
    assert torch.equal(fusion(anchor, routed, weights), fusion(anchor, blanked, weights))


def test_passing_the_anchor_through_returns_the_anchor_tokens(generator):
    fusion = GatedChannelFusion(num_routed=3, width=8)
    fusion.pass_anchor_through()
    anchor = torch.randn(2, 5, 8, generator=generator)
    routed = torch.randn(2, 3, 5, 8, generator=generator)
    # F_fused = [I | 0 0 0] [F_anchor ; γ w F_routed] + 0 = F_anchor, whatever the weights.
    assert torch.equal(fusion(anchor, routed, torch.rand(2, 3, generator=generator)), anchor)
    assert torch.equal(fusion.gamma, torch.ones(3, 8))  # the gating itself is untouched
