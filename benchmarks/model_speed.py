"""Timings of the PETS ensemble: batched forward, one propagation step, and a planning rollout.

Usage: ``python benchmarks/model_speed.py [--device cpu|cuda] [--repeats 20]``. Prints a table of
median wall-clock milliseconds per call.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch as th

from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.planning.rollout import model_rollout
from sb3_cdcem.envs.hazard_point import HazardPointEnv


def _median_ms(fn: Callable[[], object], repeats: int, device: th.device) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            th.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            th.cuda.synchronize()
        times.append((time.perf_counter() - start) * 1e3)
    return sorted(times)[len(times) // 2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    device = th.device(args.device)
    env = HazardPointEnv()
    model = ProbabilisticEnsemble(4, 2, device=device).eval()
    rows = []
    for n_rows in (1_000, 10_000):
        obs, act = th.randn(7, n_rows, 4, device=device), th.randn(7, n_rows, 2, device=device)
        with th.no_grad():
            rows.append((f"forward E=7 x {n_rows}", _median_ms(lambda o=obs, a=act: model(o, a), args.repeats, device)))
    for prop in ("tsinf", "ts1", "expectation"):
        m = 500 * 5
        obs, act = th.randn(m, 4, device=device), th.randn(m, 2, device=device)
        with th.no_grad():
            rows.append((f"step {prop} M={m}", _median_ms(lambda p=prop, o=obs, a=act: model.step(o, a, p),
                                                          args.repeats, device)))
    obs, act = th.randn(2499, 4, device=device), th.randn(2499, 2, device=device)
    idx = th.arange(2499, device=device) % 5
    with th.no_grad():
        rows.append(("step tsinf grouped M=2499", _median_ms(lambda: model.step(obs, act, "tsinf", member_idx=idx),
                                                             args.repeats, device)))
    for b, n, h, grad in ((1, 500, 15, False), (1, 100, 24, True), (32, 100, 24, True)):
        obs0 = th.randn(b, 4, device=device)
        actions = th.rand(b, n, h, 2, device=device).mul(2).sub(1).requires_grad_(grad)

        def run(o: th.Tensor = obs0, a: th.Tensor = actions, g: bool = grad) -> None:
            with th.set_grad_enabled(g):
                ret, cost = model_rollout(model, o, a, env.torch_reward, env.torch_cost_smooth, n_particles=5)
                if g:
                    (ret - cost).sum().backward()

        label = f"rollout B={b} N={n} H={h} P=5" + (" +backward" if grad else "")
        rows.append((label, _median_ms(run, max(3, args.repeats // 4), device)))
    print(f"device: {device}, torch threads: {th.get_num_threads()}")
    print(f"{'case':<40} {'median ms':>10}")
    for name, ms in rows:
        print(f"{name:<40} {ms:>10.3f}")


if __name__ == "__main__":
    main()
