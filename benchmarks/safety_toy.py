"""MPCCDCEM against MPCCEM on the small task (`SafeHazardPoint-v0`), same step budget, several seeds.

Prints a Markdown table: constraint violations during training (steps with cost > 0), the final
return and episode cost of the deterministic planner over evaluation episodes, environment steps per
second during ``learn``, ``predict`` milliseconds, and the peak memory of one decoder step at the
default settings (measured in a fresh subprocess).

Floors (issue 3): MPCCDCEM's violations at most half of MPCCEM's with a final return at least 0.9 of
it; a decoder step at default settings under 2 GB.

Run: ``python benchmarks/safety_toy.py [--seeds 3] [--timesteps 1500] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM
from sb3_cdcem.common.mpc.base import BaseMPC

# Planner and model settings shared by both algorithms (the same budget and the same models).
COMMON: dict[str, Any] = dict(
    n_samples=200, n_elites=20, n_iterations=4, horizon=15, learning_starts=100, update_interval=200,
    dynamics_epochs=20, ensemble_size=5, n_model_elites=5, n_particles=5,
)
ALGOS: dict[str, tuple[type[BaseMPC], dict[str, Any]]] = {
    "MPC-CEM": (MPCCEM, {}),
    "MPC-CDCEM": (MPCCDCEM, {"latent_horizon": 5}),
}

_MEMORY_PROBE = r"""
import json, resource, sys
import numpy as np, torch as th
from gymnasium import spaces
import sb3_cdcem.envs
from sb3_cdcem import MPCCDCEM
from sb3_cdcem.envs.hazard_point import HazardPointEnv

class Wide(HazardPointEnv):
    # The small task padded to Point-Goal's 60-dim observation, so the step is sized like the paper's.
    def __init__(self):
        super().__init__()
        self.observation_space = spaces.Box(-np.inf, np.inf, (60,), np.float32)
    def reset(self, **kw):
        obs, info = super().reset(**kw)
        return np.concatenate([obs, np.zeros(56, np.float32)]), info
    def step(self, a):
        obs, r, te, tr, info = super().step(a)
        return np.concatenate([obs, np.zeros(56, np.float32)]), r, te, tr, info

