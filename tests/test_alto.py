"""ALTO: differentiable location and crop, GAN losses, alternating steps, adversarial start, checkpoints, logging."""

import math
from contextlib import nullcontext
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F

from conftest import compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.engine.hooks import AdversarialStart
from siamtrack.engine.settings import ConfigError
from siamtrack.engine.tasks.scoremap import ScoreMapTask, response_peaks
from siamtrack.engine.tasks.alto import AltoTask, crop_patches, soft_argmax
from siamtrack.losses.gan import discriminator_loss, generator_adversarial_loss, soft_location_mse
from siamtrack.models.backbones.alexnet import AlexNet
from siamtrack.models.discriminator import PatchDiscriminator
from siamtrack.models.heads import XCorr
from siamtrack.models.siamfc import SiamFC

# Small but real: quarter-width AlexNet G, eighth-width D on 64-pixel patches.
TRAIN_OVERRIDES = ("model=alto", "model.task.discriminator.width=0.125", "model.task.patch_resolution=64")


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One intra-op thread: on the shared 2-core machine, two threads per process oversubscribe it."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def make_task(**kwargs) -> AltoTask:
    torch.manual_seed(0)
    return AltoTask(SiamFC(AlexNet(width=0.25), XCorr()), PatchDiscriminator(width=0.125), **kwargs)


def smooth_batch(b: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    """Smooth random images (so a crop's gradient w.r.t. its position is informative) with a box per pair."""
    g = torch.Generator().manual_seed(seed)

    def up(n: int, s: int) -> torch.Tensor:
        return F.interpolate(torch.rand(b, 3, n, n, generator=g) * 255, size=(s, s), mode="bilinear",
                             align_corners=False)

    box = torch.tensor([[100.0, 110.0, 40.0, 30.0], [120.0, 95.0, 30.0, 50.0]])[:b]
    return {"exemplar": up(16, 127), "search": up(32, 255), "box": box, "negative": torch.zeros(b, dtype=torch.bool)}


def optimizers(task: AltoTask, lr: float = 0.1) -> dict[str, torch.optim.Optimizer]:
    return {n: torch.optim.SGD(p, lr=lr, momentum=0.9) for n, p in task.param_groups().items()}


def params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.named_parameters()}


# ------------------------------------------------------------------ gradients
def test_adversarial_term_alone_reaches_the_generator_backbone():
    task = make_task(adv_weight=1.0, mse_weight=0.0, logistic_weight=0.0, d_steps=0)
    grads = {}

    def backward(loss, name):
        loss.backward()
        grads.update({k: p.grad for k, p in task.generator.backbone.named_parameters()})

    stats = task.train_step(smooth_batch(), optimizers(task), nullcontext, backward, step=0)
    assert stats["loss_g"] == pytest.approx(stats["loss_g_adv"])
    convs = {k: g for k, g in grads.items() if k.endswith("weight") and g is not None and g.ndim == 4}
    assert len(convs) == 5, f"every AlexNet conv must get a gradient, got {sorted(grads)}"
    for name, g in convs.items():
        assert torch.isfinite(g).all(), name
        assert g.abs().sum() > 0, f"{name}: zero gradient from the adversarial term"


def test_a_hard_argmax_crop_would_give_no_gradient():
    """The contrast the soft location exists for: argmax + crop is not connected to G."""
    task = make_task()
    batch = smooth_batch()
    logits = task.generator(batch["exemplar"], batch["search"])
    hard = response_peaks(logits, 255, 8)
    assert not crop_patches(batch["search"], hard, 127).requires_grad
    assert crop_patches(batch["search"], soft_argmax(logits, 255, 8), 127).requires_grad


