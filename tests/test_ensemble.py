"""The similarity/dissimilarity ensemble: inverted labels, eq. 3.7, independent training."""

import contextlib
import copy
import math
from functools import partial

import pytest
import torch
from hydra.utils import instantiate

from conftest import compose_train
from siamtrack.engine.tasks.scoremap import ScoreMapTask
from siamtrack.engine.tasks.scoremap import EnsembleTask
from siamtrack.losses import balanced_logistic_loss
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.backbones.base import Backbone, FeatureInfo
from siamtrack.models.ensemble import SiamEnsemble, ensemble_response
from siamtrack.models.heads import XCorr
from siamtrack.models.siamfc import SiamFC
from siamtrack.targets.score_maps import balanced_weights, inverted_labels, score_map_labels


class Pixels(Backbone):
    """The image's first channel as a 1-channel, stride-1 'embedding': correlations by hand."""

    feature_info = [FeatureInfo("pixels", 1, 1)]

    def feature_size(self, input_size, layer=None):
        return input_size

    def forward_intermediates(self, x, layers):
        return {"pixels": x[:, :1]}


def tiny_ensemble(seed: int = 0) -> SiamEnsemble:
    torch.manual_seed(seed)
    return SiamEnsemble.twins(partial(AlexNet, width=0.125), partial(XCorr, out_scale=0.001))


def random_batch(n: int = 2, search: int = 143, seed: int = 0) -> dict:  # 3x3 maps: cheap
    g = torch.Generator().manual_seed(seed)
    box = torch.tensor([[search / 2 - 20 + 12, search / 2 - 15 - 8, 40.0, 30.0]]).repeat(n, 1)
    return {"exemplar": torch.rand(n, 3, 127, 127, generator=g) * 255,
            "search": torch.rand(n, 3, search, search, generator=g) * 255, "box": box}


def test_inverted_labels_are_one_minus_labels_with_the_same_balancing():
    boxes = torch.tensor([[100.0, 90.0, 40.0, 30.0], [127.5 - 20, 127.5 - 15, 40.0, 30.0]])
    labels = score_map_labels(boxes, 17, 255, 8, radius=16)
    inv = inverted_labels(labels)
    assert torch.equal(inv, 1 - labels) and set(inv.unique().tolist()) == {0.0, 1.0}
    assert torch.equal(balanced_weights(inv), balanced_weights(labels))
    # DN's loss on its logits d with inverted labels is SN's loss on -d: the same task, mirrored
    d = torch.randn(2, 1, 17, 17)
    w = balanced_weights(labels)
    assert balanced_logistic_loss(d, inv, w).item() == pytest.approx(balanced_logistic_loss(-d, labels, w).item())


def test_combined_response_follows_eq_3_7_on_a_constructed_example():
    """SN and DN identical but for the sign of their output: r ≈ +2 on the target, 0 half on it, −2 off it."""
    sn = SiamFC(Pixels(), XCorr(out_scale=0.1, learn_bias=False))
    dn = SiamFC(Pixels(), XCorr(out_scale=-0.1, learn_bias=False))
    model = SiamEnsemble(sn, dn)
    z = torch.ones(1, 3, 8, 8)                 # the target: an 8x8 bright square
    x = -torch.ones(1, 3, 32, 32)              # on a dark background ...
    x[:, :, 4:12, 16:24] = 1.0                 # ... with its top-left corner at (4, 16)
    r, s, d = model(z, x)
    assert r.shape == s.shape == d.shape == (1, 1, 25, 25)
    assert torch.allclose(r, torch.tanh(s / 2) - torch.tanh(d / 2)) and torch.equal(d, -s)
    assert r[0, 0, 4, 16].item() == pytest.approx(2 * math.tanh(3.2)) and r[0, 0, 4, 16] > 1.99   # full overlap
    assert r[0, 0, 4, 12].item() == pytest.approx(0.0, abs=1e-6)                                 # half overlap
    assert r[0, 0, 20, 0] < -1.99                                                                # background
    assert r.max() <= 2 and r.min() >= -2 and r.flatten().argmax().item() == 4 * 25 + 16


