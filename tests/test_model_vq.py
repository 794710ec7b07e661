"""VQ: nearest neighbour, straight-through gradient, EMA codebook, dead-code revival."""
from __future__ import annotations

import torch

from signgen.model.vq import VectorQuantizer


def test_nearest_code_and_straight_through_gradient() -> None:
    vq = VectorQuantizer(4, 2, revive_every=0)
    vq.embedding.copy_(torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0]]))
    vq.eval()
    z = torch.tensor([[[0.9, 0.1], [0.1, 0.8], [4.0, 4.5]]], requires_grad=True)
    out = vq(z)
    assert out.indices.tolist() == [[1, 2, 3]]
    assert torch.allclose(out.quantized, vq.embedding[[1, 2, 3]].unsqueeze(0))
    # straight-through: d(sum q)/dz is the identity
    out.quantized.sum().backward()
    assert torch.allclose(z.grad, torch.ones_like(z))


def test_commitment_pulls_encoder_only() -> None:
    vq = VectorQuantizer(2, 2, beta=0.25, revive_every=0)
    vq.embedding.copy_(torch.tensor([[0.0, 0.0], [3.0, 3.0]]))
    vq.eval()
    z = torch.tensor([[[1.0, 0.0]]], requires_grad=True)
    out = vq(z)
    assert abs(float(out.commit_loss) - 0.25 * 1.0 / 2) < 1e-6  # beta * mean sq error
    out.commit_loss.backward()
    assert z.grad[0, 0, 0] > 0  # towards the code at the origin


def test_ema_moves_codes_towards_assigned_vectors() -> None:
    torch.manual_seed(0)
    vq = VectorQuantizer(2, 2, decay=0.9, revive_every=0)
    vq.embedding.copy_(torch.tensor([[0.0, 0.0], [10.0, 10.0]]))
    vq.embed_sum.copy_(vq.embedding)
    vq.train()
    target = torch.tensor([1.0, 1.0])
    for _ in range(60):
        vq(target.expand(1, 8, 2).clone())
    assert torch.allclose(vq.embedding[0], target, atol=1e-2)
    # an unused code stays (until revival resets it)
    assert torch.allclose(vq.embedding[1], torch.tensor([10.0, 10.0]), atol=0.1)
    # frozen codebook (stage 2) does not move
    vq.update_codebook = False
    before = vq.embedding.clone()
    vq(torch.full((1, 8, 2), 3.0))
    assert torch.equal(before, vq.embedding)


def test_dead_codes_are_revived_from_batch_outputs_every_50_updates() -> None:
    torch.manual_seed(0)
    vq = VectorQuantizer(8, 3, revive_every=50)
    vq.train()
    batch = torch.randn(1, 16, 3) * 0.01 + 7.0  # all far from the random codebook
    for step in range(49):
        vq(batch)
    old = vq.embedding.clone()
    used_before = set(vq(batch).indices.flatten().tolist())  # 50th update revives
    assert vq.last_revived == 8 - len(used_before) > 0
    dead = torch.tensor([k not in used_before for k in range(8)])
    dist = torch.cdist(vq.embedding, batch[0]).min(dim=1).values
    assert (dist[dead] < 0.1).all(), "revived codes sit on encoder outputs of the batch"
    assert (torch.cdist(old[dead], batch[0]).min(dim=1).values > 1.0).all()
    assert float(vq.usage.sum()) == 0.0  # usage counter restarted


def test_usage_entropy_and_perplexity() -> None:
    vq = VectorQuantizer(4, 1, revive_every=0)
    vq.embedding.copy_(torch.tensor([[0.0], [10.0], [20.0], [30.0]]))
    vq.eval()
    even = vq(torch.tensor([[[0.0], [10.0], [20.0], [30.0]]]))
    single = vq(torch.zeros(1, 4, 1))
    assert abs(float(even.perplexity) - 4.0) < 1e-4
    assert abs(float(single.perplexity) - 1.0) < 1e-4
    assert float(even.entropy) > float(single.entropy)
