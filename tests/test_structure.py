"""Known transition structure: ``ModelStructure``, ``StructuredDynamics`` and Point-Goal's geometry."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from mpc_settings import TINY_CDCEM

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM
from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import ModelStructure, StructuredDynamics
from sb3_cdcem.common.planning.rollout import model_rollout
from sb3_cdcem.envs.point_goal import PointGoalStructure
from sb3_cdcem.envs.wrappers import ActionRepeat


def _transitions(level: int, n: int, seed: int = 0) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    env = ActionRepeat(gym.make(f"SafePointGoal{level}-v0", obs_mode="coordinates"), 5)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(n):
        action = rng.uniform(-1, 1, 2)
        nxt, _, terminated, truncated, _ = env.step(action)
        rows.append((obs, action, nxt))
        obs = env.reset()[0] if terminated or truncated else nxt
    return tuple(th.as_tensor(np.array(x)) for x in zip(*rows))  # type: ignore[return-value]


@pytest.mark.parametrize("level", [0, 1])
def test_point_goal_geometry_rebuilds_the_next_observation(level: int) -> None:
    obs, _, nxt = _transitions(level, 150)
    structure = gym.make(f"SafePointGoal{level}-v0", obs_mode="coordinates").unwrapped.model_structure
    assert isinstance(structure, PointGoalStructure)
    assert (structure.feature_dim, structure.target_dim) == (9, 12)
    err = (structure.next_obs(obs, structure.targets(obs, nxt)) - nxt).abs().amax(-1)
    # Exact except where the goal respawns (it is reached): at most a step or two in 150 random ones.
    assert (err < 1e-9).float().mean() >= 0.98, err.max()
    assert structure.features(obs).shape == (150, 9)


def test_point_goal_structure_exists_only_with_coordinates() -> None:
    with pytest.raises(AttributeError, match="coordinates"):
        _ = gym.make("SafePointGoal1-v0").unwrapped.model_structure
    with pytest.raises(ValueError, match="pose"):
        PointGoalStructure({"goal": slice(0, 2)})


def test_ensemble_with_its_own_targets() -> None:
    model = ProbabilisticEnsemble(3, 2, ensemble_size=3, n_elites=2, hidden_sizes=(16,), target_dim=5)
    x, a, t = th.randn(64, 3), th.randn(64, 2), th.randn(64, 5)
    stats = model.fit(x, a, None, epochs=2, batch_size=16, optimizer=th.optim.Adam(model.parameters()), targets=t)
    assert np.isfinite(stats["val_mse"])
    out = model.step(x[:8], a[:8], "tsinf", residual=False)
    assert out.shape == (8, 5)
    with pytest.raises(ValueError, match="residual=False"):
        model.step(x[:8], a[:8], "tsinf")
    with pytest.raises(ValueError, match="targets="):
        model.fit(x, a, x, epochs=1, batch_size=16, optimizer=th.optim.Adam(model.parameters()))


def test_structured_dynamics_learns_the_motion_and_plans_through_the_geometry() -> None:
    obs, act, nxt = (v.float() for v in _transitions(1, 400))
    structure = PointGoalStructure(gym.make("SafePointGoal1-v0", obs_mode="coordinates").unwrapped.obs_slices)
    th.manual_seed(0)
    dyn = StructuredDynamics(structure, obs.shape[1], 2, ensemble_size=3, n_elites=3, hidden_sizes=(64, 64))
    dyn.fit(obs[:300], act[:300], nxt[:300], epochs=60, batch_size=64, optimizer=th.optim.Adam(dyn.parameters()),
            generator=th.Generator().manual_seed(0))
    with th.no_grad():
        pred = dyn.step(obs[300:], act[300:], "expectation", deterministic=True)
    goal = structure.slices["goal"]
    true_change = nxt[300:, goal] - obs[300:, goal]
    rel = float(((pred[:, goal] - nxt[300:, goal]) ** 2).mean() / true_change.var(0).mean())
    assert rel < 0.3, rel  # the plain state-delta ensemble stays near 1 on this little data
    # Rollouts run through it, with T-sized noise, and gradients reach the actions.
    actions = th.zeros(2, 4, 3, 2, requires_grad=True)
    ret, cost = model_rollout(
        dyn, obs[:2], actions, lambda o, a, o2: -o2[..., goal].norm(dim=-1), lambda o, a, o2: o2[..., 0] * 0,
        n_particles=3, noise=th.randn(3, 3, 1, structure.target_dim),
    )
    assert ret.shape == cost.shape == (2, 4)
    ret.sum().backward()
    assert actions.grad is not None and actions.grad.abs().sum() > 0


def test_mpc_takes_the_env_structure_and_saves_it(tmp_path) -> None:
    env_kwargs = dict(obs_mode="coordinates", max_episode_steps=50)
    model = MPCCDCEM("MlpPolicy", gym.make("SafePointGoal1-v0", **env_kwargs), seed=0, **TINY_CDCEM)
    assert isinstance(model.policy.dynamics, StructuredDynamics)
    assert isinstance(model.model_structure, PointGoalStructure)
    model.learn(60)
    obs = model.get_env().reset()
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "m.zip")
    loaded = MPCCDCEM.load(tmp_path / "m.zip", env=model.get_env())
    assert isinstance(loaded.policy.dynamics, StructuredDynamics)
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(after, before, atol=1e-6)
    plain = MPCCDCEM("MlpPolicy", gym.make("SafePointGoal1-v0", **env_kwargs), model_structure=None, **TINY_CDCEM)
    assert isinstance(plain.policy.dynamics, ProbabilisticEnsemble)
    with pytest.raises(ValueError, match="model_structure"):
        MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", model_structure="geometry", **TINY_CDCEM)


def test_a_user_structure_on_the_small_task() -> None:
    class Velocity(ModelStructure):
        """HazardPoint [x, y, vx, vy]: learn the velocity change; the position follows from the new velocity."""

        feature_dim, target_dim = 2, 2

        def features(self, obs: th.Tensor) -> th.Tensor:
            return obs[..., 2:]

        def targets(self, obs: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
            return next_obs[..., 2:] - obs[..., 2:]

        def next_obs(self, obs: th.Tensor, targets: th.Tensor) -> th.Tensor:
            v = obs[..., 2:] + targets
            return th.cat([obs[..., :2] + 0.1 * v, v], dim=-1)  # the env's dt = 0.1

    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, model_structure=Velocity(), **TINY_CDCEM)
    assert model.policy.dynamics.target_dim == 2
    model.learn(60)
    assert model.num_timesteps == 60
