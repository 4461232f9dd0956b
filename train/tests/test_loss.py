"""The loss ignores unlabeled cells and averages over labelled ones."""

import torch

from semgrid_train.train import masked_cross_entropy


def logits_and_target(seed=0):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(2, 12, 5, 7, generator=g)
    target = torch.randint(0, 12, (2, 5, 7), generator=g)
    target[0, :2] = 255
    target[1, :, 3:] = 255
    return logits, target


def test_unlabeled_cells_change_nothing():
    logits, target = logits_and_target()
    base = masked_cross_entropy(logits, target)
    other = logits.clone()
    unl = (target == 255).unsqueeze(1).expand_as(other)
    other[unl] = torch.randn(int(unl.sum())) * 100
    assert torch.equal(masked_cross_entropy(other, target), base)
    # The gradient there is zero.
    x = logits.clone().requires_grad_(True)
    masked_cross_entropy(x, target).backward()
    assert torch.count_nonzero(x.grad[unl]) == 0
    assert torch.count_nonzero(x.grad[~unl]) > 0


def test_mean_over_labelled_cells_by_hand():
    logits, target = logits_and_target(1)
    total, n = 0.0, 0
    for b in range(2):
        for r in range(5):
            for c in range(7):
                t = int(target[b, r, c])
                if t == 255:
                    continue
                z = logits[b, :, r, c].double()
                total += float(torch.logsumexp(z, 0) - z[t])
                n += 1
    assert abs(float(masked_cross_entropy(logits, target)) - total / n) < 1e-5


def test_class_weights_multiply_each_cell_term():
    logits, target = logits_and_target(2)
    w = torch.ones(12)
    w[3] = 4.0
    lab = target != 255
    nll = torch.nn.functional.cross_entropy(logits, torch.where(lab, target, 0), reduction="none")
    want = ((nll * torch.where(target == 3, 4.0, 1.0)) * lab).sum() / lab.sum()
    assert torch.allclose(masked_cross_entropy(logits, target, w), want)


def test_no_labelled_cell_gives_zero_with_gradient():
    logits = torch.randn(1, 12, 3, 3, requires_grad=True)
    loss = masked_cross_entropy(logits, torch.full((1, 3, 3), 255))
    assert float(loss.detach()) == 0.0
    loss.backward()
    assert logits.grad is not None
