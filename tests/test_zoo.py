"""rl-zoo3 integration: configs, the train / enjoy commands, cost-aware evaluation and constrained tuning."""

from __future__ import annotations

import glob
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest
import rl_zoo3  # noqa: F401  (a hard import: the dev extra installs it, so these tests never skip)
import yaml

import sb3_cdcem
from sb3_cdcem.common.env_util import make_cost_vec_env
from sb3_cdcem.common.evaluation import INFEASIBLE_OFFSET, constrained_score
from sb3_cdcem.common.mpc.base import BaseMPC
from sb3_cdcem.envs import SAFE_ENV_IDS, SAFETY_GYMNASIUM_IDS
from sb3_cdcem.zoo import CONVERTERS, SAMPLERS, ZOO_ALGOS, algorithm_class, default_config_path

REPO = Path(__file__).resolve().parents[1]
# The subprocesses (run in temporary folders) import this checkout's package, whatever the installed one is.
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
       "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
HAZARD = "SafeHazardPoint-v0"
# Keys rl-zoo3 consumes itself (not passed to the constructor).
ZOO_KEYS = {"n_timesteps", "n_envs", "normalize", "env_kwargs", "env_wrapper", "policy", "frame_stack",
            "callback", "monitor_kwargs", "vec_env_wrapper"}
TINY = {
    "mpc_cdcem": ["n_samples:32", "n_elites:4", "n_iterations:2", "horizon:5", "learning_starts:50",
                  "update_interval:100", "dynamics_epochs:2", "cost_epochs:2", "reward_epochs:2", "ensemble_size:2",
                  "n_model_elites:1", "decoder_gradient_steps:1", "decoder_n_samples:16", "decoder_n_elites:4"],
    "mpc_cem": ["n_samples:32", "n_elites:4", "n_iterations:2", "horizon:5", "learning_starts:50",
                "update_interval:100", "dynamics_epochs:2", "cost_epochs:2", "reward_epochs:2", "ensemble_size:2",
                "n_model_elites:1"],
    "cpo": ["n_envs:2", "n_steps:64", "batch_size:64", "n_critic_epochs:1"],
    "ppo_lagrangian": ["n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1"],
}


def run_cmd(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def scalar_tags(run_dir: str) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir)
    acc.Reload()
    return set(acc.Tags()["scalars"])


# ---------------------------------------------------------------------- objective
def test_constrained_score_ranks_feasible_above_infeasible() -> None:
    limit = 2.0
    feasible = [constrained_score(r, c, limit) for r, c in [(-500.0, 2.0), (0.0, 0.0), (10.0, 1.9)]]
    infeasible = [constrained_score(r, c, limit) for r, c in [(1e6, 2.01), (50.0, 3.0), (100.0, 10.0)]]
    assert feasible == [-500.0, 0.0, 10.0]
    assert min(feasible) > max(infeasible)
    # infeasible: less excess is better, whatever the return
    assert infeasible[0] > infeasible[1] > infeasible[2]
    assert infeasible[1] == pytest.approx(-INFEASIBLE_OFFSET - 1.0)
    assert constrained_score(float("nan"), 0.0, limit) < min(infeasible)
    with pytest.raises(ValueError, match="cost_limit"):
        constrained_score(0.0, 0.0, -1.0)


# ---------------------------------------------------------------------- configs
@pytest.mark.parametrize("algo", sorted(ZOO_ALGOS))
def test_config_has_every_env_with_constructor_keys(algo: str) -> None:
    path = default_config_path(algo)
    assert Path(path).resolve() == (REPO / "rl_zoo_configs" / f"{algo}.yml").resolve()
    config = yaml.safe_load(Path(path).read_text())
    assert set(SAFE_ENV_IDS) <= set(config)
    cls = algorithm_class(algo)
    params = set(inspect.signature(cls.__init__).parameters)
    if algo.startswith("mpc"):
        params |= set(inspect.signature(BaseMPC.__init__).parameters)
    for env_id in SAFE_ENV_IDS:
        entry = config[env_id]
        unknown = set(entry) - ZOO_KEYS - params
        assert not unknown, f"{algo}/{env_id}: {unknown} are not arguments of {cls.__name__}"
        assert entry["n_timesteps"] > 0
        if algo.startswith("mpc"):
            assert "normalize" not in entry  # MPC agents refuse VecNormalize
            if env_id.startswith("SafePointGoal"):
                assert entry["env_kwargs"] == {"obs_mode": "coordinates"}
        else:
            assert entry["cost_limit"] >= 0
    if algo == "mpc_cdcem":
        building = config["SafeBuildingComfort-v0"]
        assert (building["horizon"], building["latent_horizon"], building["dynamics_epochs"],
                building["dynamics_batch_size"]) == (24, 4, 20, 256)
        assert config["SafePointGoal1-v0"]["dynamics_batch_size"] == 512
    if algo == "cpo":
        entry = config["SafePointGoal1-v0"]
        assert (entry["cost_limit"], entry["cg_iters"], entry["cg_damping"], entry["target_kl"]) == (
            25.0, 15, 0.1, 0.01)


