"""The synthetic pair generators: determinism, worker/rank independence, effects, negatives, geometry."""

import hashlib

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from siamtrack.data.augment import Effect, crop_pair
from siamtrack.data.sequences import ATTRIBUTES, ATTRIBUTES_V2, render_sequence, synthetic_benchmark
from siamtrack.data.synthetic import CURRICULUM_EFFECTS, PairConfig, SyntheticPairs, draw_frames, render_pair
from siamtrack.data.synthetic_v1 import PairConfigV1, SyntheticPairsV1, render_pair_v1
from siamtrack.engine.sampler import StepBatchSampler
from siamtrack.targets.score_maps import score_map_labels

SMALL = dict(frame_size=(160, 160), target_size=(16.0, 40.0), clutter=(1, 3))
OFF = Effect(0.0, 0.0)
ALL_OFF = dict(motion=OFF, camera=OFF, scale=OFF, aspect=OFF, rotation=OFF, deformation=OFF, occlusion=OFF,
               distractors=OFF, illumination=OFF, blur=OFF, noise=OFF, jpeg=OFF, grayscale_prob=0.0,
               negative_prob=0.0)


def digest(t: torch.Tensor) -> str:
    return hashlib.sha1(t.numpy().tobytes()).hexdigest()


def test_item_is_a_pure_function_of_seed_and_index():
    ds = SyntheticPairs(seed=3, length=10, **SMALL)
    a, b = ds[4], SyntheticPairs(seed=3, length=10, **SMALL)[4]
    assert set(a) == {"exemplar", "search", "box", "negative"}
    for k in a:
        assert torch.equal(a[k], b[k])
    assert not torch.equal(ds[4]["search"], ds[5]["search"])
    assert not torch.equal(ds[4]["search"], SyntheticPairs(seed=4, length=10, **SMALL)[4]["search"])


def test_shapes_ranges_and_box_near_the_centre():
    cfg = PairConfig(search_size=239, shift=4.0, negative_prob=0.0, **SMALL)
    for i in range(6):
        pair = render_pair(0, i, cfg)
        assert pair["exemplar"].shape == (127, 127, 3) and pair["exemplar"].dtype == np.uint8
        assert pair["search"].shape == (239, 239, 3) and not pair["negative"]
        x, y, w, h = pair["box"]
        assert w > 0 and h > 0
        # the crop is centred on the target up to the ±4 px shift
        assert abs(x + w / 2 - 239 / 2) <= 4 + 1e-6 and abs(y + h / 2 - 239 / 2) <= 4 + 1e-6


def test_large_shift_puts_targets_off_centre_for_rpn_style_training():
    cfg = PairConfig(shift=64.0, negative_prob=0.0, **SMALL)
    offsets = np.array([np.abs(render_pair(1, i, cfg)["box"][:2] + render_pair(1, i, cfg)["box"][2:] / 2 - 127.5)
                        for i in range(8)])
    assert offsets.max() > 20 and offsets.max() <= 64 + 1e-6


def test_negative_pairs_lie_outside_the_crop_and_give_all_negative_labels():
    ds = SyntheticPairs(seed=2, length=6, negative_prob=1.0, **SMALL)
    items = [ds[i] for i in range(6)]
    assert all(bool(it["negative"]) for it in items)
    boxes = torch.stack([it["box"] for it in items])
    assert torch.all(boxes[:, 0] + boxes[:, 2] < 0) and torch.all(boxes[:, 1] + boxes[:, 3] < 0)
    # any task that labels from the box alone sees no positive cell
    assert score_map_labels(boxes, 17, 255, 8, 16.0).sum() == 0
    pos = SyntheticPairs(seed=2, length=6, negative_prob=0.0, **SMALL)
    assert not any(bool(pos[i]["negative"]) for i in range(3))


def test_swap_trades_the_target_poses_of_positive_pairs_only():
    def drawn(swap_prob: float, **kw) -> dict:
        cfg = PairConfig(swap_prob=swap_prob, scale=Effect(1.0, 0.4), aspect=Effect(1.0, 0.4), **SMALL, **kw)
        return draw_frames(9, 3, cfg)[0]

    plain, swapped = drawn(0.0, negative_prob=0.0), drawn(1.0, negative_prob=0.0)
    assert np.abs(np.log(plain["box_x"][2:] / plain["box_z"][2:])).max() > 0.1  # the pose changed
    # sizes trade frames (positions do not, hence a pixel of rounding) ...
    np.testing.assert_allclose(swapped["box_z"][2:], plain["box_x"][2:], atol=1.0)
    np.testing.assert_allclose(swapped["box_x"][2:], plain["box_z"][2:], atol=1.0)
    assert not np.array_equal(swapped["frames"][0], plain["frames"][0])
    # ... and a negative pair, whose search frame has no target, is left alone
    neg, neg_swapped = drawn(0.0, negative_prob=1.0), drawn(1.0, negative_prob=1.0)
    assert neg["box_x"] is None and neg_swapped["box_x"] is None
    assert all(np.array_equal(a, b) for a, b in zip(neg["frames"], neg_swapped["frames"]))


