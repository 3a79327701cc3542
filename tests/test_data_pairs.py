"""Real-data pair sampling (frame range, filters, negatives), mixing, and training on a GOT-10k folder."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import compose_train
from siamtrack.data.pairs import MixedPairs, TrackingPairs
from siamtrack.data.sequence import Sequence
from siamtrack.data.synthetic import SyntheticPairs
from tiny_datasets import write_got10k, write_vid


def fake_track(name: str, boxes) -> Sequence:
    boxes = np.asarray(boxes, np.float64)
    return Sequence(name=name, boxes=boxes, frame_paths=[f"/nonexistent/{name}/{i}.jpg" for i in range(len(boxes))])


def test_sampler_respects_the_frame_range_and_skips_bad_frames(caplog):
    n = 300
    boxes = np.tile([10.0, 10.0, 30.0, 20.0], (n, 1))
    boxes[50:60] = np.nan  # absent
    boxes[100:105, 2:] = [3.0, 3.0]  # too small (< 8 px)
    boxes[150:155, 2:] = [80.0, 8.0]  # aspect 10 (> 6)
    boxes[200:203, 2:] = [900.0, 900.0]  # too large (> 500 px)
    ds = TrackingPairs(sequences=[fake_track("a", boxes), fake_track("short", [[1, 1, 20, 20]])],
                       frame_range=20, max_size=500.0, name="fake")
    out = caplog.text
    assert ("fake: 2 tracks, 301 frames; using 1 tracks, 277 frames; skipped frames: 10 absent, 0 low cover, "
            "5 too small (<8 px), 3 too large (>500 px), 5 extreme aspect (>6); 1 tracks with < 2 usable frames "
            "dropped") in out
    bad = set(range(50, 60)) | set(range(100, 105)) | set(range(150, 155)) | set(range(200, 203))
    gaps = []
    for i in range(400):
        t, fz, fx = ds.sample_frames(np.random.default_rng([0, i]))
        assert t == 0 and fz not in bad and fx not in bad
        gaps.append(abs(fx - fz))
    assert max(gaps) <= 20 and max(gaps) >= 15 and min(gaps) == 0


def test_no_usable_track_is_an_error():
    with pytest.raises(ValueError, match="no track has two usable frames"):
        TrackingPairs(sequences=[fake_track("a", [[0, 0, 2, 2], [0, 0, 2, 2]])], verbose=False)


def test_got10k_pairs_are_deterministic_centred_and_skip_absent_frames(tmp_path):
    write_got10k(tmp_path, n=2, length=10)
    ds = TrackingPairs("got10k", str(tmp_path), seed=3, length=8, min_size=4.0, verbose=False)
    assert ds.skipped["absent"] == 2 and ds.skipped["low_cover"] == 2
    a, b = ds[5], TrackingPairs("got10k", str(tmp_path), seed=3, length=8, min_size=4.0, verbose=False)[5]
    assert set(a) == {"exemplar", "search", "box", "negative"}
    for k in a:
        assert torch.equal(a[k], b[k])
    for i in range(4):
        item = ds[i]
        assert item["exemplar"].shape == (3, 127, 127) and item["search"].shape == (3, 255, 255)
        cx, cy = (item["box"][:2] + item["box"][2:] / 2).tolist()
        assert abs(cx - 127.5) <= 8.01 and abs(cy - 127.5) <= 8.01  # shift jitter only
        assert not bool(item["negative"])


def test_real_negatives_come_from_another_track(tmp_path):
    write_vid(tmp_path)
    ds = TrackingPairs("vid", str(tmp_path), length=4, negative_prob=1.0, min_size=4.0, verbose=False)
    item = ds[0]
    assert bool(item["negative"]) and float(item["box"][0] + item["box"][2]) < 0


def test_synthetic_only_options_are_ignored_with_a_note_and_unknown_ones_refused(tmp_path, caplog):
    write_got10k(tmp_path, n=2, length=6)
    TrackingPairs("got10k", str(tmp_path), length=2, frame_size=[160, 160], min_size=4.0)
    assert "synthetic-only option(s) ['frame_size'] ignored" in caplog.text
    with pytest.raises(TypeError, match="frame_rnage"):
        TrackingPairs("got10k", str(tmp_path), frame_rnage=3)


def test_mixture_follows_its_weights_and_is_deterministic():
    a = SyntheticPairs(seed=0, length=50, frame_size=(160, 160), target_size=(16.0, 40.0), clutter=(1, 3))
    b = SyntheticPairs(seed=1, length=50, frame_size=(160, 160), target_size=(16.0, 40.0), clutter=(1, 3))
    mix = MixedPairs({"a": {"weight": 3.0, "dataset": a}, "b": {"weight": 1.0, "dataset": b},
                      "c": {"weight": 0.0, "dataset": a}}, seed=0, length=1000, verbose=False)
    assert mix.names == ["a", "b"]
    picks = np.array([mix.source_of(i)[0] for i in range(1000)])
    assert 0.7 < (picks == 0).mean() < 0.8
    assert torch.equal(mix[7]["search"], mix[7]["search"])
    with pytest.raises(TypeError, match="wieght"):
        MixedPairs({"a": {"wieght": 1.0, "dataset": a}})


def test_mixture_forwards_the_training_progress_to_a_source_with_a_curriculum():
    small = dict(length=50, frame_size=(160, 160), target_size=(16.0, 40.0), clutter=(1, 3))
    eased, plain = SyntheticPairs(seed=0, curriculum=0.5, **small), SyntheticPairs(seed=1, **small)
    mix = MixedPairs({"eased": {"weight": 1.0, "dataset": eased}, "plain": {"weight": 1.0, "dataset": plain}},
                     seed=0, length=100, verbose=False)
    assert mix.wants_progress and not MixedPairs({"p": {"weight": 1.0, "dataset": plain}}, verbose=False).wants_progress
    by_source = {}
    for i in range(100):
        by_source.setdefault(mix.source_of(i)[0], i)
    k_eased, k_plain = by_source[0], by_source[1]
    j = mix.source_of(k_eased)[1]
    assert torch.equal(mix[(k_eased, 0.0)]["search"], eased[(j, 0.0)]["search"])
    assert not torch.equal(mix[(k_eased, 0.0)]["search"], mix[k_eased]["search"])
    assert torch.equal(mix[(k_plain, 0.0)]["search"], mix[k_plain]["search"])  # no curriculum: progress unused


def test_mix_config_leaves_out_sources_without_a_root(tmp_path, caplog):
    from hydra.utils import instantiate

    write_got10k(tmp_path, n=2, length=6)
    cfg = compose_train("data=mix", f"data.got10k_root={tmp_path}")
    mix = instantiate(cfg.data.train)
    assert mix.names == ["synthetic", "got10k"]
    assert "source 'vid' has no root set, left out" in caplog.text
    assert mix[0]["search"].shape == (3, 255, 255)


def test_trainer_trains_on_a_got10k_folder(tmp_path):
    from siamtrack.engine.build import build_trainer

    write_got10k(tmp_path / "got", "train", n=3, length=10)
    write_got10k(tmp_path / "got", "val", n=2, length=8)
    cfg = compose_train("data=got10k", f"data.root={tmp_path / 'got'}", "data.min_size=4", "trainer.max_steps=2")
    trainer = build_trainer(cfg, tmp_path / "run")
    assert isinstance(trainer.train_set, TrackingPairs) and trainer.train_set.length == 64
    result = trainer.fit()
    assert result["step"] == 2 and np.isfinite(result["final"]["loss"])


def test_a_missing_root_is_explained():
    from hydra.utils import instantiate

    with pytest.raises(Exception, match=r"dataset 'got10k' needs a root folder \(data.root=<folder> to train on it"):
        instantiate(compose_train("data=got10k").data.train)
