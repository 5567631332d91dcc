"""Speed and accuracy of the LML projection (``sb3_cdcem.common.planning.lml.lml``).

Prints a Markdown table: median forward and forward+backward times, and the worst
``|row sum - k|`` (the sum taken in float64), for float32 and float64 inputs.

Run from the repository root::

    python benchmarks/lml_speed.py                    # torch's default thread count
    OMP_NUM_THREADS=1 python benchmarks/lml_speed.py  # one thread
    python benchmarks/lml_speed.py --device cuda

Target (float32, 2-core CPU): forward at (256, 1000, 100) under 8 ms with row sums within 1e-4.
"""

from __future__ import annotations

import argparse

import torch
from torch.utils import benchmark

from sb3_cdcem.common.planning.lml import lml

CASES: list[tuple[int, int, int]] = [(1, 500, 50), (64, 500, 50), (256, 1000, 100), (16, 10000, 1000)]


def _time_ms(fn, min_run_time: float) -> tuple[float, float]:
    """:return: (median, min) milliseconds per call over torch.utils.benchmark's blocks"""
    fn()  # warm-up
    fn()
    m = benchmark.Timer(stmt="fn()", globals={"fn": fn}).blocked_autorange(min_run_time=min_run_time)
    return m.median * 1e3, min(m.times) * 1e3


def measure(batch: int, n: int, k: int, dtype: torch.dtype, device: torch.device, tau: float,
            min_run_time: float) -> tuple[float, float, float, float]:
    """:return: (forward median ms, forward min ms, forward+backward median ms, worst |row sum - k|)"""
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(batch, n, generator=gen, dtype=dtype).to(device)
    xg = x.clone().requires_grad_(True)
    weights = torch.randn(batch, n, generator=gen, dtype=dtype).to(device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)

    def fwd() -> None:
        lml(x, k, tau)
        sync()

    def fwd_bwd() -> None:
        (lml(xg, k, tau) * weights).sum().backward()
        sync()

    t_f, t_f_min = _time_ms(fwd, min_run_time)
    t_fb, _ = _time_ms(fwd_bwd, min_run_time)
    err = float((lml(x, k, tau).double().sum(-1) - k).abs().max())
    return t_f, t_f_min, t_fb, err


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--tau", type=float, default=1.0)
    parser.add_argument("--min-run-time", type=float, default=0.5, help="seconds of timing per cell")
    args = parser.parse_args()
    device = torch.device(args.device)
    print(f"torch {torch.__version__}, device {device}, torch.get_num_threads() = {torch.get_num_threads()}, "
          f"tau = {args.tau}; scores ~ N(0, 1); ms per call: median and fastest torch.utils.benchmark block\n")
    print("| batch | n | k | f32 fwd ms | f32 fwd min ms | f32 fwd+bwd ms | f32 max abs(sum-k) "
          "| f64 fwd ms | f64 fwd min ms | f64 fwd+bwd ms | f64 max abs(sum-k) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for batch, n, k in CASES:
        cells = [f"{batch}", f"{n}", f"{k}"]
        for dtype in (torch.float32, torch.float64):
            t_f, t_f_min, t_fb, err = measure(batch, n, k, dtype, device, args.tau, args.min_run_time)
            cells += [f"{t_f:.3f}", f"{t_f_min:.3f}", f"{t_fb:.3f}", f"{err:.1e}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