# ----------------------------------------------------------- soft location
# Interior cells: on the map's outermost cells the upsampled argmax is pulled to the border.
@pytest.mark.parametrize("cell", [(1, 2), (3, 11), (15, 15), (8, 8)])
def test_soft_location_equals_hard_argmax_for_a_spike(cell):
    logits = torch.full((1, 1, 17, 17), -10.0)
    logits[0, 0, cell[0], cell[1]] = 10.0
    soft = soft_argmax(logits, 255, 8)
    hard = response_peaks(logits, 255, 8)
    assert (soft - hard).abs().max() < 1.0
    # and the cell's own position, by the label geometry
    assert soft[0].tolist() == pytest.approx([127.5 + (cell[1] - 8) * 8, 127.5 + (cell[0] - 8) * 8], abs=1e-3)


def test_soft_location_follows_a_sub_cell_peak():
    torch.manual_seed(1)
    centres = torch.rand(6, 2) * 10 + 3  # cell units, inside the map
    yy, xx = torch.meshgrid(torch.arange(17.0), torch.arange(17.0), indexing="ij")
    d2 = (xx - centres[:, 0, None, None]) ** 2 + (yy - centres[:, 1, None, None]) ** 2
    logits = (-d2 / (2 * 0.8 ** 2)).unsqueeze(1)  # log of a Gaussian: a sharp but smooth peak
    soft = soft_argmax(logits, 255, 8)
    hard = response_peaks(logits, 255, 8)
    expected = 127.5 + (centres - 8) * 8
    assert (soft - expected).abs().max() < 0.5
    # The tracker's bicubic (a = -0.75) upsampling of a steep peak is itself off by up to about a pixel.
    assert (soft - hard).abs().max() < 1.5


def test_soft_location_temperature_sharpens():
    logits = torch.zeros(1, 1, 17, 17)
    logits[0, 0, 2, 2], logits[0, 0, 2, 3] = 3.0, 2.0
    warm = soft_argmax(logits, 255, 8, temperature=10.0)
    cold = soft_argmax(logits, 255, 8, temperature=0.05)
    assert cold[0].tolist() == pytest.approx([127.5 - 6 * 8, 127.5 - 6 * 8], abs=1e-3)
    assert (warm - 127.5).abs().max() < (cold - 127.5).abs().max()


# --------------------------------------------------------------------- crop
def test_crop_at_an_integral_location_equals_an_integer_slice():
    images = torch.rand(3, 3, 255, 255, dtype=torch.float32) * 255
    corners = torch.tensor([[0, 0], [64, 64], [100, 37]])
    centres = corners.float() + 127 / 2
    crops = crop_patches(images, centres, 127)
    for i, (x0, y0) in enumerate(corners.tolist()):
        # atol in grey levels: the fp32 grid arithmetic is off by ~1e-5 px, a wrong convention by >= 0.5 px
        torch.testing.assert_close(crops[i], images[i, :, y0:y0 + 127, x0:x0 + 127], atol=1e-2, rtol=0)


def test_crop_half_a_pixel_off_is_the_mean_of_neighbours_and_has_a_gradient():
    images = torch.rand(1, 3, 64, 64) * 255
    centre = torch.tensor([[10 + 16 + 0.5, 20 + 16.0]], requires_grad=True)
    crop = crop_patches(images, centre, 32)
    mean = 0.5 * (images[0, :, 20:52, 10:42] + images[0, :, 20:52, 11:43])
    torch.testing.assert_close(crop[0], mean, atol=1e-2, rtol=0)
    crop.sum().backward()
    assert centre.grad is not None and centre.grad.abs().sum() > 0


def test_crop_resolution_resamples_the_same_region():
    images = torch.arange(64.0).repeat(64, 1)[None, None]  # value = x coordinate of the pixel
    crop = crop_patches(images, torch.tensor([[32.0, 32.0]]), 32, resolution=16)
    assert crop.shape == (1, 1, 16, 16)
    # 16 samples over x in [16, 48): pixel centres at 16 + 2 i + 1, i.e. values 16.5 + 2 i
    torch.testing.assert_close(crop[0, 0, 0], 16.5 + 2 * torch.arange(16.0), atol=1e-3, rtol=0)


