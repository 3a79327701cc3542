#!/usr/bin/env bash
# Install check (CI, after `make test`): the wheel, installed non-editable into fresh venvs outside the
# checkout, as a user installs it (docs/install.md).
#
#   1. Build the wheel (pip wheel --no-deps) from a copy of the checkout's files (tracked and
#      untracked-not-ignored), so nothing stale under build/ can slip into it.
#   2. "train" venv, a CPU-only training install: a CPU torch and a torchvision that accepts it
#      first ($CPU_PAIR), then the wheel with its `train` extra. pip must keep that pair:
#      torch.version.cuda stays None and both versions stay as they were. From a folder outside
#      the checkout: siamtrack-train (3 steps, SiamFC), siamtrack-export, siamtrack-track.
#   3. "deploy" venv: the wheel with its core dependencies only. `import torch` must fail;
#      siamtrack-track and siamtrack-eval run on the bundle exported in step 2, siamtrack-export
#      re-tunes it (bundle=, no torch) and the re-tuned bundle tracks, shell completion installs
#      and answers, and siamtrack-train and checkpoint export name the train extra.
#
# The default CPU_PAIR is what this project's package registry offers: torch 2.13.0, whose CPU
# build (2.13.0+cpu) lies on the CI machine's disk, and torchvision 0.28.0, which requires
# torch==2.13.0. That torchvision is the package index's CUDA build, whose compiled operators
# cannot load beside a CPU torch, so the check trains SiamFC (no torchvision op; the siamrpn family
# and trainer.images_every need one, siamtrack.torchvision_loader). Elsewhere, put PyTorch's CPU
# wheel index in PIP_EXTRA_INDEX_URL or give CPU_PAIR pinning a CPU pair that pip can reach.
#
# Usage: bash scripts/check_install.sh   (CPU_PAIR="torch==X torchvision==Y"; DEV_PY=<python with pip>; KEEP=1)
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
DEV_PY="${DEV_PY:-$REPO/.venv/bin/python}"  # builds the wheel (make install-check sets .venv up)
BASE_PY="$("$DEV_PY" -c 'import sys; print(sys._base_executable)')"
CPU_PAIR="${CPU_PAIR:-torch==2.13.0 torchvision==0.28.0}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/siamtrack-install-check.XXXXXX")"
KEEP="${KEEP:-0}"
trap '[ "$KEEP" = 1 ] || rm -rf "$WORK"' EXIT
START=$SECONDS
unset PYTHONPATH SIAMTRACK_CONFIG_DIR  # the venvs must find siamtrack and its configs by themselves
export OMP_NUM_THREADS=1 HYDRA_FULL_ERROR=1

step() { echo "== install check [$((SECONDS - START)) s] $*"; }
fail() { echo "install check FAILED: $*" >&2; exit 1; }
size() { du -sm "$1" | cut -f1; }

step "wheel"
mkdir -p "$WORK/src" "$WORK/dist" "$WORK/run"
git -C "$REPO" ls-files -z --cached --others --exclude-standard \
    | (cd "$REPO" && tar --null --ignore-failed-read -T - -cf -) | tar -xf - -C "$WORK/src"
"$DEV_PY" -m pip wheel --quiet --no-deps "$WORK/src" -w "$WORK/dist"
WHEEL="$(ls "$WORK"/dist/siamtrack-*.whl)"
echo "built $(basename "$WHEEL")"

# pip: --no-compile (modules compile when first imported; pip compiling all of sympy and matplotlib
# is most of an install's CPU time here), --quiet.
PIP_INSTALL=(-m pip install --quiet --no-compile)

# The deploy venv installs (network-bound) while the train venv installs and trains.
step "deploy venv: $(basename "$WHEEL") with its core dependencies (in the background)"
DEPLOY="$WORK/venv-deploy"
("$BASE_PY" -m venv "$DEPLOY" && "$DEPLOY/bin/python" "${PIP_INSTALL[@]}" "$WHEEL") > "$WORK/deploy-install.log" 2>&1 &
DEPLOY_PID=$!

TRAIN="$WORK/venv-train"
torch_pair() { "$TRAIN/bin/python" -c 'import importlib.metadata as m, torch
print("torch", m.version("torch"), "torchvision", m.version("torchvision"), "cuda", torch.version.cuda)'; }
step "train venv: $CPU_PAIR first"
"$BASE_PY" -m venv "$TRAIN"
# shellcheck disable=SC2086  # CPU_PAIR is a list of requirements
"$TRAIN/bin/python" "${PIP_INSTALL[@]}" $CPU_PAIR
BEFORE="$(torch_pair)"
echo "$BEFORE"
case "$BEFORE" in *"cuda None") ;; *) fail "CPU_PAIR=$CPU_PAIR installed a CUDA torch ($BEFORE): give pip \
PyTorch's CPU wheel index (PIP_EXTRA_INDEX_URL) or a CPU_PAIR it can reach";; esac
step "train venv: $(basename "$WHEEL")[train] beside that pair"
"$TRAIN/bin/python" "${PIP_INSTALL[@]}" "$WHEEL[train]"
AFTER="$(torch_pair)"
[ "$AFTER" = "$BEFORE" ] || fail "pip install 'siamtrack[train]' replaced the CPU pair: $BEFORE -> $AFTER"
echo "kept: $AFTER ($(size "$TRAIN") MB venv)"

