"""TensorBoard output of a run: training scalars from step 1 (short runs too) and the HParams view."""

from __future__ import annotations

import pytest

from conftest import compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.hooks import flat_scalars


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """3 steps, shorter than log_every=10: before, no training scalar was ever written."""
    root = tmp_path_factory.mktemp("tb")
    cfg = compose_train("trainer.max_steps=3", "trainer.log_every=10", "data.val.length=2")
    result = build_trainer(cfg, str(root / "run")).fit()
    return root / "run" / "tb", result


def events(folder):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(folder))
    acc.Reload()
    return acc


def test_training_scalars_from_step_one_to_the_last(short_run):
    acc = events(short_run[0])
    assert [e.step for e in acc.Scalars("train/loss")] == [1, 3]
    assert [e.step for e in acc.Scalars("train/lr")] == [1, 3]


def test_hparams_hold_the_config_leaves_and_final_metrics(short_run):
    from tensorboard.plugins.hparams import plugin_data_pb2

    folder, result = short_run
    acc = events(folder)
    content = acc.PluginTagToContent("hparams")
    session = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    hparams = session.session_start_info.hparams
    assert hparams["trainer.max_steps"].number_value == 3
    assert hparams["model.family"].string_value == "siamfc"
    experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert {m.name.tag for m in experiment.metric_infos} == {f"hparam/{k}" for k in result["final"]}
    recorded = {e.step: e.value for e in acc.Scalars("hparam/loss")}
    assert recorded[0] == pytest.approx(result["final"]["loss"], rel=1e-6)


def test_flat_scalars():
    assert flat_scalars({"a": {"b": 1, "c": [1, 2], "d": None}, "e": "x", "f": 0.5, "g": True}) == {
        "a.b": 1, "a.c": "[1, 2]", "a.d": "null", "e": "x", "f": 0.5, "g": True}
