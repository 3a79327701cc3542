"""Long-run robustness: SIGKILL + resume, SIGTERM checkpoint, non-finite policy, reproducibility."""

import json
import signal
import subprocess
import time

import pytest
import torch

from conftest import PYTHON, ROOT, compose_train
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import find_latest, load_checkpoint
from siamtrack.engine.tasks import NonFiniteLossError
from test_trainer import NaNAfter, weights

LONG = ["experiment=tiny", "trainer.max_steps=400", "trainer.ckpt_every=5", "trainer.log_every=5"]


def start(run_dir, *extra, env):
    return subprocess.Popen([PYTHON, "-m", "siamtrack.cli.train", *LONG, f"hydra.run.dir={run_dir}", *extra],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for_checkpoint(run_dir, step, proc, timeout=240):
    target = run_dir / "checkpoints" / f"step_{step:08d}.pt"
    deadline = time.time() + timeout
    while not target.exists():
        assert proc.poll() is None, proc.stdout.read()
        assert time.time() < deadline, "no checkpoint appeared"
        time.sleep(0.2)


def test_sigkill_then_auto_resume_loses_at_most_one_interval(tmp_path, subprocess_env):
    run = tmp_path / "run"
    proc = start(run, env=subprocess_env)
    wait_for_checkpoint(run, 10, proc)
    proc.kill()  # SIGKILL: no handler runs
    proc.wait()
    latest = load_checkpoint(find_latest(run / "checkpoints"))["step"]
    assert latest >= 10
    resumed = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", *LONG, "trainer.max_steps=20",
                              f"hydra.run.dir={run}", "trainer.resume=auto"], cwd=ROOT, env=subprocess_env,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert f"at step {latest}" in resumed.stdout
    assert load_checkpoint(find_latest(run / "checkpoints"))["step"] == 20


def test_sigterm_saves_a_checkpoint_before_exiting(tmp_path, subprocess_env):
    run = tmp_path / "run"
    proc = start(run, "trainer.ckpt_every=1000", env=subprocess_env)
    # wait until training is under way (TensorBoard scalars are written every 5 steps)
    deadline = time.time() + 240
    while not (run / "tb").exists() or not any((run / "tb").iterdir()):
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, out
    assert "SIGTERM at step" in out
    ckpt = find_latest(run / "checkpoints")
    assert ckpt is not None and 0 < load_checkpoint(ckpt)["step"] < 400


def test_skip_policy_counts_and_stops_after_n_in_a_row(tmp_path):
    trainer = build_trainer(compose_train("trainer.nonfinite=skip", "trainer.max_nonfinite=3",
                                          "trainer.max_steps=8", "trainer.ckpt_every=0"), tmp_path)
    trainer.train_set = NaNAfter(trainer.train_set, bad_from=4)  # steps 0-1 fine, then NaN forever
    with pytest.raises(NonFiniteLossError, match="3 non-finite steps in a row"):
        trainer.fit()
    assert trainer.skipped_steps == 3 and trainer.step == 4


def test_same_seed_same_weights_and_run_info_is_saved(tmp_path):
    a = build_trainer(compose_train("trainer.max_steps=3"), tmp_path / "a")
    b = build_trainer(compose_train("trainer.max_steps=3"), tmp_path / "b")
    c = build_trainer(compose_train("trainer.max_steps=3", "seed=1"), tmp_path / "c")
    for t in (a, b, c):
        t.fit()
    wa, wb, wc = weights(a), weights(b), weights(c)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert any(not torch.equal(wa[k], wc[k]) for k in wa if wa[k].is_floating_point())
    info = json.loads((tmp_path / "a/run_info.json").read_text())
    assert info["seed"] == 0 and "torch" in info["versions"] and info["config"]["model"]["family"] == "siamfc"
    assert load_checkpoint(tmp_path / "a/checkpoints/step_00000003.pt")["versions"]["siamtrack"]
