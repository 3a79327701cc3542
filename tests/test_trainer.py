"""The training loop: resume with a curriculum, optimisers, schedules, hooks from config, non-finite stop,
checkpoints, CLI errors and the job log."""

import re
import shutil
import subprocess

import pytest
import torch

from conftest import PYTHON, ROOT, compose_train
from siamtrack.engine.build import build_trainer, compose_train_config
from siamtrack.engine.checkpoint import CheckpointError, find_latest, load_checkpoint
from siamtrack.engine.hooks import Hook
from siamtrack.engine.schedules import cosine, exponential, with_warmup
from siamtrack.engine.settings import ConfigError
from siamtrack.engine.tasks import NonFiniteLossError


def weights(trainer):
    return {k: v.clone() for k, v in trainer.task.modules()["model"].state_dict().items()}


def test_resumed_run_with_a_curriculum_equals_uninterrupted_run(tmp_path):
    """The data's training progress resumes too (a plain resume of every family: test_model_contract.py)."""
    extra = ("data.train.curriculum=1.0",)
    full = build_trainer(compose_train(*extra), tmp_path / "full")
    full.fit()
    assert sorted(p.name for p in (tmp_path / "full/checkpoints").iterdir()) == [
        "step_00000002.pt", "step_00000004.pt"]
    # A fresh process picks up the step-2 checkpoint and trains the remaining 2 steps.
    (tmp_path / "resumed/checkpoints").mkdir(parents=True)
    shutil.copy(tmp_path / "full/checkpoints/step_00000002.pt", tmp_path / "resumed/checkpoints")
    resumed = build_trainer(compose_train("trainer.resume=auto", *extra), tmp_path / "resumed")
    result = resumed.fit()
    assert result["step"] == 4
    a, b = weights(full), weights(resumed)
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-6, rtol=1e-5), k
    # ...and differs from a run that did not train the last two steps
    half = load_checkpoint(tmp_path / "full/checkpoints/step_00000002.pt")["modules"]["model"]
    assert any(not torch.allclose(half[k].float(), a[k].float()) for k in a if a[k].is_floating_point())


def test_curriculum_reaches_the_data_through_the_trainer(tmp_path):
    # With curriculum=1 every step's pairs are easier than the bare-index items, so the weights differ.
    plain = build_trainer(compose_train("trainer.max_steps=2"), tmp_path / "plain")
    eased = build_trainer(compose_train("trainer.max_steps=2", "data.train.curriculum=1.0"), tmp_path / "eased")
    assert eased.train_set.wants_progress and not plain.train_set.wants_progress
    plain.fit()
    eased.fit()
    a, b = weights(plain), weights(eased)
    assert any(not torch.equal(a[k], b[k]) for k in a if a[k].is_floating_point())


def test_checkpoint_holds_plain_data(tmp_path):
    trainer = build_trainer(compose_train("trainer.max_steps=2"), tmp_path)
    trainer.fit()
    data = torch.load(tmp_path / "checkpoints/step_00000002.pt", weights_only=True)
    assert data["step"] == 2 and data["config"]["model"]["family"] == "siamfc"
    assert set(data) >= {"modules", "optimizers", "schedulers", "rng_torch", "config"}
    assert list((tmp_path / "tb").iterdir()), "TensorBoard event file expected"


def test_learning_rate_decays_log_linearly(tmp_path):
    trainer = build_trainer(compose_train("trainer.max_steps=4", "optim.lr=0.01", "optim.lr_end=0.0001"), tmp_path)
    trainer.fit()
    assert trainer.schedulers["model"].get_last_lr()[0] == pytest.approx(1e-4)


def test_adamw_with_decoupled_decay_and_unknown_optimiser_refused(tmp_path):
    trainer = build_trainer(compose_train("optim=adamw", "trainer.max_steps=2"), tmp_path / "adamw")
    opt = trainer.optimizers["model"]
    assert isinstance(opt, torch.optim.AdamW)
    assert [g["weight_decay"] for g in opt.param_groups] == [pytest.approx(1e-2), 0.0]  # no decay on BN/bias
    trainer.fit()
    assert trainer.schedulers["model"].get_last_lr()[0] == pytest.approx(1e-4)
    with pytest.raises(ConfigError, match=r"optim\.name is no longer a setting; use optim=sgd\|adamw"):
        compose_train_config(["optim.name=adam"])
    with pytest.raises(ConfigError, match=r"optim: .*Adamx"):
        build_trainer(compose_train("optim._target_=torch.optim.Adamx"), tmp_path / "bad")
    with pytest.raises(ConfigError, match=r"optim: got an unexpected keyword argument 'momentum'"):
        build_trainer(compose_train("optim=adamw", "+optim.momentum=0.9"), tmp_path / "bad")


class RecordLR(Hook):
    """A hook from config (trainer.hooks): the rate each step trains at."""

    def __init__(self):
        self.seen = []

    def before_step(self):
        self.seen.append(self.trainer.optimizers["model"].param_groups[0]["lr"])


