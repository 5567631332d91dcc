"""Milliseconds per planned action of the MPC planner, against this machine's FLOP floor.

A PETS-sized objective: an ensemble of 5 MLPs with 3 hidden layers of 64, observation 60, action 2,
N = 500 samples, k = 50 elites, M = 5 iterations, horizon 24 decoded from a latent horizon of 4 by a
2 x 256 decoder, one particle per ensemble member (TSinf). The FLOP floor counts the multiply-adds of
the ensemble's and the decoder's matrix products only, at the large-matmul GFLOP/s measured in the
same run; ``time / floor`` is how far the planner is from that bound.

Run: ``python benchmarks/planner_speed.py [--repeats 10] [--device cpu]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_cdcem.common.mpc.policies import MPCPolicy
from sb3_cdcem.common.planning.cem import CEMConfig

OBS, ACT, N, K, M, H, HL = 60, 2, 500, 50, 5, 24, 4
ENSEMBLE, HIDDEN, DECODER = 5, (64, 64, 64), (256, 256)


def matmul_gflops(device: th.device, n: int = 2048, repeats: int = 10) -> float:
    """Large square matmul throughput (GFLOP/s) in float32."""
    a, b = th.randn(n, n, device=device), th.randn(n, n, device=device)
    for _ in range(3):
        a @ b
    _sync(device)
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    _sync(device)
    return 2 * n**3 * repeats / (time.perf_counter() - start) / 1e9


def mlp_flops(sizes: list[int]) -> int:
    """Multiply-add FLOPs (2 per MAC) of one forward pass through an MLP with these layer sizes."""
    return sum(2 * a * b for a, b in zip(sizes[:-1], sizes[1:]))


def plan_flops(particles: int) -> int:
    """Matrix-product FLOPs of one plan."""
    member = mlp_flops([OBS + ACT, *HIDDEN, 2 * OBS])
    decoder = mlp_flops([HL * ACT, *DECODER, H * ACT])
    return M * N * (particles * H * member + decoder)


def _sync(device: th.device) -> None:
    if device.type == "cuda":
        th.cuda.synchronize()


def build_policy(device: th.device) -> MPCPolicy:
    obs_space = spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (ACT,), np.float32)
    planner = CEMConfig(n_samples=N, n_elites=K, n_iterations=M, kappa=1.0, alpha=0.5, cost_threshold=0.1)
    policy = MPCPolicy(
        obs_space, act_space, lambda _: 1e-4, planner=planner, horizon=H, latent_horizon=HL,
        ensemble_size=ENSEMBLE, n_model_elites=ENSEMBLE, dynamics_hidden=HIDDEN, decoder_hidden=DECODER,
        learn_cost=False, learn_reward=False, n_particles=ENSEMBLE, propagation="tsinf",
    ).to(device)
    goal = th.zeros(OBS, device=device)
    goal[:2] = 1.0
    policy.set_functions(
        lambda o, a, o2: (o - goal).norm(dim=-1) - (o2 - goal).norm(dim=-1),
        lambda o, a, o2: (o2[..., :2].norm(dim=-1) < 0.3).to(o2.dtype),
    )
    return policy


def time_plan(policy: MPCPolicy, obs: th.Tensor, grad: bool) -> float:
    """Milliseconds of one plan (with gradient: forward plus backward into the decoder)."""
    start = time.perf_counter()
    if grad:
        plan, _ = policy.plan(obs)
        ret, cost = policy.evaluate(obs, plan.unsqueeze(1))
        (cost - ret).sum().backward()
    else:
        with th.no_grad():
            policy.plan(obs)
    _sync(obs.device)
    return (time.perf_counter() - start) * 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    device = th.device(args.device)
    th.manual_seed(0)
    policy = build_policy(device)
    obs = th.randn(1, OBS, device=device)
    flops = plan_flops(ENSEMBLE)
    for grad in (False, True):
        time_plan(policy, obs, grad)  # warm-up
    # Interleave the matmul measurement with the plans and keep the best of each: on a shared, noisy
    # machine the best times are the least disturbed ones, and both sides see the same conditions.
    gflops, best = 0.0, {False: float("inf"), True: float("inf")}
    for _ in range(args.repeats):
        gflops = max(gflops, matmul_gflops(device, repeats=3))
        for grad in (False, True):
            best[grad] = min(best[grad], time_plan(policy, obs, grad))
    floor_ms = flops / (gflops * 1e9) * 1000.0
    print(f"device {device}, torch {th.__version__}, threads {th.get_num_threads()}, "
          f"large-matmul {gflops:.1f} GFLOP/s (best of {args.repeats}), one plan {flops / 1e9:.2f} GFLOP")
    print()
    print("| mode | ms / action (best) | FLOP floor (ms) | time / floor |")
    print("|---|---:|---:|---:|")
    for grad in (False, True):
        # With gradient the floor is about 3x the forward floor (backward ~ 2x forward).
        floor = floor_ms * (3.0 if grad else 1.0)
        ms = best[grad]
        print(f"| {'with gradient' if grad else 'no gradient'} | {ms:.1f} | {floor:.1f} | {ms / floor:.2f} |")


if __name__ == "__main__":
    main()