cd "$WORK/run"  # outside the checkout from here on
"$TRAIN/bin/python" - "$WORK/frames" <<'EOF'
import sys
from pathlib import Path

import cv2

import siamtrack
from siamtrack.cli._hydra import CONFIG_PATH
from siamtrack.data.sequences import render_sequence

assert "venv-train" in siamtrack.__file__, f"siamtrack imported from {siamtrack.__file__}, not the venv"
assert CONFIG_PATH == "pkg://siamtrack_configs", f"configs from {CONFIG_PATH}, not the installed package"
out = Path(sys.argv[1])
out.mkdir()
seq = render_sequence(seed=0, index=0, length=10)
for i, frame in enumerate(seq.frames):
    cv2.imwrite(str(out / f"{i:04d}.png"), frame)
(out.parent / "box.txt").write_text("[" + ",".join(f"{v:.2f}" for v in seq.boxes[0]) + "]")
EOF
BOX="$(cat "$WORK/box.txt")"

step "siamtrack-train (3 steps, CPU torch)"
"$TRAIN/bin/siamtrack-train" experiment=tiny trainer.max_steps=3 run_name=check
CKPT="$WORK/run/runs/check/checkpoints/step_00000003.pt"
[ -f "$CKPT" ] || fail "siamtrack-train wrote no $CKPT"
step "siamtrack-export"
"$TRAIN/bin/siamtrack-export" checkpoint="$CKPT" output="$WORK/bundle"
step "siamtrack-track (train venv)"
"$TRAIN/bin/siamtrack-track" bundle="$WORK/bundle" input="$WORK/frames" box="$BOX" output=track-train \
    show_progress=false
[ "$(wc -l < track-train/boxes.txt)" = 10 ] || fail "train venv: track-train/boxes.txt has no 10 boxes"

step "deploy venv: waiting for its install"
wait "$DEPLOY_PID" || fail "installing the wheel into the deploy venv: $(cat "$WORK/deploy-install.log")"
if "$DEPLOY/bin/python" -c "import torch" 2>/dev/null; then fail "torch is importable in the torch-free install"; fi
echo "import torch fails in the deploy venv, as it should ($(size "$DEPLOY") MB venv)"
step "siamtrack-track (deploy venv)"
"$DEPLOY/bin/siamtrack-track" bundle="$WORK/bundle" input="$WORK/frames" box="$BOX" output=track-deploy \
    show_progress=false
cmp -s track-train/boxes.txt track-deploy/boxes.txt || fail "the deploy venv tracked other boxes than the train venv"
step "siamtrack-eval (deploy venv)"
"$DEPLOY/bin/siamtrack-eval" bundle="$WORK/bundle" benchmark=synthetic num_sequences=2 length=10 protocols=[ope] \
    baselines=[ncc] progress=false output=eval
[ -f eval/results.json ] || fail "siamtrack-eval wrote no eval/results.json"
step "siamtrack-export bundle= (re-tune, deploy venv)"
"$DEPLOY/bin/siamtrack-export" bundle="$WORK/bundle" output="$WORK/bundle-wi" +tracker.window_influence=0.25
"$DEPLOY/bin/python" - "$WORK/bundle-wi" <<'EOF'
import sys

from siamtrack.runtime import load_bundle_meta

meta = load_bundle_meta(sys.argv[1])  # verified: bundle.json and the copied graphs' SHA-256
assert meta.tracker["window_influence"] == 0.25, meta.tracker
assert meta.source["retuned"]["overrides"] == {"window_influence": 0.25}, meta.source
EOF
"$DEPLOY/bin/siamtrack-track" bundle="$WORK/bundle-wi" input="$WORK/frames" box="$BOX" output=track-wi \
    show_progress=false
[ "$(wc -l < track-wi/boxes.txt)" = 10 ] || fail "the re-tuned bundle tracked no 10 boxes"
step "--help (deploy venv): each app's own groups, on stdout"
for app in track eval data export; do
    "$DEPLOY/bin/siamtrack-$app" --help > "help-$app.txt" || fail "siamtrack-$app --help failed"
    grep -qi "groups.*\(of siamtrack-$app\|from configs/train.yaml\)" "help-$app.txt" \
        || fail "siamtrack-$app --help lists no groups: $(cat "help-$app.txt")"
done
step "shell completion (deploy venv)"
"$DEPLOY/bin/siamtrack-track" -sc install=bash > completion.bash
grep -q "hydra_bash_completion siamtrack-track$" completion.bash || fail "no completion script: $(cat completion.bash)"
[ "$(COMP_LINE="siamtrack-data pr" "$DEPLOY/bin/siamtrack-data" -sc query=bash)" = preview ] \
    || fail "siamtrack-data does not complete its commands"
step "siamtrack-train and checkpoint export (deploy venv) name the train extra"
if "$DEPLOY/bin/siamtrack-train" experiment=tiny trainer.max_steps=2 > train-deploy.log 2>&1; then
    fail "siamtrack-train ran without torch"
fi
grep -F "pip install 'siamtrack[train]'" train-deploy.log || fail "siamtrack-train without torch: $(cat train-deploy.log)"
if "$DEPLOY/bin/siamtrack-export" checkpoint="$CKPT" output=never > export-deploy.log 2>&1; then
    fail "checkpoint export ran without torch"
fi
grep -F "pip install 'siamtrack[train]'" export-deploy.log || fail "export without torch: $(cat export-deploy.log)"

step "passed"