def test_schedules_warm_up_and_cosine():
    ramp = with_warmup(lambda t: 1.0, warmup_steps=10, warmup_start=0.2)
    assert [ramp(0), ramp(5), ramp(10)] == [pytest.approx(0.2), pytest.approx(0.6), 1.0]
    decay = exponential(4, lr=0.01, lr_end=0.0001)
    assert [decay(t) for t in (0, 2, 4, 9)] == [1.0, pytest.approx(0.1), pytest.approx(0.01), pytest.approx(0.01)]
    half = cosine(4, lr=0.01, lr_end=0.0001)
    assert [half(t) for t in (0, 2, 4)] == [1.0, pytest.approx(0.505), pytest.approx(0.01)]
    with pytest.raises(ConfigError, match=r"schedule\.warmup_start=0 must be a finite number > 0"):
        with_warmup(decay, 3, 0)


def test_a_hook_from_config_sees_the_configured_schedule(tmp_path):
    trainer = build_trainer(compose_train("trainer.max_steps=4", "optim.lr=0.01", "optim.lr_end=0.0001",
                                          "schedule=cosine", "schedule.warmup_steps=2", "schedule.warmup_start=0.5",
                                          "data.val=null", "trainer.hooks=[{_target_:test_trainer.RecordLR}]"),
                            tmp_path)
    (hook,) = [h for h in trainer.hooks if isinstance(h, RecordLR)]
    trainer.fit()
    expected = [0.01 * cosine(4, 0.01, 0.0001)(t) * w for t, w in enumerate((0.5, 0.75, 1.0, 1.0))]
    assert hook.seen == pytest.approx(expected, rel=1e-12)
    assert trainer.schedulers["model"].get_last_lr()[0] == pytest.approx(1e-4)


class RecordThreads(Hook):
    """A hook from config (trainer.hooks): torch's intra-op threads at each step."""

    def __init__(self):
        self.seen = []

    def before_step(self):
        self.seen.append(torch.get_num_threads())


@pytest.mark.parametrize("setting, expected", [(1, 1), ("auto", 1)])
def test_cpu_training_runs_at_the_configured_threads_and_restores_them(tmp_path, monkeypatch, setting, expected):
    monkeypatch.setattr("siamtrack.engine.trainer.usable_cores", lambda: 1)  # auto: 1 core, no data workers
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        trainer = build_trainer(compose_train("trainer.max_steps=2", "data.val=null", f"trainer.threads={setting}",
                                              "trainer.num_workers=0",
                                              "trainer.hooks=[{_target_:test_trainer.RecordThreads}]"), tmp_path)
        (hook,) = [h for h in trainer.hooks if isinstance(h, RecordThreads)]
        trainer.fit()
        assert hook.seen == [expected, expected]
        assert torch.get_num_threads() == 3  # a process-wide setting, undone after fit
    finally:
        torch.set_num_threads(before)


def test_training_threads_leave_a_core_to_each_data_worker(monkeypatch):
    from siamtrack.engine.trainer import training_threads

    monkeypatch.setattr("siamtrack.engine.trainer.usable_cores", lambda: 16)
    assert training_threads("auto", 4) == 12
    assert training_threads("auto", 2, procs_per_node=2) == 6  # 8 cores per DDP process
    assert training_threads("auto", 20) == 1
    assert training_threads(5, 4) == 5
    assert training_threads(None, 4) is None
    for bad in (0, "abc", "Auto", 1.5):
        with pytest.raises(ConfigError, match=r"trainer\.threads=.* must be a positive integer, auto .* or null"):
            build_trainer(compose_train(f"trainer.threads={bad}"), "unused")


class NaNAfter(torch.utils.data.Dataset):
    def __init__(self, base, bad_from):
        self.base, self.bad_from, self.calls = base, bad_from, 0

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        item = self.base[i]
        self.calls += 1
        if self.calls > self.bad_from:
            item["exemplar"] = torch.full_like(item["exemplar"], float("nan"))
        return item


def test_non_finite_loss_stops_naming_the_step_and_saves_nothing_corrupt(tmp_path):
    trainer = build_trainer(compose_train(), tmp_path)
    trainer.train_set = NaNAfter(trainer.train_set, bad_from=6)  # steps 0-2 fine (batch 2), step 3 NaN
    with pytest.raises(NonFiniteLossError, match="at step 3"):
        trainer.fit()
    ckpts = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert ckpts == ["step_00000002.pt"]
    load_checkpoint(tmp_path / "checkpoints" / ckpts[0])


def test_corrupt_checkpoint_is_named_and_auto_falls_back(tmp_path):
    trainer = build_trainer(compose_train(), tmp_path)
    trainer.fit()
    last = tmp_path / "checkpoints/step_00000004.pt"
    last.write_bytes(last.read_bytes()[:1000])  # truncated, as by a crash mid-copy
    with pytest.raises(CheckpointError, match="step_00000004.pt"):
        load_checkpoint(last)
    assert find_latest(tmp_path / "checkpoints").name == "step_00000002.pt"
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_checkpoint_with_pickled_code_is_refused(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("owned",))

    path = tmp_path / "evil.pt"
    torch.save({"modules": {}, "config": {}, "payload": Evil()}, path)
    with pytest.raises(CheckpointError, match="evil.pt"):
        load_checkpoint(path)