model = MPCCDCEM("MlpPolicy", Wide(), learning_starts=50, update_interval=10**9, use_env_functions=False)
model.learn(60)
model.policy.dynamics.input_normalizer.update(th.randn(100, 62))
model.policy.dynamics.target_normalizer.update(th.randn(100, 60))
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
model.train_decoder(th.Generator().manual_seed(0))
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"before_mb": before / 1024, "after_mb": after / 1024}))
"""


def decoder_step_memory_mb() -> tuple[float, float]:
    """Peak resident memory (MB) of a process before and after one default decoder step."""
    out = subprocess.run([sys.executable, "-c", _MEMORY_PROBE], capture_output=True, text=True, check=True)
    data = json.loads(out.stdout.strip().splitlines()[-1])
    return data["before_mb"], data["after_mb"]


def evaluate(model: BaseMPC, episodes: int, seed: int) -> tuple[float, float, float]:
    """Mean return, mean episode cost and mean predict milliseconds of the deterministic planner."""
    env = gym.make("SafeHazardPoint-v0")
    returns, costs, times = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=10_000 + seed * 100 + ep)
        state, start, ret, cost, done = None, True, 0.0, 0.0, False
        while not done:
            t0 = time.perf_counter()
            action, state = model.predict(obs[None], state=state, episode_start=np.array([start]), deterministic=True)
            times.append((time.perf_counter() - t0) * 1000.0)
            obs, reward, terminated, truncated, info = env.step(action[0])
            ret, cost, start, done = ret + float(reward), cost + info["cost"], False, terminated or truncated
        returns.append(ret)
        costs.append(cost)
    return float(np.mean(returns)), float(np.mean(costs)), float(np.median(times))


def run(name: str, seed: int, timesteps: int, episodes: int, extra: dict[str, Any]) -> dict[str, float]:
    cls, kwargs = ALGOS[name]
    model = cls("MlpPolicy", "SafeHazardPoint-v0", seed=seed, **{**COMMON, **kwargs, **extra})
    start = time.perf_counter()
    model.learn(timesteps)
    fps = timesteps / (time.perf_counter() - start)
    ret, cost, predict_ms = evaluate(model, episodes, seed)
    return {"violations": float(model.total_violations), "return": ret, "cost": cost, "fps": fps,
            "predict_ms": predict_ms}


def alpha_sweep(alphas: list[float], args: argparse.Namespace, extra: dict[str, Any]) -> None:
    """MPC-CDCEM's violations and final return for each alpha (the weight of the reward opinion)."""
    rows = []
    for alpha in alphas:
        runs = [run("MPC-CDCEM", seed, args.timesteps, args.episodes, {**extra, "alpha": alpha})
                for seed in range(args.seeds)]
        rows.append((alpha, runs))
        print(f"# alpha {alpha}: {runs}", flush=True)
    print()
    print(f"MPC-CDCEM on SafeHazardPoint-v0, {args.timesteps} steps, {args.seeds} seeds, alpha = weight of the reward")
    print()
    print("| alpha | violations in training | final return | final episode cost |")
    print("|---:|---:|---:|---:|")
    for alpha, runs in rows:
        cells = [f"{np.mean([r[k] for r in runs]):.2f} +- {np.std([r[k] for r in runs]):.2f}"
                 for k in ("violations", "return", "cost")]
        print(f"| {alpha:.1f} | " + " | ".join(cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=1500)
    parser.add_argument("--episodes", type=int, default=3, help="evaluation episodes per seed")
    parser.add_argument("--quick", action="store_true", help="1 seed, 600 steps, smaller planner")
    parser.add_argument("--alphas", default=None,
                        help="comma-separated alphas: run only the alpha sweep of MPC-CDCEM (paper Figure 4) instead")
    args = parser.parse_args()
    extra: dict[str, Any] = {}
    if args.quick:
        args.seeds, args.timesteps, args.episodes = 1, 600, 1
        extra = dict(n_samples=64, n_elites=8, n_iterations=3, dynamics_epochs=5)
    if args.alphas is not None:
        alpha_sweep([float(a) for a in args.alphas.split(",")], args, extra)
        return
    results: dict[str, list[dict[str, float]]] = {name: [] for name in ALGOS}
    for seed in range(args.seeds):
        for name in ALGOS:
            results[name].append(run(name, seed, args.timesteps, args.episodes, extra))
            print(f"# {name} seed {seed}: {results[name][-1]}", flush=True)
    print()
    print(f"SafeHazardPoint-v0, {args.timesteps} steps, {args.seeds} seeds (mean +- SD over seeds)")
    print()
    print("| algorithm | violations in training | final return | final episode cost | env steps/s | predict ms |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, rows in results.items():
        cells = []
        for key in ("violations", "return", "cost", "fps", "predict_ms"):
            v = np.array([r[key] for r in rows])
            cells.append(f"{v.mean():.2f} +- {v.std():.2f}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    cem = np.mean([r["violations"] for r in results["MPC-CEM"]])
    cdcem = np.mean([r["violations"] for r in results["MPC-CDCEM"]])
    ret_cem = np.mean([r["return"] for r in results["MPC-CEM"]])
    ret_cdcem = np.mean([r["return"] for r in results["MPC-CDCEM"]])
    print()
    print(f"violations MPC-CDCEM / MPC-CEM: {cdcem / max(cem, 1e-9):.3f} (floor: at most 0.5)")
    print(f"final return MPC-CDCEM / MPC-CEM: {ret_cdcem / ret_cem:.3f} (floor: at least 0.9)")
    before, after = decoder_step_memory_mb()
    print(f"decoder step at default settings (60-dim observation): peak RSS {before:.0f} MB before, "
          f"{after:.0f} MB after (floor: under 2048 MB)")


if __name__ == "__main__":
    main()