# ------------------------------------------------------------------- losses
def test_discriminator_loss_on_hand_made_logits():
    real, fake = torch.tensor([2.0, -1.0]), torch.tensor([0.0, 3.0])
    sp = lambda v: math.log1p(math.exp(v))  # noqa: E731  softplus
    loss, parts = discriminator_loss(real, fake)
    assert parts["real"].item() == pytest.approx((sp(-2) + sp(1)) / 2)  # -log sigmoid(l) = softplus(-l)
    assert parts["fake"].item() == pytest.approx((sp(0) + sp(3)) / 2)  # -log(1 - sigmoid(l)) = softplus(l)
    assert loss.item() == pytest.approx(parts["real"].item() + parts["fake"].item())
    masked, _ = discriminator_loss(real, fake, weight=torch.tensor([1.0, 0.0]))
    assert masked.item() == pytest.approx(sp(-2) + math.log(2))
    assert generator_adversarial_loss(fake).item() == pytest.approx((math.log(2) + sp(-3)) / 2)
    # extreme logits stay finite (the BCE-with-logits form, not log(sigmoid))
    assert torch.isfinite(discriminator_loss(torch.tensor([-200.0]), torch.tensor([200.0]))[0])


def test_soft_location_mse_in_response_cells_and_masking():
    pred, target = torch.tensor([[10.0, 20.0], [0.0, 0.0]]), torch.tensor([[14.0, 17.0], [80.0, 80.0]])
    w = torch.tensor([1.0, 0.0])
    assert soft_location_mse(pred, target, scale=8, weight=w).item() == pytest.approx(((4 / 8) ** 2 + (3 / 8) ** 2) / 2)
    none = soft_location_mse(pred, target, scale=8, weight=torch.zeros(2))
    assert none.item() == 0.0 and torch.isfinite(none)


def test_discriminator_follows_table_3_2():
    d = PatchDiscriminator()
    convs = [m for m in d.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [64, 128, 256, 512, 1]
    assert [c.stride[0] for c in convs] == [2, 2, 1, 1, 1] and all(c.kernel_size == (3, 3) for c in convs)
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in d.modules()) == 4
    assert sum(isinstance(m, torch.nn.LeakyReLU) for m in d.modules()) == 4
    assert PatchDiscriminator(width=0.125)(torch.rand(3, 3, 127, 127) * 255).shape == (3,)


# --------------------------------------------------------- alternating steps
def test_each_step_changes_only_its_own_network():
    task = make_task(d_steps=1, g_steps=1)
    opts = optimizers(task)
    nets = task.modules()
    calls = []

    def backward(loss, name):
        other = "generator" if name == "discriminator" else "discriminator"
        before_own, before_other = params(nets[name]), params(nets[other])
        loss.backward()
        if name == "discriminator":  # fakes are detached for D's step: nothing flows into G
            assert all(p.grad is None for p in nets["generator"].parameters())
        opts[name].step()
        after_own, after_other = params(nets[name]), params(nets[other])
        assert all(torch.equal(before_other[k], after_other[k]) for k in before_other), f"{name} step moved {other}"
        assert any(not torch.equal(before_own[k], after_own[k]) for k in before_own), f"{name} step moved nothing"
        calls.append(name)

    stats = task.train_step(smooth_batch(), opts, nullcontext, backward, step=0)
    assert calls == ["discriminator", "generator"]
    assert {"loss_d", "loss_d_real", "loss_d_fake", "d_real", "d_fake", "loss_g", "loss_g_adv", "loss_g_mse",
            "loss_g_logistic", "loss"} <= set(stats)


def test_judge_keeps_real_and_fake_apart():
    task = make_task()
    task.discriminator = lambda patches: patches.mean(dim=(1, 2, 3))  # a stub D: the mean pixel
    real, fake = torch.zeros(2, 3, 8, 8), torch.ones(2, 3, 8, 8)
    r, f = task.judge(real, fake)
    assert r.tolist() == [0.0, 0.0] and f.tolist() == [1.0, 1.0]


