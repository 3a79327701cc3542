"""data=images: pairs from a folder of photos (determinism, exact labels, broken files, splits, training, mix)."""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from conftest import compose_train
from siamtrack.data.augment import Effect
from siamtrack.data.image_pairs import ImagePairConfig, ImagePairs, _STREAM
from siamtrack.data.photos import PHOTO_SPLITS
from siamtrack.data.synthetic import draw_frames, render_pair

SMALL = dict(frame_size=(160, 160), target_size=(16.0, 40.0), clutter=(1, 3))
OFF = Effect(0.0, 0.0)
RED, GREEN = (0, 0, 255), (0, 255, 0)  # BGR


def write_photos(folder: Path, n: int = 4, size=(120, 160)) -> Path:
    """``n`` small textured JPEGs (smooth noise, one dominant colour each), one in a subfolder."""
    for i in range(n):
        rng = np.random.default_rng(i)
        img = cv2.GaussianBlur(rng.integers(0, 256, (*size, 3), dtype=np.uint8), (0, 0), 3)
        img = cv2.addWeighted(img, 0.6, np.full_like(img, rng.integers(0, 256, 3).tolist()), 0.4, 0)
        path = folder / ("sub" if i == n - 1 else "") / f"photo{i}.jpg"
        path.parent.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(path), img)
    return folder


def test_items_are_pure_functions_of_seed_and_index_in_any_worker(tmp_path):
    ds = ImagePairs(str(write_photos(tmp_path)), seed=3, length=8, verbose=False, **SMALL)
    serial = list(DataLoader(ds, batch_size=4, num_workers=0))
    parallel = list(DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context="spawn"))
    for s, p in zip(serial, parallel):
        for key in s:
            assert torch.equal(s[key], p[key]), key
    # a spawned worker gets the dataset pickled, without decoded photos: it decodes them itself, to the same pixels
    clone = pickle.loads(pickle.dumps(ds))
    assert not clone.library._cache
    assert all(torch.equal(clone[i]["search"], ds[i]["search"]) for i in (0, 5))
    assert not torch.equal(ds[0]["search"], ds[1]["search"])
    other_seed = ImagePairs(str(tmp_path), seed=4, length=8, verbose=False, **SMALL)
    assert not torch.equal(other_seed[0]["search"], ds[0]["search"])
    item = ds[2]
    assert item["exemplar"].shape == (3, 127, 127) and item["search"].shape == (3, 255, 255)


def test_the_label_is_the_transformed_object_exactly(tmp_path):
    # The target is a piece of a solid red (or green) photo pasted on a window of the other one; every geometric
    # change between the frames is on (motion, camera, scale, aspect, rotation, deformation, perspective) and every
    # image effect off, so the pixels nearer the target's colour are the object, in the frame and in the crop.
    for name, colour in (("red.png", RED), ("green.png", GREEN)):
        assert cv2.imwrite(str(tmp_path / name), np.full((100, 140, 3), colour, np.uint8))
    on = Effect(1.0, 1.0)
    ds = ImagePairs(str(tmp_path), seed=0, length=16, verbose=False, procedural_background_prob=0.0,
                    scale=Effect(1.0, 0.2), aspect=Effect(1.0, 0.15), rotation=Effect(1.0, 30.0),
                    deformation=Effect(1.0, 0.06), perspective=Effect(1.0, 0.1), motion=on, camera=Effect(1.0, 6),
                    occlusion=OFF, distractors=OFF, illumination=OFF, blur=OFF, noise=OFF, jpeg=OFF,
                    grayscale_prob=0.0, negative_prob=0.0, shift=16.0, **SMALL)

    def object_box(image: np.ndarray, target_is_red: bool) -> np.ndarray:
        f = image.astype(int)
        mask = f[..., 2] > f[..., 1] if target_is_red else f[..., 1] > f[..., 2]
        ys, xs = np.nonzero(mask)
        return np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)

    for index in range(8):
        drawn, _ = draw_frames(0, index, ds.config, ds.source, _STREAM)
        frame_z, frame_x = drawn["frames"]
        red = int(np.count_nonzero(frame_z[..., 2] > frame_z[..., 1])) < frame_z[..., 0].size / 2  # the minority
        assert drawn["photos"][-1] == ("red.png" if red else "green.png")  # the target's photo is cut last
        # frame: the pasted alpha's box (a pixel at alpha 0.50x may round to either colour)
        np.testing.assert_allclose(object_box(frame_x, red), drawn["box_x"], atol=1.0)
        np.testing.assert_allclose(object_box(frame_z, red), drawn["box_z"], atol=1.0)
        # search crop: the item's box, through the crop's resampling at k crop px per frame px (a one-pixel
        # tip of the anti-aliased edge may fade below the colour midpoint: k; pixel rounding: up to 1)
        pair = render_pair(0, index, ds.config, ds.source, _STREAM)
        k = pair["box"][2] / drawn["box_x"][2]
        np.testing.assert_allclose(object_box(pair["search"], red), pair["box"], atol=1.0 + k)
        assert torch.equal(ds[index]["search"], torch.from_numpy(pair["search"].transpose(2, 0, 1).copy()).float())


