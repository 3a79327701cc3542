"""End-to-end test of ``python -m siamtrack.cli.track`` on a toy bundle."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from siamtrack.geometry import iou_xywh
from test_runtime_bundle import make_square_clip, make_toy_bundle, make_two_square_clip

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


# ------------------------------------------------------------ several targets
def test_track_cli_several_boxes(clip: dict, tmp_path: Path) -> None:
    frames, truth = make_two_square_clip(N_FRAMES)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, frame in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:03d}.png"), frame)
    out = tmp_path / "out"
    boxes = ",".join(f"[{x:g},{y:g},{w:g},{h:g}]" for x, y, w, h in truth[0])
    proc = _run(f"bundle={clip['bundle']}", f"input={folder}", f"boxes=[{boxes}]", f"output={out}",
                "threads=1", "show_progress=false", "multi.median_flow=true")
    assert proc.returncode == 0, proc.stderr
    assert "tracked 2 targets" in proc.stdout
    assert not (out / "boxes.txt").exists()
    for i in range(2):
        boxes_i = np.loadtxt(out / f"boxes_{i}.txt", delimiter=",", ndmin=2)
        assert boxes_i.shape == (N_FRAMES, 4)
        np.testing.assert_allclose(boxes_i[0], truth[0, i])
        assert iou_xywh(boxes_i[-1], truth[-1, i]) > 0.7, i
        assert len(np.loadtxt(out / f"scores_{i}.txt", ndmin=1)) == N_FRAMES
        assert np.loadtxt(out / f"tracked_{i}.txt", ndmin=1).tolist() == [1] * N_FRAMES
    capture = cv2.VideoCapture(str(out / "tracked.mp4"))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == N_FRAMES
    ok, first = capture.read()
    capture.release()
    # One colour per target: target 0 green, target 1 red (BGR), both drawn on frame 0.
    x0, y0 = (int(v) for v in truth[0, 0, :2])
    x1, y1 = (int(v) for v in truth[0, 1, :2])
    assert ok and first[y0 + 15, x0, 1] > 150 and first[y0 + 15, x0, 2] < 100
    assert first[y1 + 15, x1, 2] > 150 and first[y1 + 15, x1, 1] < 100


def test_box_files_have_four_decimals_and_the_readers_take_them_and_two(tmp_path: Path) -> None:
    from siamtrack.cli.track import MultiTrackResult, write_multi_results, write_results
    from siamtrack.data.readers.common import parse_boxes
    from siamtrack.eval.got10k_interop import read_toolkit_results
    from siamtrack.runtime.loop import TrackRun

    boxes = np.array([[10.0, 20.0, 30.0, 40.0], [10.123456, 20.98766, 30.00004, 39.99996]])
    write_results(TrackRun(boxes, np.array([np.nan, 0.5]), np.zeros(2)), tmp_path)
    write_multi_results(MultiTrackResult(boxes[:, None], np.array([[np.nan], [0.5]]), np.zeros(2),
                                         np.ones((2, 1), bool)), tmp_path)
    for name in ("boxes.txt", "boxes_0.txt"):
        lines = (tmp_path / name).read_text().splitlines()
        assert lines == ["10.0000,20.0000,30.0000,40.0000", "10.1235,20.9877,30.0000,40.0000"], name
    # Files of 2 decimals (siamtrack before 4) and of 4 read alike, with the project's readers.
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "clip.txt").write_text("10.00,20.00,30.00,40.00\n10.12,20.99,30.00,40.00\n")
    (tmp_path / "new").mkdir()
    (tmp_path / "boxes.txt").rename(tmp_path / "new" / "clip.txt")
    seq = type("Seq", (), {"name": "clip", "__len__": lambda self: 2})()
    for folder, decimals in (("old", 2), ("new", 4)):
        np.testing.assert_array_equal(parse_boxes(tmp_path / folder / "clip.txt"), boxes.round(decimals))
        np.testing.assert_array_equal(read_toolkit_results(tmp_path / folder, [seq])["clip"], boxes.round(decimals))


def test_track_cli_one_box_in_a_list_keeps_the_single_format(clip: dict, tmp_path: Path) -> None:
    out = tmp_path / "out"
    x, y, w, h = clip["boxes"][0]
    proc = _run(f"bundle={clip['bundle']}", f"input={clip['folder']}", f"boxes=[[{x},{y},{w},{h}]]",
                f"output={out}", "threads=1", "show_progress=false")
    assert proc.returncode == 0, proc.stderr
    assert np.loadtxt(out / "boxes.txt", delimiter=",", ndmin=2).shape == (N_FRAMES, 4)
    assert not (out / "boxes_0.txt").exists()


@pytest.mark.parametrize("overrides, message", [
    (["boxes=[[1,1,5,5],[1,1,5]]"], r"boxes\[1\] must be 4 numbers"),
    (["box=[1,1,5,5]", "boxes=[[1,1,5,5]]"], "not both"),
    ([], "missing required setting box"),
    (["boxes=[[1,1,5,5],[9,9,5,5]]", "multi.low=0.9"], "low"),
])
def test_track_cli_bad_boxes(clip: dict, tmp_path: Path, overrides: list[str], message: str) -> None:
    proc = _run(f"bundle={clip['bundle']}", f"input={clip['folder']}", *overrides, f"output={tmp_path / 'out'}")
    assert proc.returncode != 0
    assert re.search(message, proc.stderr), proc.stderr


def test_parse_boxes_forms() -> None:
    from siamtrack.cli.track import parse_boxes
    expected = [[1, 2, 3, 4], [5, 6, 7, 8]]
    for given in ("[[1,2,3,4],[5,6,7,8]]", "1,2,3,4;5,6,7,8", expected):
        np.testing.assert_allclose(parse_boxes(given), expected)
    with pytest.raises(ValueError, match=r"boxes must be \[\[x,y,w,h\]"):
        parse_boxes("[[1,2,3,4],[5,6,x,8]]")


def test_track_cli_backend_is_chosen_by_name_and_an_unknown_one_lists_the_known(clip: dict, tmp_path: Path) -> None:
    x, y, w, h = clip["boxes"][0]
    common = [f"bundle={clip['bundle']}", f"input={clip['folder']}", f"box=[{x},{y},{w},{h}]", "show_progress=false"]
    same = _run(*common, f"output={tmp_path / 'ort'}", "backend=onnxruntime", "threads=1")
    assert same.returncode == 0, same.stderr
    unknown = _run(*common, f"output={tmp_path / 'x'}", "backend=tensorrt")
    assert unknown.returncode != 0 and "Could not find 'backend/tensorrt'" in unknown.stderr
    assert re.search(r"Available options in 'backend':\s+onnxruntime\s+torch", unknown.stderr), unknown.stderr
    # the torch backend takes a checkpoint, not onnxruntime's threads: the option is refused by name
    refused = _run(*common, f"output={tmp_path / 't'}", "backend=torch", "threads=1")
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert "error: backend 'torch' takes no option(s) ['threads']; its options: ['model', 'checkpoint']" in \
        refused.stderr, refused.stderr