def test_every_effect_changes_the_pair_and_off_means_off():
    base = SyntheticPairs(seed=5, length=4, **SMALL, **ALL_OFF)
    plain = base[1]
    for name in ("illumination", "blur", "noise", "jpeg", "scale", "rotation", "deformation", "occlusion"):
        on = SyntheticPairs(seed=5, length=4, **SMALL, **{**ALL_OFF, name: Effect(1.0, 1.0 if name != "noise" else 8)})
        assert not torch.equal(on[1]["search"], plain["search"]), name
    grey = SyntheticPairs(seed=5, length=4, **SMALL, **{**ALL_OFF, "grayscale_prob": 1.0})[1]["search"]
    assert torch.equal(grey[0], grey[1]) and torch.equal(grey[1], grey[2])


def test_dataloader_workers_give_the_same_batches_as_the_main_process_and_never_repeat_pairs():
    ds = SyntheticPairs(seed=1, length=8, **SMALL)
    serial = list(DataLoader(ds, batch_size=4, num_workers=0))
    parallel = list(DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context="spawn"))
    for s, p in zip(serial, parallel):
        for k in s:
            assert torch.equal(s[k], p[k]), k
    hashes = [digest(x) for b in parallel for x in b["search"]]
    assert len(set(hashes)) == len(hashes), "two workers rendered the same pair"


def test_ddp_ranks_draw_different_pairs():
    ds = SyntheticPairs(seed=1, length=64, **SMALL)
    ranks = [list(StepBatchSampler(len(ds), 4, seed=0, start_step=0, max_steps=2, rank=r, world_size=2))
             for r in range(2)]
    idx = [sorted(i for b in r for i in b) for r in ranks]
    assert not set(idx[0]) & set(idx[1])
    images = {r: {digest(ds[i]["search"]) for i in idx[r]} for r in range(2)}
    assert not images[0] & images[1]


def test_search_scale_from_picks_the_box_that_sizes_the_search_crop():
    frame = np.full((320, 320, 3), 90, np.uint8)
    box_z, box_x = np.array([100.0, 100, 40, 40]), np.array([120.0, 110, 60, 60])
    rng = np.random.default_rng(0)
    cfg = dict(shift=0.0, stretch=0.0, **ALL_OFF)
    # exemplar: s_z = sqrt(80 · 80) = 80, s_x = 80 · 255/127, so the 60 px target is 60 · 127/80 px in the crop
    kept = crop_pair(frame, box_z, frame, box_x, rng, PairConfig(**cfg))["box"]
    np.testing.assert_allclose(kept[2:], [95.25, 95.25], rtol=1e-9)
    # search: s_x from the 60 px box (s_z 120), so the target is 60 · 127/120 = 63.5 px, as in the exemplar
    own = crop_pair(frame, box_z, frame, box_x, rng, PairConfig(search_scale_from="search", **cfg))["box"]
    np.testing.assert_allclose(own[2:], [63.5, 63.5], rtol=1e-9)
    np.testing.assert_allclose(own[:2] + own[2:] / 2, [127.5, 127.5], atol=1e-9)  # still centred on the target
    # a negative has no search box: the exemplar's sizes the crop either way
    neg = crop_pair(frame, box_z, frame, None, rng, PairConfig(search_scale_from="search", **cfg),
                    center_x=np.array([200.0, 200.0]))["box"]
    np.testing.assert_allclose(neg[2:], [63.5, 63.5], rtol=1e-9)
    with pytest.raises(ValueError, match="search_scale_from"):
        PairConfig(search_scale_from="target")


def test_curriculum_fades_effects_and_negatives_in_over_its_share_of_training():
    kw = dict(seed=5, length=8, curriculum=0.5, negative_prob=0.3, **SMALL)
    ds = SyntheticPairs(**kw)
    assert ds.wants_progress and not SyntheticPairs(**SMALL).wants_progress
    # at the start: the pair of a generator whose faded effects and negatives are off
    hard = {name: getattr(ds.config, name) for name in CURRICULUM_EFFECTS}
    easy = SyntheticPairs(**{**kw, "curriculum": 0.0, "negative_prob": 0.0},
                          **{name: Effect(0.0, e.strength) for name, e in hard.items()})
    # halfway through the ramp: every probability at half its value
    half = SyntheticPairs(**{**kw, "curriculum": 0.0, "negative_prob": 0.15},
                          **{name: Effect(e.prob / 2, e.strength) for name, e in hard.items()})
    for i in range(4):
        for key, reference in (((i, 0.0), easy[i]), ((i, 0.25), half[i]), ((i, 0.5), ds[i]), ((i, 0.9), ds[i])):
            item = ds[key]
            assert all(torch.equal(item[k], reference[k]) for k in item), (i, key)
    assert any(not torch.equal(ds[(i, 0.0)]["search"], ds[i]["search"]) for i in range(4))
    # the sampler carries the progress with each index, and the indices are those of a plain run
    plain = list(StepBatchSampler(8, 2, 0, 1, 4))
    with_progress = list(StepBatchSampler(8, 2, 0, 1, 4, with_progress=True))
    assert [[i for i, _ in batch] for batch in with_progress] == plain
    assert [{p for _, p in batch} for batch in with_progress] == [{0.25}, {0.5}, {0.75}]
    with pytest.raises(ValueError, match="curriculum"):
        PairConfig(curriculum=1.5)


