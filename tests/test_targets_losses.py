"""Score-map labels, balancing weights and the logistic loss against hand-computed values."""

import math

import pytest
import torch

from siamtrack.losses import balanced_logistic_loss
from siamtrack.targets.score_maps import balanced_weights, cell_positions, score_map_labels

S, R, K = 255, 17, 8


def centred_box(dx: float = 0.0, dy: float = 0.0, w: float = 40.0, h: float = 30.0) -> torch.Tensor:
    return torch.tensor([[S / 2 + dx - w / 2, S / 2 + dy - h / 2, w, h]])


def slow_labels(box, radius):
    """Reference: loop over cells, Euclidean distance in crop pixels."""
    cx, cy = box[0] + box[2] / 2, box[1] + box[3] / 2
    out = torch.zeros(R, R)
    for i in range(R):
        for j in range(R):
            x, y = S / 2 + (j - (R - 1) / 2) * K, S / 2 + (i - (R - 1) / 2) * K
            out[i, j] = float(math.hypot(x - cx, y - cy) <= radius)
    return out


def test_central_cell_is_on_crop_centre():
    pos = cell_positions(R, S, K)
    assert pos[R // 2].item() == pytest.approx(S / 2)
    assert (pos[1:] - pos[:-1]).eq(K).all()


def test_centred_target_radius_16_gives_13_positives_in_a_disc():
    labels = score_map_labels(centred_box(), R, S, K, radius=16)[0, 0]
    # cells (i, j) with 8·sqrt(i² + j²) ≤ 16: the centre, 4 at distance 1, 4 at 2, 4 diagonals at √2
    assert labels.sum().item() == 13
    assert labels[8, 8] == 1 and labels[8, 10] == 1 and labels[9, 9] == 1
    assert labels[10, 9] == 0 and labels[8, 11] == 0


@pytest.mark.parametrize("radius, count", [(0, 1), (8, 5), (12, 9), (16, 13), (24, 29)])
def test_positive_counts_for_radius(radius, count):
    # 24 px = 3 cells: i² + j² ≤ 9 → 29 cells (1 + 4·3 on axes + 4·(1,1) + 8·(1,2) + 4·(2,2)).
    assert score_map_labels(centred_box(), R, S, K, radius)[0, 0].sum().item() == count


def test_shifted_target_moves_the_disc():
    labels = score_map_labels(centred_box(dx=16, dy=-8), R, S, K, radius=16)[0, 0]
    assert labels.sum().item() == 13
    assert labels[7, 10] == 1 and labels[8, 8] == 0  # new centre at row 8-1, column 8+2


@pytest.mark.parametrize("dx, dy, radius", [(4.0, 0.0, 16), (3.3, -11.7, 16), (-20.0, 5.5, 12), (0.0, 0.0, 7.99)])
def test_labels_match_slow_reference(dx, dy, radius):
    box = centred_box(dx, dy)
    fast = score_map_labels(box, R, S, K, radius)[0, 0]
    assert torch.equal(fast, slow_labels(box[0].tolist(), radius))


def test_balanced_weights_give_each_class_half():
    labels = score_map_labels(torch.cat([centred_box(), centred_box(dx=40)]), R, S, K, 16)
    w = balanced_weights(labels)
    for b in range(2):
        pos = labels[b] > 0
        assert w[b][pos].sum().item() == pytest.approx(0.5)
        assert w[b][~pos].sum().item() == pytest.approx(0.5)
        assert w[b][pos][0].item() == pytest.approx(0.5 / 13)
        assert w[b][~pos][0].item() == pytest.approx(0.5 / (R * R - 13))


def test_map_without_positives_puts_all_weight_on_negatives():
    labels = torch.zeros(1, 1, R, R)
    w = balanced_weights(labels)
    assert w.sum().item() == pytest.approx(1.0)
    assert torch.allclose(w, torch.full_like(w, 1 / (R * R)))


def test_loss_on_zero_logits_is_log2():
    labels = score_map_labels(torch.cat([centred_box(), centred_box(dx=-30, dy=12)]), R, S, K, 16)
    loss = balanced_logistic_loss(torch.zeros(2, 1, R, R), labels, balanced_weights(labels))
    assert loss.item() == pytest.approx(math.log(2))


def test_loss_on_hand_made_logits():
    logits = torch.tensor([[[[2.0, -1.0], [0.0, 3.0]]]])
    labels = torch.tensor([[[[1.0, 0.0], [0.0, 0.0]]]])
    w = balanced_weights(labels)
    # positive: 0.5·log(1 + e^-2); negatives (label 0 → log(1 + e^v)) share 0.5 equally
    expected = 0.5 * math.log(1 + math.exp(-2)) + 0.5 / 3 * (
        math.log(1 + math.exp(-1)) + math.log(2) + math.log(1 + math.exp(3)))
    assert balanced_logistic_loss(logits, labels, w).item() == pytest.approx(expected, rel=1e-6)


def test_pm1_logistic_form_equals_balanced_bce():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 1, R, R, generator=g) * 4
    boxes = torch.cat([centred_box(), centred_box(dx=10, dy=10), centred_box(dx=-25)])
    labels = score_map_labels(boxes, R, S, K, 16)
    w = balanced_weights(labels)
    y = 2 * labels - 1  # ±1 labels of eq. 3.3
    pm1 = (torch.log1p(torch.exp(-y * logits)) * w).flatten(1).sum(1).mean()
    assert balanced_logistic_loss(logits, labels, w).item() == pytest.approx(pm1.item(), rel=1e-6)


def test_loss_is_finite_for_extreme_logits():
    labels = score_map_labels(centred_box(), R, S, K, 16)
    logits = torch.full((1, 1, R, R), 1e4)
    loss = balanced_logistic_loss(logits, labels, balanced_weights(labels))
    assert torch.isfinite(loss) and loss.item() == pytest.approx(0.5 * 1e4, rel=1e-3)