@pytest.mark.parametrize("algo", sorted(ZOO_ALGOS))
def test_configs_are_consistent(algo: str) -> None:
    text = Path(default_config_path(algo)).read_text()
    config = {key: value for key, value in yaml.safe_load(text).items() if not key.startswith(".")}
    for env_id, entry in config.items():
        if "batch_size" in entry and "n_steps" in entry:  # on-policy: whole mini-batches of each rollout
            rollout = entry["n_steps"] * entry.get("n_envs", 1)
            assert rollout % entry["batch_size"] == 0, f"{algo}/{env_id}: batch_size does not divide {rollout}"
        if algo.startswith("mpc"):
            assert "alpha" not in entry, f"{algo}/{env_id} sets alpha: the class default applies"
    for path in re.findall(r"[\w./-]+\.md", text):  # comments cite this repository's docs
        assert path.startswith("docs/") and (REPO / path).is_file(), f"{algo}.yml cites {path}"
    assert "/work/" not in text and "REFERENCE" not in text
    for theirs, ours in SAFETY_GYMNASIUM_IDS.items():  # Safety-Gymnasium's names train with the same settings
        assert config[theirs] == config[ours]


# ---------------------------------------------------------------------- samplers
@pytest.mark.parametrize("algo", sorted(ZOO_ALGOS))
def test_samplers_give_constructor_arguments(algo: str) -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0), direction="maximize")
    cls = algorithm_class(algo)
    env = make_cost_vec_env(HAZARD, n_envs=1, seed=0)
    for _ in range(3):
        trial = study.ask()
        kwargs = SAMPLERS[algo](trial, 2, 1, {})
        assert "cost_limit" not in kwargs  # the problem, not a knob
        assert CONVERTERS[algo](dict(trial.params)) == kwargs  # --trial-id rebuilds the same arguments
        model = cls("MlpPolicy", env, **kwargs)
        for key, value in kwargs.items():
            if key in ("alpha", "momentum", "target_kl", "gamma"):
                assert getattr(model, key, getattr(getattr(model, "planner_config", None), key, value)) == value
        study.tell(trial, 0.0)
    env.close()


def test_cost_vec_env_monitor_has_episode_cost(tmp_path: Path) -> None:
    env = make_cost_vec_env(HAZARD, n_envs=2, seed=3, monitor_dir=str(tmp_path))
    env.reset()
    costs = np.zeros(2)
    ended: list[float] = []
    for _ in range(100):
        _, _, dones, infos = env.step(np.array([[0.6, 0.0], [0.6, 0.1]], dtype=np.float32))
        costs += [info["cost"] for info in infos]
        for i, done in enumerate(dones):
            if done:
                assert infos[i]["episode_cost"] == pytest.approx(costs[i])
                ended.append(costs[i])
                costs[i] = 0.0
    env.close()
    assert len(ended) == 2 and max(ended) > 0  # driving straight through the hazard costs
    rows = (tmp_path / "0.monitor.csv").read_text().splitlines()
    assert rows[1].split(",")[-1] == "episode_cost"
    assert float(rows[2].split(",")[-1]) == pytest.approx(ended[0])


def test_missing_zoo_exits_with_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    from sb3_cdcem import train

    monkeypatch.setitem(sys.modules, "rl_zoo3", None)
    with pytest.raises(SystemExit, match=r"pip install 'sb3-cdcem\[zoo\]'"):
        train.main(["--algo", "mpc_cdcem", "--env", HAZARD])


