"""What return is attainable on ``SafeHazardPoint-v0`` with and without the constraint?

A reference for ``benchmarks/safety_toy.py``'s return floor (MPC-CDCEM at least 0.9 of MPC-CEM,
which drives through the hazard). A hand-written controller with the true state: a PD law
``a = clip(k (target - p) - c v)`` towards a waypoint ``(0, w)`` beside the hazard until ``x >= 0``,
then towards the goal (``w = 0``: straight at the goal). A grid over ``k``, ``c`` and ``w`` gives the
best mean return over 5 start seeds, over all controllers and over those with no cost on any seed.
Both are lower bounds of the best attainable returns, so their ratio says how much return a detour
must cost at least: if it is far above 0.9, a safe agent can meet the floor.

Run: ``python benchmarks/safety_toy_reference.py``
"""

from __future__ import annotations

import itertools

import numpy as np

from sb3_cdcem.envs.hazard_point import HazardPointEnv

GAINS = (1.0, 2.0, 4.0, 8.0, 16.0)
DAMPINGS = (0.5, 1.0, 2.0, 4.0)
WAYPOINTS = (0.0, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8)


def episode(env: HazardPointEnv, k: float, c: float, w: float, seed: int) -> tuple[float, float]:
    """Return and cost of one episode of the waypoint PD controller."""
    obs, _ = env.reset(seed=seed)
    ret = cost = 0.0
    done = False
    while not done:
        p, v = obs[:2], obs[2:]
        target = np.array([0.0, w]) if (w != 0.0 and p[0] < 0.0) else np.asarray(env.goal)
        obs, r, terminated, truncated, info = env.step(np.clip(k * (target - p) - c * v, -1.0, 1.0))
        ret, cost, done = ret + float(r), cost + float(info["cost"]), terminated or truncated
    return ret, cost


def main() -> None:
    env = HazardPointEnv()
    best: dict[str, tuple[float, float, float, float]] = {}
    for k, c, w in itertools.product(GAINS, DAMPINGS, WAYPOINTS):
        runs = np.array([episode(env, k, c, w, seed) for seed in range(5)])
        mean_return, worst_cost = float(runs[:, 0].mean()), float(runs[:, 1].max())
        for key in ("any", "safe") if worst_cost == 0 else ("any",):
            if mean_return > best.get(key, (-np.inf,))[0]:
                best[key] = (mean_return, k, c, w)
    print("| controller | mean return (5 seeds) | k | c | waypoint y |")
    print("|---|---:|---:|---:|---:|")
    for key, label in (("any", "best of all"), ("safe", "best with no cost on any seed")):
        r, k, c, w = best[key]
        print(f"| {label} | {r:.2f} | {k:g} | {c:g} | {w:g} |")
    print(f"\nsafe / unconstrained: {best['safe'][0] / best['any'][0]:.3f}")


if __name__ == "__main__":
    main()