def test_broken_files_are_skipped_and_named_and_empty_or_missing_folders_fail(tmp_path, caplog):
    folder = write_photos(tmp_path / "photos", n=2)
    data = (folder / "photo0.jpg").read_bytes()
    (folder / "broken.jpg").write_bytes(data[: len(data) // 3])
    ds = ImagePairs(str(folder), length=4, **SMALL)
    out = caplog.text
    assert "2 of 3 files used" in out and "skipped 1 unreadable: broken.jpg" in out
    assert ds.library.names == ["photo0.jpg", "sub/photo1.jpg"]
    ds[0]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=f"no image files .* in {empty}"):
        ImagePairs(str(empty))
    with pytest.raises(FileNotFoundError, match="photo folder not found"):
        ImagePairs(str(tmp_path / "missing"))
    with pytest.raises(ValueError, match=r"needs a root"):
        ImagePairs(None)
    with pytest.raises(TypeError, match="salient_porb"):
        ImagePairs(str(folder), salient_porb=0.5)


def test_packaged_train_split_never_shows_an_eval_photo():
    ds = ImagePairs("skimage:train", seed=0, length=64, verbose=False)
    assert ds.library.names == list(PHOTO_SPLITS["train"])
    seen = set()
    for index in range(12):
        seen |= set(draw_frames(0, index, ds.config, ds.source, _STREAM)[0]["photos"])
    assert seen and seen <= set(PHOTO_SPLITS["train"])
    with pytest.raises(ValueError, match="held out for the photo benchmark"):
        ImagePairs("skimage:eval")


def test_config_file_matches_the_dataset_defaults(tmp_path):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = compose_train("data=images", f"data.root={write_photos(tmp_path, n=2)}")
    OmegaConf.set_struct(cfg, False)
    for key in ("frame_size", "target_size", "clutter", "length"):  # what experiment=tiny shrinks
        del cfg.data.train[key]
    assert instantiate(cfg.data.train).config == ImagePairConfig()
    from siamtrack.data.synthetic import PairConfig

    shared = {k for k in PairConfig.__dataclass_fields__ if k != "perspective"}
    assert all(getattr(ImagePairConfig(), k) == getattr(PairConfig(), k) for k in shared)  # data=synthetic's


def test_trainer_trains_on_a_photo_folder(tmp_path):
    from siamtrack.engine.build import build_trainer

    cfg = compose_train("data=images", f"data.root={write_photos(tmp_path / 'photos', n=3)}", "trainer.max_steps=3")
    trainer = build_trainer(cfg, tmp_path / "run")
    assert isinstance(trainer.train_set, ImagePairs)
    result = trainer.fit()
    assert result["step"] == 3 and np.isfinite(result["final"]["loss"])


def test_mix_takes_photos_only_when_a_root_is_given(tmp_path, caplog):
    from hydra.utils import instantiate

    mix = instantiate(compose_train("data=mix").data.train)
    assert "images" not in mix.names and "source 'images' has no root set, left out" in caplog.text
    mix = instantiate(compose_train("data=mix", f"data.images_root={write_photos(tmp_path, n=2)}").data.train)
    assert mix.names == ["synthetic", "images"]
    k = next(i for i in range(64) if mix.source_of(i)[0] == 1)
    item = mix[k]
    assert item["search"].shape == (3, 255, 255)
    assert torch.equal(item["search"], mix.datasets[1][mix.source_of(k)[1]]["search"])