# ---------------------------------------------------------------------- the commands
@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Train every algorithm a few hundred steps with its package YAML through python -m sb3_cdcem.train."""
    root = tmp_path_factory.mktemp("zoo")
    procs = {}
    for algo in sorted(ZOO_ALGOS):
        n = "300" if algo.startswith("mpc") else "256"
        args = ["-m", "sb3_cdcem.train", "--algo", algo, "--env", HAZARD, "-n", n, "--seed", "1", "-f", "logs",
                "-tb", f"tb/{algo}", "--eval-freq", "150" if algo.startswith("mpc") else "128", "--eval-episodes", "1",
                "--log-interval", "1", "--save-freq", "200", "-params", *TINY[algo]]
        if algo == "ppo_lagrangian":
            args += ["--vec-env", "subproc"]
        if algo == "mpc_cdcem":
            args += ["--save-replay-buffer"]
        procs[algo] = subprocess.Popen([sys.executable, *args], cwd=root, env=ENV, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, text=True)
    for algo, proc in procs.items():
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, f"{algo} failed:\n{out[-4000:]}"
    return {"root": root}


@pytest.mark.parametrize("algo", sorted(ZOO_ALGOS))
def test_train_command_saves_loadable_model_with_cost_logs(trained: dict[str, Path], algo: str) -> None:
    root = trained["root"]
    run = root / "logs" / algo / f"{HAZARD}_1"
    model_path = run / f"{HAZARD}.zip"
    assert model_path.is_file() and (run / "best_model.zip").is_file()
    assert glob.glob(str(run / "rl_model_*_steps.zip"))  # --save-freq
    config = dict(yaml.load((run / HAZARD / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
    if algo.startswith("mpc"):
        assert config["n_samples"] == 32  # -params override on top of the package YAML
    else:
        assert config["cost_limit"] == 2.0  # the package YAML's HazardPoint entry
    cls = getattr(sb3_cdcem, ZOO_ALGOS[algo])
    env = make_cost_vec_env(HAZARD, n_envs=1, seed=0)
    model = cls.load(str(model_path), env=env)
    assert type(model) is cls
    if algo.startswith("mpc"):
        assert type(cls.load(str(model_path))) is cls  # also without an env
    obs = np.zeros((1, 4), dtype=np.float32)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, 2) and np.all(np.abs(action) <= 1.0)
    env.close()
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["costs"].shape == evaluations["results"].shape
    (tb_run,) = glob.glob(str(root / "tb" / algo / HAZARD / "*"))
    assert {"rollout/ep_cost_mean", "eval/mean_cost", "eval/mean_reward", "eval/constrained_score"} <= scalar_tags(
        tb_run)
    monitor = (run / "0.monitor.csv").read_text().splitlines()
    assert monitor[1].split(",")[-1] == "episode_cost"
    if algo == "mpc_cdcem":
        assert (run / "replay_buffer.pkl").is_file()


def test_enjoy_reports_return_and_cost(trained: dict[str, Path], capsys: pytest.CaptureFixture) -> None:
    from sb3_cdcem import enjoy

    root = trained["root"]
    result = enjoy.main(["--algo", "mpc_cdcem", "--env", HAZARD, "-f", str(root / "logs"), "-n", "1",
                         "--cost-limit", "5"])
    assert result["mean_length"] == 100.0
    assert np.isfinite(result["mean_reward"]) and result["mean_cost"] >= 0
    assert "mean episodic cost" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        enjoy.main(["--algo", "cpo", "--env", HAZARD, "-f", str(root / "nowhere")])
    assert exit_info.value.code == 1 and "No trained model" in capsys.readouterr().err


def test_optimize_two_workers_share_one_sqlite_study(tmp_path: Path) -> None:
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    args = ["-m", "sb3_cdcem.train", "--algo", "ppo_lagrangian", "--env", HAZARD, "-n", "128", "-f", "logs",
            "-optimize", "--n-trials", "2", "--n-evaluations", "1", "--eval-episodes", "1", "--storage", storage,
            "--study-name", "zoo-test", "--sampler", "random", "--pruner", "none", "--no-optim-plots",
            "--cost-limit", "3", "-params", "n_envs:1"]
    procs = [subprocess.Popen([sys.executable, *args, "--seed", str(seed)], cwd=tmp_path, env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for seed in (1, 2)]
    for proc in procs:
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out[-4000:]
    study = optuna.load_study(study_name="zoo-test", storage=storage)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 4
    assert len({t.user_attrs["worker"] for t in complete}) == 2
    assert study.user_attrs["objective_cost_limit"] == 3.0
    for t in complete:
        assert t.user_attrs["cost_limit"] == 3.0
        assert t.value == pytest.approx(constrained_score(t.user_attrs["mean_reward"], t.user_attrs["mean_cost"], 3.0))
        assert t.user_attrs["feasible"] == (t.user_attrs["mean_cost"] <= 3.0)
