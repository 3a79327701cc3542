"""End-to-end test of ``python -m siamtrack.cli.track`` on a toy bundle."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.geometry import iou_xywh
from test_runtime_bundle import make_square_clip, make_toy_bundle

REPO = Path(__file__).resolve().parents[1]
N_FRAMES = 12


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("cli")
    frames, boxes = make_square_clip(N_FRAMES)
    folder = root / "frames"
    folder.mkdir()
    for i, frame in enumerate(frames):
        # Unpadded numbers: 10.jpg must come after 9.jpg (natural order).
        cv2.imwrite(str(folder / f"{i + 1}.jpg"), frame)
    video = root / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25.0,
                             (frames[0].shape[1], frames[0].shape[0]))
    for frame in frames:
        writer.write(frame)
    writer.release()
    return {"root": root, "folder": folder, "video": video, "boxes": boxes,
            "bundle": make_toy_bundle(root / "bundle")}


def _run(*overrides: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "siamtrack.cli.track", *overrides], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("source", ["folder", "video"])
def test_track_cli_writes_outputs(clip: dict, source: str) -> None:
    out = clip["root"] / f"out_{source}"
    x, y, w, h = clip["boxes"][0]
    proc = _run(f"bundle={clip['bundle']}", f"input={clip[source]}", f"box=[{x},{y},{w},{h}]",
                f"output={out}", "threads=1", "show_progress=false")
    assert proc.returncode == 0, proc.stderr
    assert "FPS" in proc.stdout
    boxes = np.loadtxt(out / "boxes.txt", delimiter=",", ndmin=2)
    assert boxes.shape == (N_FRAMES, 4)
    np.testing.assert_allclose(boxes[0], clip["boxes"][0])
    assert iou_xywh(boxes[-1], clip["boxes"][-1]) > 0.7  # frames were read in order
    assert len(np.loadtxt(out / "scores.txt", ndmin=1)) == N_FRAMES
    video = out / "tracked.mp4"
    assert video.is_file() and video.stat().st_size > 0
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == N_FRAMES
    capture.release()


def test_track_cli_missing_input(clip: dict, tmp_path: Path) -> None:
    proc = _run(f"bundle={clip['bundle']}", f"input={tmp_path / 'nothing.mp4'}", "box=[1,1,5,5]",
                f"output={tmp_path / 'out'}")
    assert proc.returncode != 0
    assert "does not exist" in proc.stderr


def test_track_cli_empty_folder(clip: dict, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = _run(f"bundle={clip['bundle']}", f"input={empty}", "box='1,1,5,5'", f"output={tmp_path / 'out'}")
    assert proc.returncode != 0
    assert "holds no images" in proc.stderr


def test_track_cli_missing_setting(clip: dict, tmp_path: Path) -> None:
    proc = _run(f"input={clip['folder']}", "box=[1,1,5,5]", f"output={tmp_path / 'out'}")
    assert proc.returncode != 0
    assert "missing required setting(s) bundle" in proc.stderr