def test_cli_trains_and_rejects_unknown_keys(tmp_path, subprocess_env):
    cmd = [PYTHON, "-m", "siamtrack.cli.train", "experiment=tiny", f"hydra.run.dir={tmp_path}/run",
           "trainer.max_steps=2", "data.seed=3"]
    ok = subprocess.run(cmd, cwd=ROOT, env=subprocess_env, capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "validation before -> after training" in ok.stdout and "peak_error_px" in ok.stdout
    bad = subprocess.run(cmd + ["trainer.bogus_key=1"], cwd=ROOT, env=subprocess_env, capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode != 0 and "bogus_key" in bad.stderr


def test_cli_logs_to_the_console_and_to_the_job_log(tmp_path, subprocess_env):
    run = tmp_path / "run"
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", "experiment=tiny", f"hydra.run.dir={run}",
                           "trainer.max_steps=2"], cwd=ROOT, env=subprocess_env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    job_log = (run / "train.log").read_text()  # Hydra's <hydra.job.name>.log in the run folder
    checkpoint = run / "checkpoints" / "step_00000002.pt"
    for message in ("val @ step 0: peak_error_px", "val @ step 2: peak_error_px", f"saved checkpoint {checkpoint}",
                    f"checkpoint: {checkpoint}", "validation before -> after training:"):
        # the console shows the message as its own line, as print did; the file adds time, logger and level
        assert any(line.startswith(message) for line in proc.stdout.splitlines()), message
        assert re.search(r"^\[\d{4}-\d\d-\d\d [\d:,]+\]\[[\w.]+\]\[INFO\] - " + re.escape(message), job_log, re.M), \
            message


class CountSteps(Hook):
    """A hook from config with state of its own: the steps it saw."""

    def __init__(self):
        self.count = 0

    def after_step(self):
        self.count += 1

    def state_dict(self):
        return {"count": self.count}

    def load_state_dict(self, state):
        self.count = state["count"]


class OldStyle(Hook):
    """A hook of the interface before issue 37, whose save_state could rewrite the whole checkpoint."""

    def save_state(self, payload):
        payload.clear()


HOOKS = "trainer.hooks=[{_target_:test_trainer.CountSteps},{_target_:test_trainer.CountSteps}]"


def test_hook_state_is_kept_under_each_hook_s_unique_name_and_resumes(tmp_path):
    settings = ("trainer.max_steps=4", "trainer.ckpt_every=2", "data.val=null", "trainer.ema=0.9", HOOKS)
    trainer = build_trainer(compose_train("model=siamrpn", *settings), tmp_path / "a")
    names = [h.name for h in trainer.hooks]
    assert len(set(names)) == len(names) and {"CountSteps", "CountSteps#2", "EMA", "freeze_backbone"} <= set(names)
    trainer.fit()
    stored = load_checkpoint(tmp_path / "a/checkpoints/step_00000002.pt")
    assert stored["hooks"] == {"CountSteps": {"count": 2}, "CountSteps#2": {"count": 2}}  # hooks without state: none
    assert "model_ema" in stored["modules"]  # EMA's average stays where export finds it
    (tmp_path / "b/checkpoints").mkdir(parents=True)
    shutil.copy(tmp_path / "a/checkpoints/step_00000002.pt", tmp_path / "b/checkpoints")
    resumed = build_trainer(compose_train("model=siamrpn", *settings, "trainer.resume=auto"), tmp_path / "b")
    resumed.fit()
    assert [h.count for h in resumed.hooks if isinstance(h, CountSteps)] == [4, 4]


def test_a_checkpoint_from_before_hooks_had_names_resumes(tmp_path, caplog):
    settings = ("trainer.max_steps=2", "trainer.ckpt_every=1", "data.val=null", "trainer.ema=0.9", HOOKS)
    build_trainer(compose_train(*settings), tmp_path / "a").fit()
    old = load_checkpoint(tmp_path / "a/checkpoints/step_00000001.pt")
    del old["hooks"]  # as written before: no hooks entry, EMA's average in modules
    (tmp_path / "b/checkpoints").mkdir(parents=True)
    torch.save(old, tmp_path / "b/checkpoints/step_00000001.pt")
    resumed = build_trainer(compose_train(*settings, "trainer.resume=auto"), tmp_path / "b")
    resumed.fit()
    (ema,) = [h for h in resumed.hooks if h.name == "EMA"]
    assert resumed.step == 2 and ema.averaged is not None
    assert "has no state of hook CountSteps (written before it was added" in caplog.text
    assert [h.count for h in resumed.hooks if isinstance(h, CountSteps)] == [1, 1]  # afresh, from the resumed step


def test_a_hook_of_the_old_interface_is_refused_naming_the_new_methods(tmp_path):
    with pytest.raises(ConfigError, match=r"hook OldStyle \(test_trainer\.OldStyle\) defines save_state, which the "
                                          r"trainer no longer calls: implement state_dict\(\) -> its plain data"):
        build_trainer(compose_train("data.val=null", "trainer.hooks=[{_target_:test_trainer.OldStyle}]"), tmp_path)
