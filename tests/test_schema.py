"""The training config's schema: an unknown or mistyped key fails when the config is composed, naming it."""

import re
import subprocess

import pytest
from omegaconf import open_dict

from conftest import PYTHON, ROOT, compose_train
from siamtrack.engine.build import build_trainer, compose_train_config
from siamtrack.engine.schema import accepted_keys, check_config_keys
from siamtrack.engine.settings import ConfigError

CONFIGS = ROOT / "configs"


@pytest.mark.parametrize("overrides, message", [
    (("+trainr.max_steps=3",),
     r"^trainr: not a key of the training config \(did you mean trainer\?\); "
     r"valid: data, model, optim, plugins, run_name, schedule, seed, trainer$"),
    (("+trainer.max_stepz=3",),
     r"^trainer\.max_stepz: not a trainer setting \(did you mean trainer\.max_steps\?\); valid: batch_size, "
     r".*, max_steps, "),
    (("+model.net.backbone.widht=0.5",),
     r"^model\.net\.backbone\.widht: not an argument of siamtrack\.models\.backbones\.alexnet\.AlexNet "
     r"\(did you mean model\.net\.backbone\.width\?\); valid: .*\bwidth$"),
    (("+model.foo=1",), r"^model\.foo: not a model key; valid: export_module, family, hooks, input, net, task, "
                        r"tracker$"),
    (("+model.task.radiuss=8",), r"^model\.task\.radiuss: not an argument of "
                                 r"siamtrack\.engine\.tasks\.scoremap\.ScoreMapTask \(did you mean model\.task\.radius"),
    (("model=siamrpn", "+model.task.assign.max_poss=3"), r"^model\.task\.assign\.max_poss: not an argument of "
                                                         r"siamtrack\.targets\.anchors\.AssignConfig"),
    (("+data.train.blurr={prob:0.5,strength:1.0}",),
     r"^data\.train\.blurr: not an argument of siamtrack\.data\.synthetic\.SyntheticPairs "
     r"\(did you mean data\.train\.blur\?\); valid: .*\bblur, "),
    (("data=mix", "+data.train.sources.coco.dataset.min_sise=8"),
     r"^data\.train\.sources\.coco\.dataset\.min_sise: not an argument of siamtrack\.data\.pairs\.StillPairs "
     r"\(did you mean data\.train\.sources\.coco\.dataset\.min_size\?\)"),
    (("model.task._target_=siamtrack.engine.tasks.scoremap.ScoreMapTsk",),
     r"^model\.task\._target_='siamtrack\.engine\.tasks\.scoremap\.ScoreMapTsk' names nothing in siamtrack"),
    (("trainer.max_steps=abc",), r"^trainer\.max_steps='abc' must be a positive integer$"),
    (("seed=abc",), r"^seed='abc' must be an integer >= 0$"),
])
def test_a_bad_key_or_value_fails_at_compose_time_naming_it(overrides, message):
    with pytest.raises(ConfigError, match=message):
        compose_train_config(["experiment=tiny", *overrides])


def test_a_key_a_yaml_file_adds_is_refused_too_and_before_anything_is_built(tmp_path):
    cfg = compose_train()
    with open_dict(cfg):  # what an experiment file's typo merges in: no override, no struct error
        cfg.data.train.shfit = 32.0
    with pytest.raises(ConfigError, match=r"^data\.train\.shfit: not an argument of .*\(did you mean data\.train\."
                                          r"shift\?\)"):
        check_config_keys(cfg)
    with pytest.raises(ConfigError, match=r"data\.train\.shfit"):
        build_trainer(cfg, tmp_path)
    assert not any(tmp_path.iterdir())


def test_legitimate_additions_and_targets_outside_siamtrack_pass_unlooked_up():
    cfg = compose_train_config(["experiment=tiny", "data=mix", "+data.train.sources.coco.dataset.min_size=8",
                                "+cli.out=x.png"])  # an option a source takes; a siamtrack-data option
    assert cfg.data.train.sources.coco.dataset.min_size == 8
    # A user's own hook is instantiated by the build, never imported by the check (it does not exist here).
    cfg = compose_train("+trainer.hooks=[{_target_: no_such_package.StopAtLoss, threshold: 0.1}]")
    check_config_keys(cfg)


def test_accepted_keys_follow_the_signature_and_keyword_options():
    from siamtrack.data.synthetic import SyntheticPairs

    def free(a, *args, b=1, **kwargs):
        return a

    assert accepted_keys(lambda a, *, b=1: a) == {"a", "b"}
    assert accepted_keys(free) is None  # **kwargs without keyword_options: anything goes
    assert {"seed", "length", "blur", "shift"} <= accepted_keys(SyntheticPairs)
    assert accepted_keys(dict) is None  # no signature to read: not checked


@pytest.mark.parametrize("overrides", [
    *[(f"model={p.stem}",) for p in sorted((CONFIGS / "model").glob("*.yaml"))],
    *[(f"data={p.stem}",) for p in sorted((CONFIGS / "data").glob("*.yaml"))],
    *[(f"optim={p.stem}",) for p in sorted((CONFIGS / "optim").glob("*.yaml"))],
    *[(f"schedule={p.stem}",) for p in sorted((CONFIGS / "schedule").glob("*.yaml"))],
    *[(f"experiment={p.stem}",) for p in sorted((CONFIGS / "experiment").glob("*.yaml"))],
    ("experiment=tiny", "data=got10k"), ("experiment=tiny", "data=mix"), ("experiment=demo", "model=siamresnet22"),
], ids=lambda o: " ".join(o))
def test_every_shipped_config_passes_the_check(overrides):
    compose_train_config(overrides)


def test_the_train_cli_refuses_an_unknown_key_before_writing_anything(tmp_path, subprocess_env):
    run = tmp_path / "run"
    proc = subprocess.run([PYTHON, "-m", "siamtrack.cli.train", "experiment=tiny", f"hydra.run.dir={run}",
                           "+model.net.backbone.widht=0.5"], cwd=ROOT, env=subprocess_env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 1
    assert re.fullmatch(r"error: model\.net\.backbone\.widht: not an argument of .*AlexNet \(did you mean "
                        r"model\.net\.backbone\.width\?\); valid: .*\n", proc.stderr)
    assert not run.exists()  # no .hydra/, no log, no checkpoints: Hydra had not started the job
