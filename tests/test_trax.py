"""``siamtrack-trax``: the vot-trax client gets, frame for frame, the boxes the runtime returns.

The server runs as a subprocess with torch blocked (it must need only the
runtime), driven by vot-trax's own ``trax.client.Client`` the way the VOT
toolkit drives a ``protocol = trax`` tracker: over the child's stdin/stdout
(the toolkit's default) or a TCP port announced in ``TRAX_SOCKET``.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

trax = pytest.importorskip("trax", reason="optional TraX support (pip install 'siamtrack[trax]')")
import trax.client  # noqa: E402

from siamtrack.cli.trax import TraxInputError, decode_image, region_to_box  # noqa: E402
from siamtrack.data.sequences import render_sequence  # noqa: E402
from siamtrack.runtime import load_tracker  # noqa: E402
from test_export import exported  # noqa: E402,F401  (tiny untrained SiamFC bundle, module-scoped)

REPO = Path(__file__).resolve().parents[1]

# Starts siamtrack-trax with torch made unimportable: the server must run on the torch-free runtime.
LAUNCHER = textwrap.dedent("""
    import sys

    class BlockTorch:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is blocked in this test: " + name)
            return None

    sys.meta_path.insert(0, BlockTorch())
    from siamtrack.cli.trax import main
    main()
