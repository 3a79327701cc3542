"""Measured compute peaks: what "fraction of the limit" is relative to."""

from __future__ import annotations

import time

import numpy as np
import torch

__all__ = ["matmul_peak_gflops", "ort_int8_matmul_peak_gflops"]


def matmul_peak_gflops(dtype: torch.dtype = torch.float32, max_n: int = 2048, budget_s: float = 0.25,
                       repeats: int = 3, device: str = "cpu") -> float:
    """Best GFLOP/s of a square matrix product in ``dtype`` (torch, current threads).

    The side grows from 256 while one product takes under ``budget_s`` (up to
    ``max_n``), so a precision the hardware runs slowly (bf16 without native
    instructions: ~1 GFLOP/s) is measured in seconds, not minutes.
    """
    sync = torch.cuda.synchronize if device != "cpu" else (lambda: None)

    def timed(a: torch.Tensor, b: torch.Tensor) -> float:
        sync()
        t0 = time.perf_counter()
        torch.mm(a, b)
        sync()
        return time.perf_counter() - t0

    n, best = 256, 0.0
    while True:
        a = torch.randn(n, n, device=device).to(dtype)
        b = torch.randn(n, n, device=device).to(dtype)
        first = timed(a, b)  # warm-up: packing buffers, library dispatch
        seconds = min(timed(a, b) for _ in range(repeats)) if first < 4 * budget_s else first
        best = max(best, 2.0 * n ** 3 / seconds / 1e9)
        if n >= max_n or seconds > budget_s:
            return best
        n *= 2


def ort_int8_matmul_peak_gflops(threads: int | None = None, n: int = 1024, repeats: int = 5) -> float:
    """Best-of-``repeats`` GOP/s of onnxruntime's ``MatMulInteger`` (uint8 × int8), the int8 ceiling."""
    import onnxruntime as ort
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("MatMulInteger", ["a", "b"], ["y"])], "int8_peak",
        [helper.make_tensor_value_info("a", TensorProto.UINT8, [n, n]),
         helper.make_tensor_value_info("b", TensorProto.INT8, [n, n])],
        [helper.make_tensor_value_info("y", TensorProto.INT32, [n, n])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    feed = {"a": rng.integers(0, 255, (n, n), dtype=np.uint8), "b": rng.integers(-127, 127, (n, n), dtype=np.int8)}
    sess.run(None, feed)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        sess.run(None, feed)
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n ** 3 / best / 1e9
