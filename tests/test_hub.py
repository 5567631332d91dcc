"""Sharing: push_to_hub's repository folder (dry run, no network), load_from_hub from a local copy, record_video."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
HAZARD = "SafeHazardPoint-v0"
MPC_TINY = ["n_samples:32", "n_elites:4", "n_iterations:2", "horizon:5", "learning_starts:50", "update_interval:100",
            "dynamics_epochs:2", "cost_epochs:2", "reward_epochs:2", "ensemble_size:2", "n_model_elites:1",
            "decoder_gradient_steps:1", "decoder_n_samples:16", "decoder_n_elites:4"]
TRAIN = {
    "ppo_lagrangian": ["-n", "128", "-params", "n_envs:1", "n_steps:64", "batch_size:32"],
    "mpc_cdcem": ["-n", "150", "-params", *MPC_TINY],
}


def _run(args: list[str], cwd: Path) -> str:
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


@pytest.fixture(scope="module", params=["ppo_lagrangian", pytest.param("mpc_cdcem", marks=pytest.mark.slow)])
def shared(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict:
    algo = request.param
    root = tmp_path_factory.mktemp(f"hub_{algo}")
    _run(["-m", "sb3_cdcem.train", "--algo", algo, "--env", HAZARD, "--seed", "1", "-f", "logs", "--eval-freq", "-1",
          *TRAIN[algo]], root)
    out = _run(["-m", "sb3_cdcem.push_to_hub", "--algo", algo, "--env", HAZARD, "-f", "logs", "-orga", "tester",
                "-n", "2", "--video-length", "20", "--cost-limit", "5", "--dry-run", "repo"], root)
    return {"algo": algo, "root": root, "repo": root / "repo", "out": out}


def test_dry_run_writes_a_complete_repository(shared: dict) -> None:
    algo, repo = shared["algo"], shared["repo"]
    files = set(os.listdir(repo))
    assert {f"{algo}-{HAZARD}.zip", "config.yml", "args.yml", "env_kwargs.yml", "results.json", "replay.mp4",
            "README.md"} <= files, files
    assert (repo / "replay.mp4").stat().st_size > 1000
    results = json.loads((repo / "results.json").read_text())
    assert results["n_episodes"] == 2 and results["cost_limit"] == 5.0
    assert np.isfinite(results["mean_reward"]) and results["mean_cost"] >= 0
    card = (repo / "README.md").read_text()
    meta = yaml.safe_load(card.split("---")[1])
    metrics = {m["type"]: m["value"] for m in meta["model-index"][0]["results"][0]["metrics"]}
    assert metrics["mean_reward"].startswith(f"{results['mean_reward']:.2f}")
    assert metrics["mean_cost"].startswith(f"{results['mean_cost']:.2f}")
    assert HAZARD in meta["tags"] and "safe-reinforcement-learning" in meta["tags"]
    assert "cost limit 5" in card and "sb3_cdcem.load_from_hub" in card
    assert "Dry run: the repository tester/" in shared["out"]


def test_load_from_local_copy_then_enjoy(shared: dict) -> None:
    algo, root = shared["algo"], shared["root"]
    out = _run(["-m", "sb3_cdcem.load_from_hub", "--algo", algo, "--env", HAZARD, "-f", "downloaded",
                "--local-repo", "repo"], root)
    run_dir = root / "downloaded" / algo / f"{HAZARD}_1"
    assert (run_dir / f"{HAZARD}.zip").is_file() and (run_dir / HAZARD / "config.yml").is_file(), out
    # The downloaded model predicts what the trained one predicts.
    import sb3_cdcem
    from sb3_cdcem.zoo import ZOO_ALGOS

    cls = getattr(sb3_cdcem, ZOO_ALGOS[algo])
    trained = cls.load(root / "logs" / algo / f"{HAZARD}_1" / f"{HAZARD}.zip", env=None)
    loaded = cls.load(run_dir / f"{HAZARD}.zip", env=None)
    obs = np.zeros((1, 4), dtype=np.float32)
    if algo.startswith("mpc"):  # planning needs the env's functions: compare the learned models instead
        for a, b in zip(trained.policy.parameters(), loaded.policy.parameters()):
            assert np.array_equal(a.detach().numpy(), b.detach().numpy())
    else:
        np.testing.assert_array_equal(trained.predict(obs, deterministic=True)[0],
                                      loaded.predict(obs, deterministic=True)[0])
    out = _run(["-m", "sb3_cdcem.enjoy", "--algo", algo, "--env", HAZARD, "-f", "downloaded", "-n", "1"], root)
    assert "mean episodic cost" in out
    with pytest.raises(subprocess.CalledProcessError):
        subprocess.run([sys.executable, "-m", "sb3_cdcem.load_from_hub", "--algo", algo, "--env", HAZARD, "-f",
                        "downloaded", "--local-repo", "repo", "--exp-id", "1"], cwd=root, env=ENV, check=True,
                       capture_output=True)


def test_load_from_hub_names_what_is_missing(tmp_path: Path) -> None:
    from sb3_cdcem.load_from_hub import install_run

    (tmp_path / "repo").mkdir()
    (tmp_path / "repo" / "config.yml").write_text("{}")
    with pytest.raises(FileNotFoundError, match=r"lacks \['mpc_cdcem-SafeHazardPoint-v0.zip'\]"):
        install_run(str(tmp_path / "repo"), "mpc_cdcem", HAZARD, str(tmp_path / "logs"))


def test_record_video_needs_rgb_array(tmp_path: Path) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_cdcem.envs.hazard_point import HazardPointEnv
    from sb3_cdcem.record_video import record_video

    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        record_video(object(), DummyVecEnv([HazardPointEnv]), str(tmp_path), 5)  # type: ignore[arg-type]


def test_enjoy_records_a_video_and_defaults_to_episodes_that_finish(shared: dict) -> None:
    algo, root = shared["algo"], shared["root"]
    out = _run(["-m", "sb3_cdcem.enjoy", "--algo", algo, "--env", HAZARD, "-f", "logs", "--video-folder", "videos",
                "--video-length", "15"], root)
    videos = list((root / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000, out
    default_episodes = 1 if algo.startswith("mpc") else 5
    assert f"{default_episodes} episodes: mean return" in out


def test_enjoy_user_errors_are_one_line(shared: dict) -> None:
    root = shared["root"]
    for extra, message in [(["--render"], "render_mode 'human'"), (["--gym-packages", "no_such_module_xyz"],
                                                                     "cannot import 'no_such_module_xyz'")]:
        proc = subprocess.run([sys.executable, "-m", "sb3_cdcem.enjoy", "--algo", shared["algo"], "--env", HAZARD,
                               "-f", "logs", *extra], cwd=root, env=ENV, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2, proc.stderr
        assert message in proc.stderr and "Traceback" not in proc.stderr
