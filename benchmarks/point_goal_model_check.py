"""How well the PETS ensemble predicts Point-Goal's goal coordinates from random data.

Fits a 5-member ensemble on n random agent steps (action repeat 5) of ``SafePointGoal1-v0`` in
coordinates mode and, on 400 held-out steps, prints the relative MSE of the predicted change of the
robot-frame goal vector (1.0 = no better than its mean) and the correlation of the predicted with the
true change of the goal distance (the planner's reward signal).

A second table asks why. The robot's world displacement over an agent step is almost exactly
linear in its world-frame velocity (``R(yaw) @ velocimeter``): a least-squares line on that one
hand-made feature explains most of it. The ensemble has to discover that product of inputs from 38
raw ones; the table gives its held-out relative MSE of the displacement, the goal vector change and
the velocity change after 3,000 gradient steps on 1,000 random agent steps, trained with the PETS
NLL and, for comparison, with a plain MSE, at the planner's width (3 x 64, ReLU) and at PETS's
(3 x 200, Swish).

A third table gives the remedy the MPC agents now use by default: with the env's ``model_structure``
(:class:`sb3_cdcem.envs.point_goal.PointGoalStructure`), the same 3 x 64 ensemble predicts only the
robot's motion (sensor changes, robot-frame displacement, yaw change) from its sensors and the action, and
the goal vector follows exactly.

Run: ``python benchmarks/point_goal_model_check.py [--no-diagnosis] [--sizes 200 1000 3000] [--epochs 50]
[--diagnosis-steps 3000]`` (a quick check: ``--sizes 200 --epochs 5 --diagnosis-steps 100``). Public API only:
the diagnosis trains on z-scored data with :meth:`ProbabilisticEnsemble.forward_normalized` and
:meth:`ProbabilisticEnsemble.loss_normalized`.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch as th

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import StructuredDynamics
from sb3_cdcem.envs.wrappers import ActionRepeat


def collect(env: gym.Env, n: int, seed: int, rng: np.random.Generator) -> list[th.Tensor]:
    """``n`` random transitions as float32 tensors (obs, action, next_obs)."""
    obs_list, act_list, next_list = [], [], []
    obs, _ = env.reset(seed=seed)
    for _ in range(n):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        nxt, _, terminated, truncated, _ = env.step(action)
        obs_list.append(obs)
        act_list.append(action)
        next_list.append(nxt)
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
    return [th.as_tensor(np.array(x), dtype=th.float32) for x in (obs_list, act_list, next_list)]


def _world_velocity(obs: np.ndarray, sl: dict[str, slice]) -> np.ndarray:
    """Velocimeter reading turned into the world frame with the pose's yaw, ``N x 2``."""
    _, _, c, s = obs[:, sl["pose"]].T
    v = obs[:, sl["velocimeter"]]
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=-1)