def test_unknown_options_are_rejected_with_the_valid_names():
    with pytest.raises(TypeError, match="shfit"):
        SyntheticPairs(shfit=3)
    with pytest.raises(TypeError, match="prb"):
        SyntheticPairs(blur={"prb": 0.5})
    with pytest.raises(TypeError, match="shfit"):
        SyntheticPairsV1(shfit=3)
    with pytest.raises(ValueError, match="probability"):
        SyntheticPairs(noise={"prob": 1.5, "strength": 1.0})


def test_hydra_style_options_map_onto_the_config():
    from omegaconf import OmegaConf

    node = OmegaConf.create({"frame_size": [160, 160], "blur": {"prob": 0.5, "strength": 2.0}})
    ds = SyntheticPairs(length=2, **node)
    assert ds.config.frame_size == (160, 160) and ds.config.blur == Effect(0.5, 2.0)


def test_first_generator_is_still_available_bit_for_bit():
    ds = SyntheticPairsV1(seed=3, length=4, **SMALL)
    pair = render_pair_v1(3, 2, PairConfigV1(**SMALL))
    item = ds[2]
    assert torch.equal(item["search"], torch.from_numpy(pair["search"].transpose(2, 0, 1).copy()).float())
    assert not bool(item["negative"])


def test_sequences_are_deterministic_and_tagged():
    a, b = render_sequence(0, 2, length=8), render_sequence(0, 2, length=8)
    assert all(np.array_equal(x, y) for x, y in zip(a.frames, b.frames))
    assert np.array_equal(a.boxes, b.boxes)
    assert set(a.attributes) <= set(ATTRIBUTES)
    bench = synthetic_benchmark(seed=0, num_sequences=3, length=5)
    assert [len(s) for s in bench] == [5, 5, 5] and len({s.name for s in bench}) == 3
    assert np.all(bench[0].boxes[:, 2:] > 0)


def test_benchmark_version_2_uses_the_full_renderer():
    a = render_sequence(0, 1, length=6, frame_size=(96, 128), version=2)
    b = render_sequence(0, 1, length=6, frame_size=(96, 128), version=2)
    assert all(np.array_equal(x, y) for x, y in zip(a.frames, b.frames))
    assert set(a.attributes) <= set(ATTRIBUTES_V2)
    v1 = render_sequence(0, 1, length=6, frame_size=(96, 128))
    assert not np.array_equal(a.frames[0], v1.frames[0])
    with pytest.raises(ValueError, match="version"):
        render_sequence(0, 1, length=2, version=3)


def test_sequence_motion_is_smooth():
    seq = render_sequence(1, 0, length=30)
    centres = seq.boxes[:, :2] + seq.boxes[:, 2:] / 2
    step = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    size = np.sqrt(seq.boxes[:, 2] * seq.boxes[:, 3]).mean()
    assert step.max() < 0.9 * size  # no teleporting, even with fast motion


def test_preview_grid_draws_every_pair():
    from siamtrack.cli.data import preview_grid

    grid = preview_grid(SyntheticPairs(seed=0, length=4, search_size=127, **SMALL), rows=2, cols=2)
    assert grid.dtype == np.uint8 and grid.shape[0] == 2 * 127 + 4 and grid.shape[1] > 4 * 127


def test_config_file_matches_the_generator_defaults():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from conftest import compose_train

    cfg = compose_train()
    OmegaConf.set_struct(cfg, False)
    for key in ("frame_size", "target_size", "clutter"):  # what experiment=tiny shrinks
        del cfg.data.train[key]
    assert instantiate(cfg.data.train).config == PairConfig()


def test_eval_side_modules_do_not_import_torch(subprocess_env):
    import subprocess
    import sys

    code = ("import sys; import siamtrack.data, siamtrack.data.sequences, siamtrack.data.readers, "
            "siamtrack.data.augment, siamtrack.data.scene; assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, env=subprocess_env)
