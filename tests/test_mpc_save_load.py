"""Save/load of the MPC algorithms: a loaded model predicts what the saved one did."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from mpc_settings import TINY, TINY_CDCEM

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM, MPCCEM


@pytest.mark.parametrize("algo, kwargs", [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)], ids=["mpc_cdcem", "mpc_cem"])
@pytest.mark.parametrize("use_env_functions", [True, False])
def test_save_load_identical_predictions(algo, kwargs, use_env_functions: bool, tmp_path) -> None:
    model = algo("MlpPolicy", "SafeHazardPoint-v0", seed=1, use_env_functions=use_env_functions, **kwargs)
    model.learn(90)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(5, 4)).astype(np.float32)
    before, _ = model.predict(obs, deterministic=True)
    path = tmp_path / "model.zip"
    model.save(path)
    loaded = algo.load(path, env=model.get_env())
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(after, before, atol=1e-6)
    for (name, p1), (_, p2) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items()):
        assert th.equal(p1, p2), name
    if model.policy.decoder_optimizer is not None:
        s1 = model.policy.decoder_optimizer.state_dict()["state"]
        s2 = loaded.policy.decoder_optimizer.state_dict()["state"]
        assert th.equal(s1[0]["exp_avg"], s2[0]["exp_avg"])
    # Training continues after load.
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == model.num_timesteps + 50


ALGOS = [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)]


@pytest.mark.parametrize("algo, kwargs", ALGOS, ids=["mpc_cdcem", "mpc_cem"])
def test_load_without_env_plans_with_learned_models(algo, kwargs, tmp_path) -> None:
    model = algo("MlpPolicy", "SafeHazardPoint-v0", seed=1, use_env_functions=False, **kwargs)
    model.learn(60)
    model.save(tmp_path / "m.zip")
    loaded = algo.load(tmp_path / "m.zip")
    assert loaded.get_env() is None
    obs = np.zeros((1, 4), dtype=np.float32)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0],
                               atol=1e-6)


@pytest.mark.parametrize("algo, kwargs", ALGOS, ids=["mpc_cdcem", "mpc_cem"])
def test_load_without_env_plans_with_saved_user_functions(algo, kwargs, tmp_path) -> None:
    # The user's reward_fn / cost_fn are settings of the model: they are saved with it (cloudpickle).
    model = algo("MlpPolicy", "SafeHazardPoint-v0", seed=1, use_env_functions=False,
                 reward_fn=lambda o, a, o2: -o2[..., :2].norm(dim=-1),
                 cost_fn=lambda o, a, o2: (o2[..., :2].norm(dim=-1) < 0.45).float(), **kwargs)
    assert model.policy.reward_model is None and model.policy.cost_model is None
    model.save(tmp_path / "m.zip")
    loaded = algo.load(tmp_path / "m.zip")
    obs = np.array([[-1.0, 0.0, 0.0, 0.0]], dtype=np.float32)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0],
                               atol=1e-6)


@pytest.mark.parametrize("algo, kwargs", ALGOS, ids=["mpc_cdcem", "mpc_cem"])
def test_load_without_env_needs_env_functions(algo, kwargs, tmp_path) -> None:
    model = algo("MlpPolicy", "SafeHazardPoint-v0", seed=1, **kwargs)
    model.save(tmp_path / "m.zip")
    loaded = algo.load(tmp_path / "m.zip")
    with pytest.raises(ValueError, match="env="):
        loaded.predict(np.zeros((1, 4), dtype=np.float32))
    loaded.set_env(model.get_env())
    loaded.predict(np.zeros((1, 4), dtype=np.float32))


def test_replay_buffer_round_trip(tmp_path) -> None:
    model = MPCCEM("MlpPolicy", "SafeHazardPoint-v0", seed=1, **TINY)
    model.learn(70)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = MPCCEM("MlpPolicy", "SafeHazardPoint-v0", seed=2, **TINY)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    n = model.replay_buffer.size()
    assert other.replay_buffer.size() == n
    np.testing.assert_array_equal(other.replay_buffer.costs[:n], model.replay_buffer.costs[:n])
    np.testing.assert_array_equal(other.replay_buffer.observations[:n], model.replay_buffer.observations[:n])
