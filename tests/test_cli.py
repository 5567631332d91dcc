"""The commands' user errors (one line on stderr, exit status 2 or 1) and their budget warnings."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_cdcem import MPCCDCEM, PPOLagrangian, enjoy, train
from sb3_cdcem.common.env_util import make_cost_vec_env

HAZARD = "SafeHazardPoint-v0"
REPO = Path(__file__).resolve().parents[1]
# The subprocesses import this checkout's package, whatever the installed one is.
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
       "PYTHONPATH": os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}


def one_error_line(capsys: pytest.CaptureFixture, prog: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"python -m sb3_cdcem.{prog}: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("argv, status, message", [
    (["--algo", "nope", "--env", HAZARD], 2, r"unknown --algo 'nope'.*mpc_cdcem"),
    (["--algo", "cpo", "--env", "Nope-v0"], 2, r"unknown --env 'Nope-v0'.*docs/envs.md"),
    (["--algo", "cpo", "--env", "SafeHazardPoint-v9"], 2, r"Did you mean SafeHazardPoint-v0"),
    (["--algo", "cpo", "--env", HAZARD, "--cost-limit", "-1"], 2, r"--cost-limit must be >= 0"),
    (["--algo", "cpo", "--env", HAZARD, "--cost-limit", "lots"], 2, r"--cost-limit: invalid float value"),
    (["--algo", "cpo", "--env", HAZARD, "--gym-packages", "no_such_module_xyz"], 2, r"no_such_module_xyz"),
    (["--algo", "cpo", "--env", HAZARD, "-conf", "missing.yml"], 1, r"--conf-file not found: missing.yml"),
    (["--algo", "cpo", "--env", HAZARD, "-i", "missing.zip"], 1, r"trained-agent.*missing.zip"),
])
def test_train_usage_errors_are_one_line(argv: list[str], status: int, message: str,
                                         capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        train.main(argv)
    assert exit_info.value.code == status
    assert re.search(message, one_error_line(capsys, "train"))


def test_train_settings_error_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["train"])
    with pytest.raises(SystemExit) as exit_info:
        train.main(["--algo", "ppo_lagrangian", "--env", HAZARD, "-n", "64", "-f", str(tmp_path / "logs"),
                    "-params", "cost_limit:-3.0"])
    assert exit_info.value.code == 1
    assert "cost_limit" in one_error_line(capsys, "train")
    monkeypatch.setenv(train.TRACEBACK_ENV_VAR, "1")  # the traceback on request
    with pytest.raises(ValueError, match="cost_limit"):
        train.main(["--algo", "ppo_lagrangian", "--env", HAZARD, "-n", "64", "-f", str(tmp_path / "logs"),
                    "-params", "cost_limit:-3.0"])


@pytest.mark.parametrize("argv, status, message", [
    (["--algo", "nope", "--env", HAZARD], 2, r"unknown --algo 'nope'"),
    (["--algo", "cpo", "--env", "Nope-v0"], 2, r"unknown --env 'Nope-v0'"),
    (["--algo", "cpo", "--env", HAZARD, "-n", "0"], 2, r"-n/--n-episodes must be >= 1"),
    (["--algo", "cpo"], 2, r"required: --env"),
    (["--algo", "cpo", "--env", HAZARD, "-f", "nowhere"], 1, r"No trained model found.*python -m sb3_cdcem.train"),
])
def test_enjoy_errors_are_one_line(argv: list[str], status: int, message: str, tmp_path: Path,
                                   monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        enjoy.main(argv)
    assert exit_info.value.code == status
    assert re.search(message, one_error_line(capsys, "enjoy"))


def test_python_m_train_prints_no_traceback(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "sb3_cdcem.train", "--algo", "nope", "--env", HAZARD], cwd=tmp_path,
                          env=ENV, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "usage:" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [line for line in proc.stderr.strip().splitlines()
                                                if line.startswith("python -m sb3_cdcem.train: error: ")]


def test_budget_warnings_name_learning_starts_and_the_rollout() -> None:
    env = make_cost_vec_env(HAZARD, n_envs=1, seed=0)
    mpc = MPCCDCEM("MlpPolicy", env, learning_starts=100, ensemble_size=2, n_model_elites=1)
    (message,) = train.budget_warnings(mpc, 100)
    assert "n_timesteps=100" in message and "learning_starts=100" in message and "never plan" in message
    assert train.budget_warnings(mpc, 101) == []
    env.close()
    env = make_cost_vec_env(HAZARD, n_envs=2, seed=0)
    ppo = PPOLagrangian("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1)
    (message,) = train.budget_warnings(ppo, 100)
    assert "n_steps * n_envs = 64 * 2 = 128" in message and "128 steps will actually run" in message
    ppo.learn(100)
    assert ppo.num_timesteps == 128  # what the warning said
    assert train.budget_warnings(ppo, 128) == []
    env.close()


def test_train_warns_when_the_budget_never_plans(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "sb3_cdcem.train", "--algo", "mpc_cdcem", "--env", HAZARD, "-n", "150", "-f", "logs",
         "-params", "ensemble_size:2", "n_model_elites:1", "dynamics_epochs:1"],
        cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    warnings = [line for line in proc.stderr.splitlines() if "warning:" in line]
    assert len(warnings) == 1, proc.stderr[-3000:]
    assert warnings[0].startswith("python -m sb3_cdcem.train: warning: the budget n_timesteps=150")
    assert "learning_starts=200" in warnings[0]  # the package YAML's SafeHazardPoint-v0 entry