def test_ensemble_response_is_bounded_and_monotone():
    v = torch.linspace(-50, 50, 101).view(1, 1, 1, -1)
    r = ensemble_response(v, -v)
    assert (r[..., 1:] >= r[..., :-1]).all() and r.max() <= 2 and r.min() >= -2
    assert ensemble_response(torch.zeros(1), torch.zeros(1)).item() == 0.0


def test_branches_shapes_and_independent_initialisation():
    model = tiny_ensemble().eval()
    assert model.total_stride == 8 and model.response_size(127, 255) == 17
    with torch.no_grad():
        k_sn, k_dn = model.template_branch(torch.rand(1, 3, 127, 127) * 255)
        r, s, d = model.search_branch(torch.rand(3, 3, 255, 255) * 255, k_sn, k_dn)
    assert k_sn.shape == k_dn.shape and k_sn.shape[-1] == 6
    assert r.shape == s.shape == d.shape == (3, 1, 17, 17)
    w_sn, w_dn = model.similarity.backbone.conv1[0].weight, model.dissimilarity.backbone.conv1[0].weight
    assert not torch.equal(w_sn, w_dn), "SN and DN must start from different random weights"
    with pytest.raises(ValueError, match="stride"):
        SiamEnsemble(model.similarity, SiamFC(Pixels(), XCorr()))


def sgd(params):
    return torch.optim.SGD(params, lr=1e-3, momentum=0.9)


def test_two_optimisers_train_each_net_exactly_as_if_it_were_alone():
    model = tiny_ensemble()
    alone = copy.deepcopy(model.similarity)      # SN trained by itself with SiamFC's task
    dn_before = copy.deepcopy(model.dissimilarity.state_dict())
    task = EnsembleTask(model)
    groups = task.param_groups()
    assert set(groups) == {"sn", "dn"}
    ids = {name: {id(p) for p in ps} for name, ps in groups.items()}
    assert not ids["sn"] & ids["dn"] and ids["sn"] | ids["dn"] == {id(p) for p in model.parameters()}
    opts = {name: sgd(ps) for name, ps in groups.items()}
    solo_task = ScoreMapTask(alone)
    solo_opt = {"model": sgd(alone.parameters())}

    def backward(optimizers):
        return lambda loss, name: (loss.backward(), optimizers[name].step())

    for step in range(2):
        batch = random_batch(seed=step)
        stats = task.train_step(batch, opts, contextlib.nullcontext, backward(opts), step)
        solo_task.train_step(batch, solo_opt, contextlib.nullcontext, backward(solo_opt), step)
    assert stats["loss"] == pytest.approx(stats["loss_sn"] + stats["loss_dn"])
    for (name, a), b in zip(model.similarity.state_dict().items(), alone.state_dict().values()):
        assert torch.allclose(a.float(), b.float(), rtol=1e-5, atol=1e-6), name
    changed = [k for k, v in model.dissimilarity.state_dict().items()
               if v.is_floating_point() and not torch.equal(v, dn_before[k])]
    assert "backbone.conv1.0.weight" in changed, "DN must train too"


def test_one_optimiser_variant_and_config():
    cfg = compose_train("model=ensemble")
    model = instantiate(cfg.model.net)
    assert isinstance(model, SiamEnsemble) and cfg.model.family == "ensemble"
    # experiment=tiny's backbone width reaches both nets through the twins factory
    assert model.similarity.backbone.out_channels == model.dissimilarity.backbone.out_channels == 32
    assert model.similarity.head.out_scale == -model.dissimilarity.head.out_scale > 0  # DN: opposite sign
    task = instantiate(cfg.model.task)(model=model)
    assert isinstance(task, EnsembleTask) and set(task.param_groups()) == {"sn", "dn"}
    single = EnsembleTask(model, separate_optimizers=False)
    assert set(single.param_groups()) == {"model"} and {t.optimizer for t in single.terms} == {"model"}


def test_tensorboard_images_show_the_combined_response():
    task = EnsembleTask(tiny_ensemble().eval())
    grid = task.images(random_batch())["pairs"]
    assert grid.shape == (2, 3, 143, 3 * 143) and grid.min() >= 0 and grid.max() <= 1
