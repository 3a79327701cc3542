"""The composition root (moved settings), and the pipeline: train → export → evaluate with reuse (the comparisons)."""

import json
import re

import pytest

from siamtrack.data.sequences import render_sequence
from siamtrack.engine.build import MOVED_KEYS, check_moved_keys, compose_train_config
from siamtrack.engine.pipeline import train_export_evaluate
from siamtrack.engine.settings import ConfigError

OVERRIDES = ["experiment=tiny", "run_name=tee", "trainer.max_steps=2", "trainer.ckpt_every=0", "data.val=null"]


@pytest.mark.parametrize("old", sorted(MOVED_KEYS))
def test_a_moved_setting_names_its_new_place(old):
    with pytest.raises(ConfigError, match=re.escape(f"{old} is no longer a setting; use {MOVED_KEYS[old]}")):
        check_moved_keys([f"+{old}=1"])
    cfg = compose_train_config(["experiment=tiny"])
    check_moved_keys(cfg=cfg)  # the shipped configs use none of them


def test_train_export_evaluate_then_reuse(tmp_path):
    benchmarks = {"one clip": [render_sequence(seed=3, index=0, length=5)]}
    run = train_export_evaluate(OVERRIDES, tmp_path, name="tiny", benchmarks=benchmarks, export_search_size=271)
    assert run.steps == 2 and not run.reused and run.checkpoint.is_file() and run.parity_worst_rel <= 1e-4
    assert run.bundle == tmp_path / "bundles/tiny" and run.meta.geometry.search_size == 271
    assert run.config["trainer"]["max_steps"] == 2 and (tmp_path / "runs/tiny/checkpoints").is_dir()
    assert json.loads((tmp_path / "bundles/tiny.run.json").read_text())["overrides"] == OVERRIDES
    assert len(run.results["one clip"].sequences) == 1

    again = train_export_evaluate(OVERRIDES, tmp_path, name="tiny", benchmarks=benchmarks, reuse=True)
    assert again.reused and again.checkpoint == run.checkpoint and again.train_seconds == run.train_seconds
    assert again.results["one clip"].aggregate.auc == run.results["one clip"].aggregate.auc
    with pytest.raises(ConfigError, match="was trained with"):
        train_export_evaluate([*OVERRIDES, "seed=1"], tmp_path, name="tiny", reuse=True)
