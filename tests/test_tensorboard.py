"""TensorBoard output of a run: training scalars from step 1 (short runs too) and the HParams view."""

from __future__ import annotations

import pytest

from conftest import compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.hooks import Hook, flat_scalars

#: Three steps, every one logged: SiamFC has one optimiser, ALTO two (generator, discriminator).
EVERY_STEP = ("trainer.max_steps=3", "trainer.log_every=1", "data.val=null")
FAMILIES = {"siamfc": (), "alto": ("model=alto", "model.task.discriminator.width=0.125",
                                   "model.task.patch_resolution=64")}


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


class StepRecorder(Hook):
    """What a hook sees of the step count and the learning rates, before and after each step."""

    def __init__(self) -> None:
        self.before: list[tuple[int, dict[str, float]]] = []
        self.after: list[tuple[int, dict[str, float], dict[str, float]]] = []

    def current(self) -> dict[str, float]:
        return {n: opt.param_groups[0]["lr"] for n, opt in self.trainer.optimizers.items()}

    def before_step(self) -> None:
        self.before.append((self.trainer.step, self.current()))

    def after_step(self) -> None:
        self.after.append((self.trainer.step, dict(self.trainer.lrs), self.current()))


@pytest.fixture(scope="module", params=sorted(FAMILIES))
def every_step_run(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"lr_{request.param}")
    cfg = compose_train(*EVERY_STEP, *FAMILIES[request.param])
    trainer = build_trainer(cfg, str(root / "run"))
    recorder = StepRecorder()
    recorder.register(trainer)
    trainer.hooks.append(recorder)
    trainer.fit()
    return cfg, trainer, recorder, events(root / "run" / "tb")


def test_train_lr_is_the_rate_each_step_trained_at_for_every_optimiser(every_step_run):
    cfg, trainer, _, acc = every_step_run
    assert cfg.schedule._target_.endswith("schedules.exponential")
    lr, end = cfg.optim.lr, cfg.optim.lr_end
    # Step s (1-based) trains at lr * (end / lr) ** ((s - 1) / max_steps): SGD's 1e-2, 1e-3, 1e-4 over 3 steps.
    expected = [lr * (end / lr) ** ((s - 1) / 3) for s in (1, 2, 3)]
    names = sorted(trainer.optimizers)
    tags = ["train/lr"] if len(names) == 1 else [f"train/lr_{n}" for n in names]
    assert len(names) == (2 if cfg.model.family == "alto" else 1)
    assert sorted(t for t in acc.Tags()["scalars"] if t.startswith("train/lr")) == tags
    for tag in tags:
        logged = acc.Scalars(tag)
        assert [e.step for e in logged] == [1, 2, 3]
        assert [e.value for e in logged] == pytest.approx(expected, rel=1e-6), tag


def test_after_step_sees_the_step_it_counts_and_the_rate_it_used(every_step_run):
    _, trainer, recorder, _ = every_step_run
    assert [step for step, _ in recorder.before] == [0, 1, 2]
    assert [step for step, _, _ in recorder.after] == [1, 2, 3]
    for (_, before), (_, used, now), (_, following) in zip(recorder.before, recorder.after, recorder.before[1:]):
        assert used == before  # trainer.lrs: the rate the step trained at ...
        assert now == following and now != used  # ... the optimisers already hold the next step's
