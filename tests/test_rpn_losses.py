"""SiamRPN losses with hand-made predictions and targets."""

import math

import pytest
import torch

from siamtrack.losses.rpn import rpn_cls_loss, rpn_loss, rpn_reg_loss


def nll(logit_bg: float, logit_fg: float, cls: int) -> float:
    """−log softmax(bg, fg)[cls], by hand."""
    z = math.log(math.exp(logit_bg) + math.exp(logit_fg))
    return z - (logit_fg if cls == 1 else logit_bg)


def test_cls_loss_hand_value_and_channel_order():
    # k = 2 anchors, R = 1: channels (bg a0, bg a1, fg a0, fg a1); anchor 0 positive, anchor 1 negative.
    cls = torch.tensor([0.5, -1.0, 2.0, 0.3]).reshape(1, 4, 1, 1)
    labels = torch.tensor([[1, 0]])
    expected = 0.5 * nll(0.5, 2.0, 1) + 0.5 * nll(-1.0, 0.3, 0)
    assert rpn_cls_loss(cls, labels).item() == pytest.approx(expected, rel=1e-6)


def test_cls_loss_reads_anchor_major_rows():
    # k = 2, R = 2: row a·4 + y·2 + x. A confident foreground at anchor 1, cell (y=1, x=0) → row 6.
    cls = torch.zeros(1, 4, 2, 2)
    cls[0, 2 + 1, 1, 0] = 20.0  # fg channel of anchor 1
    labels = torch.full((1, 8), -1)
    labels[0, 6] = 1
    assert rpn_cls_loss(cls, labels).item() == pytest.approx(0.5 * nll(0.0, 20.0, 1), abs=1e-7)
    labels[0, 6], labels[0, 2] = -1, 1  # the same cell for anchor 0 is an even guess
    assert rpn_cls_loss(cls, labels).item() == pytest.approx(0.5 * math.log(2), rel=1e-6)


def test_cls_loss_balances_classes_pooled_over_the_batch_and_ignores_minus_one():
    cls = torch.zeros(2, 2, 1, 3)  # k = 1, R = 1×3 → A = 3; all logits 0: every NLL is log 2
    cls[1, 1, 0, 2] = 5.0          # only touches an ignored anchor
    labels = torch.tensor([[1, 0, 0], [0, 0, -1]])
    assert rpn_cls_loss(cls, labels).item() == pytest.approx(math.log(2), rel=1e-6)
    # one class absent: its half is 0 (pysot)
    assert rpn_cls_loss(cls, torch.tensor([[0, 0, 0], [0, 0, -1]])).item() == pytest.approx(0.5 * math.log(2))


def test_reg_loss_hand_values_for_smooth_l1_and_l1():
    # k = 1, R = 1×2 → A = 2; loc channels (dx, dy, dw, dh); only anchor 1 is positive.
    loc = torch.tensor([[0.0, 0.05], [0.0, -2.0], [0.0, 0.5], [9.0, 0.0]]).reshape(1, 4, 1, 2)
    deltas = torch.zeros(1, 2, 4)
    labels = torch.tensor([[0, 1]])
    errs = [0.05, -2.0, 0.5, 0.0]  # anchor 1's errors; anchor 0's 9.0 must not count
    sigma = 3.0

    def smooth(x):
        return 0.5 * sigma ** 2 * x * x if abs(x) < 1 / sigma ** 2 else abs(x) - 0.5 / sigma ** 2

    assert rpn_reg_loss(loc, deltas, labels, "smooth_l1", sigma).item() == pytest.approx(sum(map(smooth, errs)))
    assert rpn_reg_loss(loc, deltas, labels, "l1").item() == pytest.approx(sum(abs(e) for e in errs))
    sigma = 1.0
    assert rpn_reg_loss(loc, deltas, labels, "smooth_l1", sigma).item() == pytest.approx(sum(map(smooth, errs)))


def test_reg_loss_is_normalised_by_the_number_of_positives():
    loc = torch.ones(2, 4, 1, 3)  # every coordinate off by 1 → L1 of 4 per positive
    labels = torch.tensor([[1, 1, 0], [1, -1, -1]])
    assert rpn_reg_loss(loc, torch.zeros(2, 3, 4), labels, "l1").item() == pytest.approx(4.0)