""")


@pytest.fixture(scope="module")
def bundle(exported) -> Path:  # noqa: F811
    return exported[3]


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> tuple[list[str], list[np.ndarray], np.ndarray]:
    """Six synthetic frames written as JPEG; returns (paths, the same files decoded, ground truth)."""
    folder = tmp_path_factory.mktemp("clip")
    sequence = render_sequence(seed=3, index=1, length=6, frame_size=(144, 192))
    paths = []
    for t in range(len(sequence)):
        path = folder / f"{t + 1:08d}.jpg"
        assert cv2.imwrite(str(path), sequence.frame(t))
        paths.append(str(path))
    decoded = [cv2.imread(p, cv2.IMREAD_COLOR) for p in paths]  # JPEG is lossy: compare on what was decoded
    return paths, decoded, sequence.boxes


@pytest.fixture
def launcher(tmp_path: Path) -> Path:
    path = tmp_path / "serve.py"
    path.write_text(LAUNCHER)
    return path


def start_server(launcher: Path, *args: str, env_extra: dict | None = None) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", **(env_extra or {}))
    # cwd elsewhere, as the toolkit runs trackers in a temp folder: nothing may depend on it.
    return subprocess.Popen([sys.executable, str(launcher), "threads=1", *args], cwd=launcher.parent,
                            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def over_the_wire(box) -> np.ndarray:
    """What a client reads for ``box``: libtrax stores float32 and writes rectangles with 4 decimals."""
    return np.array([np.float32(float(f"{float(np.float32(v)):.4f}")) for v in box], np.float64)


def direct_run(bundle: Path, frames: list[np.ndarray], box) -> tuple[list[np.ndarray], list[float]]:
    """Boxes and scores from the runtime itself on the same frames."""
    tracker = load_tracker(bundle, threads=1)
    tracker.init(frames[0], box)
    results = [tracker.update(frame) for frame in frames[1:]]
    return [b for b, _ in results], [s for _, s in results]


def test_client_gets_the_runtime_boxes_frame_for_frame(bundle: Path, clip, launcher: Path):
    paths, decoded, truth = clip
    init = np.round(truth[0])  # integers: the same numbers on both sides of the wire
    boxes, scores = direct_run(bundle, decoded, init)

    server = start_server(launcher, f"bundle={bundle}")
    lines: list[str] = []
    try:
        client = trax.client.Client(stream=(server.stdin.fileno(), server.stdout.fileno()), log=lines.append)
        assert client.tracker_name == bundle.name and client.tracker_family == "siamtrack"
        assert set(client.region_formats) == {"rectangle", "polygon"} and "path" in client.image_formats
        assert client.channels == ["color"] and client.get("multiobject") is False

        objects, _ = client.initialize({"color": trax.FileImage.create(paths[0])},
                                       [(trax.Rectangle.create(*init), {})], {})
        assert len(objects) == 1 and objects[0][0].type == "rectangle"
        np.testing.assert_array_equal(objects[0][0].bounds(), init)
        for t in range(1, len(paths)):
            objects, _ = client.frame({"color": trax.FileImage.create(paths[t])}, {}, [])
            (region, properties), = objects
            np.testing.assert_array_equal(region.bounds(), over_the_wire(boxes[t - 1]), err_msg=f"frame {t}")
            assert float(properties["confidence"]) == scores[t - 1], f"frame {t}"
        client.quit()
        assert server.wait(timeout=20) == 0
    finally:
        if server.poll() is None:
            server.kill()
        stderr = server.communicate(timeout=10)[1].decode()
    assert f"client quit after {len(paths)} frames" in stderr, stderr
    assert sorted(os.listdir(launcher.parent)) == ["serve.py"]  # Hydra wrote no output folder or log file
    # stdout is the protocol channel: nothing but TraX messages may appear there.
    assert all(line.startswith("@@TRAX:") for line in "".join(lines).splitlines() if line.strip()), lines
    # the tracker really moved, so equality above is not two frozen boxes
    assert not np.allclose(boxes[-1], init)


def test_polygons_memory_buffer_socket_and_several_objects(bundle: Path, clip, launcher: Path):
    paths, decoded, truth = clip
    x, y, w, h = np.round(truth[0])
    # A diamond inside the target (quarter pixels: exact in float32 and in 4 decimals): its box by hand.
    diamond = [(x + w / 2, y + 0.25), (x + w - 0.5, y + h / 2), (x + w / 2, y + h - 0.75), (x + 0.5, y + h / 2)]
    diamond_box = np.array([x + 0.5, y + 0.25, w - 1.0, h - 1.0])
    other = np.array([10.0, 12.0, 30.0, 24.0])
    expected = [direct_run(bundle, decoded, box) for box in (diamond_box, other)]

    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    server = start_server(launcher, f"bundle={bundle}", "multiobject=true", env_extra={"TRAX_SOCKET": str(port)})
    try:
        # the toolkit's socket mode: the client listens, the server connects; log=None crashes vot-trax 4.0.2
        client = trax.client.Client(stream=listener.fileno(), timeout=60, log=lambda _: None)
        assert client.get("multiobject") is True
        objects, _ = client.initialize({"color": trax.FileImage.create(paths[0])},
                                       [(trax.Polygon.create(diamond), {}), (trax.Rectangle.create(*other), {})], {})
        np.testing.assert_array_equal(objects[0][0].bounds(), diamond_box)
        np.testing.assert_array_equal(objects[1][0].bounds(), other)
        for t in range(1, len(paths)):
            if t % 2:  # raw RGB pixels
                image = trax.MemoryImage.create(cv2.cvtColor(decoded[t], cv2.COLOR_BGR2RGB))
            else:  # the JPEG file's bytes
                image = trax.BufferImage.create(Path(paths[t]).read_bytes())
            objects, _ = client.frame({"color": image}, {}, [])
            assert len(objects) == 2
            for (region, properties), (boxes, scores) in zip(objects, expected):
                np.testing.assert_array_equal(region.bounds(), over_the_wire(boxes[t - 1]), err_msg=f"frame {t}")
                assert float(properties["confidence"]) == scores[t - 1]

        # An image OpenCV cannot read ends the session with a reason, and the server exits 1 saying why.
        not_an_image = launcher.parent / "frame.jpg"
        not_an_image.write_text("not a JPEG")
        with pytest.raises(trax.TraxException, match="cannot read image .*frame.jpg: OpenCV cannot decode it"):
            client.frame({"color": trax.FileImage.create(str(not_an_image))}, {}, [])
        assert server.wait(timeout=20) == 1
    finally:
        if server.poll() is None:
            server.kill()
        stderr = server.communicate(timeout=10)[1].decode()
        listener.close()
    assert "siamtrack-trax: error: cannot read image" in stderr, stderr


def test_missing_bundle_is_named_before_any_handshake(tmp_path: Path, launcher: Path):
    server = start_server(launcher, "bundle=exported/nope")
    stdout, stderr = server.communicate(timeout=60)
    assert server.returncode == 1
    assert stdout == b""  # no hello: a client sees the process end, the log says why
    assert "bundle folder exported/nope does not exist" in stderr.decode()
    assert "give bundle= an absolute path" in stderr.decode()


def test_regions_and_images_are_converted_or_refused_by_name(tmp_path: Path):
    polygon = trax.Polygon.create([(4.0, 2.5), (9.0, 6.0), (5.5, 11.25)])
    np.testing.assert_array_equal(region_to_box(polygon), [4.0, 2.5, 5.0, 8.75])  # min/max by hand
    np.testing.assert_array_equal(region_to_box(trax.Rectangle.create(1.5, 2.0, 3.0, 4.25)), [1.5, 2.0, 3.0, 4.25])
    with pytest.raises(TraxInputError, match="is a special region; siamtrack-trax accepts rectangles and polygons"):
        region_to_box(trax.Special.create(0))
    with pytest.raises(TraxInputError, match="initialization polygon must have positive width and height"):
        region_to_box(trax.Polygon.create([(1.0, 3.0), (5.0, 3.0), (2.0, 3.0)]))  # flat

    grey = np.arange(20, dtype=np.uint8).reshape(4, 5, 1)
    np.testing.assert_array_equal(decode_image(trax.MemoryImage.create(grey)), np.repeat(grey, 3, axis=2))
    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(decode_image(trax.MemoryImage.create(rgb)), rgb[:, :, ::-1])  # to BGR
    with pytest.raises(TraxInputError, match="dtype uint16 is not supported"):
        decode_image(trax.MemoryImage.create(np.zeros((4, 5), np.uint16)))
    with pytest.raises(TraxInputError, match="url images are not supported"):
        decode_image(trax.URLImage.create("http://example.com/frame.jpg"))
    with pytest.raises(TraxInputError, match="missing.jpg: no such file"):
        decode_image(trax.FileImage.create(str(tmp_path / "missing.jpg")))
    with pytest.raises(TraxInputError, match="cannot decode the 5-byte image buffer"):
        decode_image(trax.BufferImage.create(b"junk!"))


def test_the_backend_is_chosen_by_name_and_a_torch_one_is_refused_in_one_line_without_torch(bundle: Path,
                                                                                           launcher: Path):
    server = start_server(launcher, f"bundle={bundle}", "backend=torch")
    stdout, stderr = server.communicate(timeout=60)
    assert server.returncode == 1 and stdout == b""  # before any handshake
    text = stderr.decode()
    assert "siamtrack-trax: error: backend 'torch' cannot be loaded: torch is blocked in this test" in text, text
    assert "pip install 'siamtrack[train]'" in text and "Traceback" not in text