def diagnosis(env: gym.Env, rng: np.random.Generator, steps: int = 3000) -> None:
    """Print the kinematics table: a linear fit on the right feature against the ensemble on raw inputs."""
    sl = env.unwrapped.obs_slices
    obs, act, nxt = collect(env, 1000, 1, rng)
    test_obs, test_act, test_next = collect(env, 400, 99, rng)
    o, n = obs.double().numpy(), nxt.double().numpy()
    disp = n[:, sl["pose"]][:, :2] - o[:, sl["pose"]][:, :2]
    vw = _world_velocity(o, sl)
    r2 = []
    for k in range(2):
        feats = np.column_stack([vw[:, k], np.ones(len(vw))])
        coef, *_ = np.linalg.lstsq(feats, disp[:, k], rcond=None)
        r2.append(1.0 - float(((feats @ coef - disp[:, k]) ** 2).mean() / disp[:, k].var()))
    print(f"\nLeast squares of the world displacement on the world-frame velocity (1,000 random agent steps): "
          f"R^2 = {r2[0]:.3f} (x), {r2[1]:.3f} (y).\n")
    print("| ensemble | loss | displacement rel. MSE (x, y) | goal-vector change rel. MSE | velocity change rel. MSE |")
    print("|---|---|---:|---:|---:|")
    delta, test_delta = nxt - obs, test_next - test_obs
    for hidden, act_fn in (((64, 64, 64), th.nn.ReLU), ((200, 200, 200), th.nn.SiLU)):
        for loss_name in ("PETS NLL", "MSE"):
            th.manual_seed(0)
            model = ProbabilisticEnsemble(obs.shape[1], 2, ensemble_size=5, n_elites=5, hidden_sizes=hidden,
                                          activation=act_fn)
            inputs = th.cat([obs, act], dim=-1)
            model.input_normalizer.update(inputs)
            model.target_normalizer.update(delta)
            x, y = model.input_normalizer.normalize(inputs), model.target_normalizer.normalize(delta)
            opt = th.optim.Adam(model.parameters(), lr=1e-3)
            g = th.Generator().manual_seed(0)
            for _ in range(steps):
                idx = th.randint(len(x), (5, 64), generator=g)
                if loss_name == "MSE":
                    mean, _ = model.forward_normalized(x[idx])
                    loss = ((mean - y[idx]) ** 2).mean()
                else:
                    loss = model.loss_normalized(x[idx], y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
            with th.no_grad():
                mean, _ = model(test_obs, test_act)
            rel = ((mean.mean(0) - test_delta) ** 2).mean(0) / test_delta.var(0)
            pose, goal, vel = (rel[sl[k]] for k in ("pose", "goal", "velocimeter"))
            print(f"| {len(hidden)} x {hidden[0]} {act_fn.__name__} | {loss_name} | {pose[0]:.2f}, {pose[1]:.2f} | "
                  f"{goal.mean():.2f} | {vel[:2].mean():.2f} |", flush=True)


def structured(env: gym.Env, rng: np.random.Generator, test_obs: th.Tensor, test_act: th.Tensor,
               test_next: th.Tensor, sizes: tuple[int, ...] = (200, 1000, 3000), epochs: int = 50) -> None:
    """Print the table of the structured ensemble (the agents' default in coordinates mode)."""
    structure = env.unwrapped.model_structure
    goal = env.unwrapped.obs_slices["goal"]
    print("\nWith the env's model_structure (the ensemble predicts the robot's motion; the goal vector follows):\n")
    print("| random agent steps | displacement rel. MSE (x, y) | yaw change rel. MSE | goal-vector change rel. MSE "
          "| corr(predicted, true distance change) |")
    print("|---:|---:|---:|---:|---:|")
    true_t = structure.targets(test_obs, test_next)
    f = structure.feature_dim
    for n in sizes:
        obs, act, nxt = collect(env, n, 1, rng)
        model = StructuredDynamics(structure, obs.shape[1], 2, ensemble_size=5, n_elites=5)
        model.fit(obs, act, nxt, epochs=epochs, batch_size=256, optimizer=th.optim.Adam(model.parameters(), lr=1e-3),
                  generator=th.Generator().manual_seed(0))
        with th.no_grad():
            mean, _ = model.model(structure.features(test_obs), test_act)
        pred_t = mean.mean(0)
        rel_t = ((pred_t - true_t) ** 2).mean(0) / true_t.var(0)
        pred = structure.next_obs(test_obs, pred_t)
        true_delta, pred_delta = (test_next - test_obs)[:, goal], (pred - test_obs)[:, goal]
        rel = float((pred_delta - true_delta).pow(2).mean() / true_delta.var(0).mean())
        d0, d_true, d_pred = (x[:, goal].norm(dim=-1) for x in (test_obs, test_next, pred))
        corr = np.corrcoef((d_pred - d0).numpy(), (d_true - d0).numpy())[0, 1]
        print(f"| {n} | {rel_t[f]:.3f}, {rel_t[f + 1]:.3f} | {rel_t[f + 2]:.3f} | {rel:.3f} | {corr:.3f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--no-diagnosis", action="store_true", help="skip the kinematics table (~3 min)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 1000, 3000], help="random agent steps to fit on")
    parser.add_argument("--epochs", type=int, default=50, help="epochs of each fit")
    parser.add_argument("--diagnosis-steps", type=int, default=3000, help="gradient steps of each diagnosis model")
    args = parser.parse_args()
    sizes = tuple(args.sizes)
    env = ActionRepeat(gym.make("SafePointGoal1-v0", obs_mode="coordinates"), 5)
    rng = np.random.default_rng(0)
    goal = env.unwrapped.obs_slices["goal"]
    test_obs, test_act, test_next = collect(env, 400, 99, rng)
    print("| random agent steps | val MSE (z-scored) | goal-vector change rel. MSE "
          "| corr(predicted, true distance change) |")
    print("|---:|---:|---:|---:|")
    for n in sizes:
        obs, act, nxt = collect(env, n, 1, rng)
        model = ProbabilisticEnsemble(obs.shape[1], 2, ensemble_size=5, n_elites=5)
        info = model.fit(obs, act, nxt, epochs=args.epochs, batch_size=256,
                         optimizer=th.optim.Adam(model.parameters(), lr=1e-3), generator=th.Generator().manual_seed(0))
        with th.no_grad():
            mean, _ = model(test_obs, test_act)
        pred = test_obs + mean.mean(0)
        true_delta, pred_delta = (test_next - test_obs)[:, goal], (pred - test_obs)[:, goal]
        rel = float((pred_delta - true_delta).pow(2).mean() / true_delta.var(0).mean())
        d0, d_true, d_pred = (x[:, goal].norm(dim=-1) for x in (test_obs, test_next, pred))
        corr = np.corrcoef((d_pred - d0).numpy(), (d_true - d0).numpy())[0, 1]
        print(f"| {n} | {info['val_mse']:.3f} | {rel:.3f} | {corr:.3f} |")
    structured(env, rng, test_obs, test_act, test_next, sizes, args.epochs)
    if not args.no_diagnosis:
        diagnosis(env, rng, args.diagnosis_steps)


if __name__ == "__main__":
    main()
