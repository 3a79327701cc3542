"""DDP on CPU (gloo): replicas agree, match a single-process reference, resume across world sizes."""

import re
import subprocess
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torch.utils.data import default_collate

from conftest import PYTHON, ROOT, compose_train
from siamtrack.configs import CONFIG_DIR
from siamtrack.engine.build import build_trainer
from siamtrack.engine.checkpoint import load_checkpoint
from siamtrack.engine.sampler import StepBatchSampler

TORCHRUN = str(Path(PYTHON).with_name("torchrun"))
DDP_ARGS = ["experiment=tiny", "trainer.batch_size=4", "trainer.max_steps=3", "trainer.ckpt_every=0"]


def torchrun(tmp_path: Path, *extra: str, env) -> subprocess.CompletedProcess:
    cmd = [TORCHRUN, "--standalone", "--nproc_per_node=2", "-m", "siamtrack.cli.train", *DDP_ARGS, *extra]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def reference_weights(run_dir: Path, steps: int) -> dict[str, torch.Tensor]:
    """Single process, same global batch: each 'rank' half's gradient averaged, as DDP does.

    BatchNorm normalises with per-rank statistics under DDP on CPU (SyncBatchNorm
    needs CUDA), so the reference computes each half separately too.
    """
    trainer = build_trainer(compose_train(*DDP_ARGS[1:]), run_dir)
    task, opt, sched = trainer.task, trainer.optimizers["model"], trainer.schedulers["model"]
    sampler = StepBatchSampler(len(trainer.train_set), 4, trainer.seed, 0, steps)
    task.model.train()
    for indices in sampler:
        opt.zero_grad()
        for half in (indices[0::2], indices[1::2]):
            loss, _ = task.step(default_collate([trainer.train_set[i] for i in half]))
            (loss / 2).backward()
        opt.step()
        sched.step()
    return {k: v.detach().clone() for k, v in task.model.named_parameters()}


def test_two_cpu_ranks_agree_and_match_the_single_process_reference(tmp_path, subprocess_env):
    proc = torchrun(tmp_path, f"hydra.run.dir={tmp_path}/ddp", env=subprocess_env)
    match = re.search(r"DDP replicas agree: max \|w - w_rank0\| = (\S+) over 2 ranks", proc.stdout + proc.stderr)
    assert match and float(match.group(1)) == 0.0
    ddp = load_checkpoint(tmp_path / "ddp/checkpoints/step_00000003.pt")["modules"]["model"]
    ref = reference_weights(tmp_path / "ref", 3)
    for name, value in ref.items():
        assert torch.allclose(ddp[name], value, atol=1e-5, rtol=1e-4), name


def test_resume_with_a_different_number_of_processes(tmp_path, subprocess_env):
    torchrun(tmp_path, f"hydra.run.dir={tmp_path}/run", "trainer.max_steps=4", "trainer.ckpt_every=2",
             env=subprocess_env)
    (tmp_path / "run/checkpoints/step_00000004.pt").unlink()
    single = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", *DDP_ARGS, "trainer.max_steps=4",
                             f"hydra.run.dir={tmp_path}/run", "trainer.resume=auto"], cwd=ROOT, env=subprocess_env,
                            capture_output=True, text=True, timeout=300)
    assert single.returncode == 0, single.stderr
    assert "at step 2" in single.stdout
    assert load_checkpoint(tmp_path / "run/checkpoints/step_00000004.pt")["step"] == 4


def test_plain_launch_needs_no_distributed_environment(tmp_path, subprocess_env):
    env = {k: v for k, v in subprocess_env.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR")}
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", "experiment=tiny", "trainer.max_steps=1",
                           f"hydra.run.dir={tmp_path}/run"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "DDP replicas" not in proc.stdout + proc.stderr


def test_slurm_launcher_config_composes():
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("train", overrides=["hydra/launcher=slurm", "hydra.launcher.partition=gpu"],
                      return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith("SlurmLauncher")
    assert cfg.hydra.launcher.partition == "gpu" and cfg.hydra.launcher.gpus_per_node == 1


def test_alto_two_network_task_trains_under_ddp(tmp_path, subprocess_env):
    proc = torchrun(tmp_path, "model=alto", f"hydra.run.dir={tmp_path}/alto", env=subprocess_env)
    assert "DDP replicas agree: max |w - w_rank0| = 0 over 2 ranks" in proc.stdout + proc.stderr
    ckpt = load_checkpoint(tmp_path / "alto/checkpoints/step_00000003.pt")
    assert set(ckpt["modules"]) == {"generator", "discriminator"} and set(ckpt["optimizers"]) == set(ckpt["modules"])