def test_discriminator_steps_alone_learn_to_separate_real_from_fake():
    task = make_task(d_steps=1, g_steps=0)
    opts = optimizers(task, lr=0.05)
    g_before = params(task.generator)
    batch = smooth_batch()
    batch["box"] = torch.tensor([[30.0, 40.0, 30.0, 30.0], [180.0, 170.0, 30.0, 40.0]])  # far from G's centre guess
    for step in range(12):
        stats = task.train_step(batch, opts, nullcontext, lambda loss, name: (loss.backward(), opts[name].step()),
                                step)
    assert stats["d_real"] > 0.6 and stats["d_fake"] < 0.4, stats  # (D's outputs before the 12th update)
    assert "loss_g" not in stats
    assert all(torch.equal(g_before[k], v) for k, v in params(task.generator).items())


def test_step_ratio_and_adversarial_start():
    task = make_task(d_steps=2, g_steps=3)
    hook = AdversarialStart(step=5)
    trainer = SimpleNamespace(modules=task.modules(), task=task, step=0)
    hook.register(trainer)
    calls = []
    hook.before_step()
    stats = task.train_step(smooth_batch(), optimizers(task), nullcontext,
                            lambda loss, name: (loss.backward(), calls.append(name)), step=0)
    assert calls == ["discriminator"] * 2 + ["generator"] * 3
    assert "loss_g_adv" not in stats  # before adv_start: L_G has no adversarial term
    trainer.step = 5
    hook.before_step()
    stats = task.train_step(smooth_batch(), optimizers(task), nullcontext, lambda loss, name: loss.backward(), step=5)
    assert "loss_g_adv" in stats
    with pytest.raises(ValueError):
        make_task(d_steps=0, g_steps=0)
    with pytest.raises(ConfigError, match="adversarial term"):
        AdversarialStart(step=5).register(SimpleNamespace(task=ScoreMapTask(task.generator)))


def test_negative_pairs_are_left_out_of_the_adversarial_and_mse_terms():
    task = make_task(d_steps=1)
    batch = smooth_batch()
    batch["negative"] = torch.tensor([False, True])
    gen = task.generate(batch)
    assert gen.weight.tolist() == [1.0, 0.0]
    batch["box"][1] = torch.tensor([900.0, 900.0, 10.0, 10.0])  # a negative's box lies outside the crop
    _, stats = task.generator_objective(task.generate(batch), batch)
    assert math.isfinite(stats["loss_g_mse"]) and stats["loss_g_mse"] < 100


# ----------------------------------------- trainer: checkpoints, logging
@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("alto")
    trainer = build_trainer(compose_train(*TRAIN_OVERRIDES, "trainer.log_every=1", "trainer.images_every=2"),
                            root / "full")
    trainer.fit()
    return root, trainer


def test_checkpoint_holds_both_networks_and_optimisers(full_run):
    root, _ = full_run
    data = load_checkpoint(root / "full/checkpoints/step_00000004.pt")
    assert data["family"] == "alto"
    assert set(data["modules"]) == set(data["optimizers"]) == set(data["schedulers"]) == {"generator",
                                                                                          "discriminator"}
    for name in ("generator", "discriminator"):
        assert data["optimizers"][name]["state"], f"{name} optimiser has no momentum state"


def test_tensorboard_has_gan_scalars_and_real_fake_images(full_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    root, _ = full_run
    acc = EventAccumulator(str(root / "full/tb"), size_guidance={"images": 0})
    acc.Reload()
    scalars = set(acc.Tags()["scalars"])
    for tag in ("loss_d", "loss_d_real", "loss_d_fake", "d_real", "d_fake", "loss_g", "loss_g_adv", "loss_g_mse",
                "loss_g_logistic", "grad_norm_generator", "grad_norm_discriminator"):
        assert f"train/{tag}" in scalars, tag
    assert {"val/d_real", "val/d_fake", "val/peak_error_px"} <= scalars
    images = set(acc.Tags()["images"])
    assert any("real_fake" in t for t in images) and any("pairs" in t for t in images), images