def test_reg_loss_without_positives_is_zero_with_a_gradient():
    loc = torch.randn(1, 4, 2, 2, requires_grad=True)
    loss = rpn_reg_loss(loc, torch.zeros(1, 4, 4), torch.zeros(1, 4, dtype=torch.long))
    loss.backward()
    assert loss.item() == 0.0 and loc.grad is not None and not loc.grad.any()


def test_total_is_cls_plus_lambda_reg():
    torch.manual_seed(0)
    cls, loc = torch.randn(2, 10, 3, 3), torch.randn(2, 20, 3, 3)
    labels = torch.randint(-1, 2, (2, 45))
    deltas = torch.randn(2, 45, 4)
    total, c, r = rpn_loss(cls, loc, labels, deltas, reg_weight=1.2)
    assert total.item() == pytest.approx(c.item() + 1.2 * r.item(), rel=1e-6)
    assert c.item() == pytest.approx(rpn_cls_loss(cls, labels).item())
    assert r.item() == pytest.approx(rpn_reg_loss(loc, deltas, labels).item())


def test_pair_weighting_gives_every_pair_with_positives_the_same_weight():
    # k = 1, R = 1×3 → A = 3. Pair 0: three positives, L1 4 each; pair 1: one positive, L1 8;
    # pair 2: a negative pair (no positive), whose huge targets must not leak in.
    loc = torch.stack([torch.ones(4, 1, 3), 2 * torch.ones(4, 1, 3), torch.zeros(4, 1, 3)])
    labels = torch.tensor([[1, 1, 1], [1, -1, 0], [0, 0, 0]])
    deltas = torch.zeros(3, 3, 4)
    deltas[2] = float("inf")
    assert rpn_reg_loss(loc, deltas, labels, "l1", weighting="batch").item() == pytest.approx((3 * 4 + 8) / 4)
    assert rpn_reg_loss(loc, deltas, labels, "l1", weighting="pair").item() == pytest.approx((4 + 8) / 2)

    cls = torch.zeros(3, 2, 1, 3)  # bg logits 0; fg logit 2 on pair 1's positive, 0 elsewhere
    cls[1, 1, 0, 0] = 2.0
    neg = 0.5 * nll(0.0, 0.0, 0)   # every negative is an even guess
    pos0, pos1 = nll(0.0, 0.0, 1), nll(0.0, 2.0, 1)
    assert rpn_cls_loss(cls, labels, "batch").item() == pytest.approx(neg + 0.5 * (3 * pos0 + pos1) / 4, rel=1e-6)
    assert rpn_cls_loss(cls, labels, "pair").item() == pytest.approx(neg + 0.5 * (pos0 + pos1) / 2, rel=1e-6)


def test_pair_weighted_regression_gradient_stays_on_the_positives():
    loc = torch.randn(2, 4, 1, 3, requires_grad=True)
    labels = torch.tensor([[1, 0, -1], [0, 1, 1]])
    deltas = torch.full((2, 3, 4), float("inf"))
    deltas[labels == 1] = 0.0
    loss = rpn_reg_loss(loc, deltas, labels, weighting="pair")
    loss.backward()
    assert torch.isfinite(loss)
    grad = loc.grad.reshape(2, 4, 3)
    assert grad[0, :, 0].abs().sum() > 0 and grad[1, :, 1:].abs().sum() > 0
    assert not grad[0, :, 1:].any() and not grad[1, :, 0].any()


def test_losses_reject_bad_inputs():
    with pytest.raises(ValueError, match="reg_loss"):
        rpn_reg_loss(torch.zeros(1, 4, 1, 1), torch.zeros(1, 1, 4), torch.ones(1, 1, dtype=torch.long), "l2")
    with pytest.raises(ValueError, match="weighting"):
        rpn_reg_loss(torch.zeros(1, 4, 1, 1), torch.zeros(1, 1, 4), torch.ones(1, 1, dtype=torch.long),
                     weighting="anchor")
    no_positive = torch.zeros(1, 1, dtype=torch.long)  # refused even when nothing would be averaged
    with pytest.raises(ValueError, match="weighting"):
        rpn_reg_loss(torch.zeros(1, 4, 1, 1), torch.zeros(1, 1, 4), no_positive, weighting="anchor")
    with pytest.raises(ValueError, match="weighting"):
        rpn_cls_loss(torch.zeros(1, 2, 1, 1), no_positive, "anchor")
    with pytest.raises(ValueError, match="anchors"):
        rpn_cls_loss(torch.zeros(1, 2, 2, 2), torch.zeros(1, 5, dtype=torch.long))
