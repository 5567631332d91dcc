"""The parts of ``benchmarks/reproduce_building.py`` (fast): seed-data walk, options, resume, results schema."""

from __future__ import annotations

import inspect
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import gymnasium as gym
import numpy as np
import pytest
from benchmark_scripts import load_benchmark

import sb3_cdcem.envs  # noqa: F401
from sb3_cdcem import MPCCDCEM
from sb3_cdcem.envs.building.env import day_of_year


@pytest.fixture(scope="module")
def rb() -> Iterator[ModuleType]:
    module = load_benchmark("reproduce_building")
    yield module
    sys.modules.pop("reproduce_building", None)


def test_seed_periods_walk_may_to_september_once_in_order(rb: ModuleType) -> None:
    periods = rb.seed_periods(153)
    days = [day_of_year(m, d) + i for m, d, n in periods for i in range(n)]
    assert days == list(range(day_of_year(5, 1), day_of_year(9, 30) + 1))  # every day once, in order
    assert periods[0] == (5, 1, 7) and periods[-1] == (9, 25, 6) and len(periods) == 22
    assert all(n == 7 for _, _, n in periods[:-1])
    assert rb.seed_periods(2) == [(5, 1, 2)]
    assert rb.seed_periods(8) == [(5, 1, 7), (5, 8, 1)]
    for bad in (0, 154, True, 2.0):
        with pytest.raises(ValueError, match="seed_days must be an integer 1 to 153"):
            rb.seed_periods(bad)


@pytest.mark.parametrize(("argv", "message"), [
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--jobs", "0"], "--jobs must be >= 1"),
    (["--plan-weeks", "-1"], "--plan-weeks must be a number of weeks from 0 to 52"),
    (["--plan-weeks", "x"], "invalid float value: 'x'"),
    (["--seed-days", "154"], "--seed-days must be an integer 1 to 153"),
    (["--seed-policy", "nsu"], "invalid choice: 'nsu'"),
    (["--experiments", "comfort,heat"], "--experiments must be a comma list"),
    (["--alphas", "0,2"], "must be in [0, 1]"),
    (["--agents", "NSU,PPO"], "--agents must be a comma list"),
])
def test_bad_options_are_parser_errors(rb: ModuleType, capsys: pytest.CaptureFixture[str], argv: list[str],
                                       message: str) -> None:
    with pytest.raises(SystemExit) as exit_info:
        rb.main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def _tiny_settings(rb: ModuleType, **overrides: object) -> dict:
    import argparse

    return rb.settings(True, argparse.Namespace(**overrides))


@pytest.mark.parametrize("policy", ["nsu-noise", "random"])
def test_collect_seed_data_fills_the_buffer_from_1_may(rb: ModuleType, policy: str) -> None:
    s = _tiny_settings(rb, seed_days=1, seed_policy=policy)
    agent = rb.make_mpc("MPC-CEM", "comfort", s, seed=0)
    stats = rb.collect_seed_data(agent, "comfort", 1, policy, seed=0)
    buf = agent.replay_buffer
    n = buf.size()
    assert n == stats["steps"] == 144
    obs, next_obs, actions = buf.observations[:n, 0], buf.next_observations[:n, 0], buf.actions[:n, 0]
    np.testing.assert_array_equal(next_obs[:-1], obs[1:])  # one continuous episode
    assert np.all(np.abs(actions) <= 3.0) and actions.std() > 0.3
    held = np.all(actions[0::6] == actions[5::6], axis=1)  # the noise is held for an hour
    assert held.all() if policy == "nsu-noise" else not held.any()
    assert buf.costs[:n, 0].sum() == stats["cost"]
    assert buf.timeouts[n - 1, 0] and not buf.timeouts[: n - 1, 0].any()
    # the episode starts at 00:00 of 1 May in Chicago, after the env's NSU warm-up
    env = gym.make("SafeBuildingComfort-v0", episode_days=7)
    first, _ = env.reset(seed=0, options={"start": (5, 1)})
    np.testing.assert_allclose(obs[0], first)


def test_fit_models_fits_on_the_seed_data(rb: ModuleType) -> None:
    s = _tiny_settings(rb, seed_days=1)
    agent = rb.make_mpc("MPC-CDCEM", "comfort", s, seed=0)
    rb.collect_seed_data(agent, "comfort", 1, "nsu-noise", seed=0)
    before = [p.detach().clone() for p in agent.policy.dynamics.parameters()]
    assert rb.fit_models(agent) > 0 and agent._n_updates == 1
    after = list(agent.policy.dynamics.parameters())
    assert any(not np.allclose(b.numpy(), a.detach().numpy()) for b, a in zip(before, after))


def test_agents_take_the_class_defaults_or_pin_the_paper(rb: ModuleType) -> None:
    s = _tiny_settings(rb)
    _, cdcem = rb.mpc_kwargs("MPC-CDCEM", s)
    _, paper = rb.mpc_kwargs("MPC-CDCEM-paper", s)
    _, cem = rb.mpc_kwargs("MPC-CEM", s)
    assert not set(rb.FEASIBILITY_SETTINGS) & set(cdcem)
    assert paper["feasibility_opinion"] == "paper" and paper["cost_aggregation"] == "mean"
    assert paper["transition_noise"] is True and "transition_noise" not in cem  # MPCCEM's own default
    assert paper["cost_particles"] == "sampled" and "cost_particles" not in cem
    assert not set(rb.CDCEM_ONLY) & set(cem) and cdcem["latent_horizon"] == s["mpc"]["latent_horizon"]
    assert cdcem["learning_starts"] == 0 and cdcem["buffer_size"] == 2 * 144 + 144
    agent = rb.make_mpc("MPC-CDCEM", "comfort", s, seed=0)
    defaults = {k: v.default for k, v in inspect.signature(MPCCDCEM.__init__).parameters.items()}
    assert {k: getattr(agent, k) for k in rb.FEASIBILITY_SETTINGS} == {k: defaults[k] for k in rb.FEASIBILITY_SETTINGS}
    # an option added later is in the key only away from the value every earlier run had
    assert ("transition_noise" in rb.class_defaults()) == (defaults["transition_noise"] is not True)
    assert "transition_noise" not in rb.class_defaults("MPC-CEM") and "transition_noise" not in rb.class_defaults(
        "MPC-CDCEM-paper")
    assert isinstance(agent, MPCCDCEM)


def test_the_two_envs_share_spaces_dynamics_and_reward() -> None:
    """Why the comfort experiment's MPC-CEM (which ignores the cost) is also the chiller experiment's."""
    comfort = gym.make("SafeBuildingComfort-v0", weather="dulles", start=(6, 1), episode_days=1)
    chiller = gym.make("SafeBuildingChiller-v0", weather="dulles", start=(6, 1), episode_days=1)
    assert comfort.observation_space == chiller.observation_space and comfort.action_space == chiller.action_space
    o1, _ = comfort.reset(seed=0)
    o2, _ = chiller.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = rng.uniform(-3, 3, size=5).astype(np.float32)
        o1, r1, *_, i1 = comfort.step(a)
        o2, r2, *_, i2 = chiller.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and i1["cost_comfort"] == i2["cost_comfort"] and i1["cost_chiller"] == i2["cost_chiller"]


def test_agents_subset_runs_only_those_agents(rb: ModuleType, tmp_path: Path) -> None:
    s = _tiny_settings(rb)
    jobs, followers = rb.make_jobs(list(rb.EXPERIMENTS), 2, s, tmp_path, ["NSU", "MPC-CEM"])
    assert {j["agent"] for j in jobs} == {"NSU", "MPC-CEM"}
    assert [j["experiment"] for j in jobs if j["agent"] == "MPC-CEM"] == ["comfort", "comfort"]  # tested on both
    assert followers == {}  # the alpha sweep follows MPC-CDCEM only
    all_jobs, _ = rb.make_jobs(list(rb.EXPERIMENTS), 2, s, tmp_path)
    names = {rb.job_name(j): rb.job_key(j) for j in all_jobs}
    # the subset's jobs are the full run's jobs, with the same keys: their run files are reused by a full --resume
    assert all(names[rb.job_name(j)] == rb.job_key(j) for j in jobs)


def _fake_records(rb: ModuleType, out: Path, s: dict, seeds: int) -> dict[str, dict]:
    """Run records as the jobs write them, with made-up test metrics (and their files)."""
    jobs, followers = rb.make_jobs(list(rb.EXPERIMENTS), seeds, s, out)
    records = {}
    for job in jobs + [f for fs in followers.values() for f in fs]:
        tested = list(rb.EXPERIMENTS) if job["agent"] == "MPC-CEM" and job["kind"] == "train" else [job["experiment"]]
        tests, traces = {}, {}
        for e in tested:
            base = {"NSU": 1000.0, "MPC-CEM": 800.0, "MPC-CDCEM": 870.0}.get(job["agent"], 900.0)
            tests[e] = {m: 0.0 for m in rb.METRICS}
            tests[e].update(kwh_day=base + job["seed"], kwh_week=7 * base, comfort_day=float(job["seed"]),
                            comfort_week=3.0, chiller_week={"MPC-CEM": 5.0, "MPC-CDCEM": 2.0}.get(job["agent"], 1.0))
            traces[e] = f"{rb.job_name(job)}_{e}.npz"
            (out / "traces").mkdir(parents=True, exist_ok=True)
            (out / "traces" / traces[e]).write_bytes(b"x")
        record = {"name": rb.job_name(job), "kind": job["kind"], "experiment": job["experiment"],
                  "agent": job["agent"], "seed": job["seed"], "key": rb.job_key(job), "test_day": 151,
                  "tests": tests, "traces": traces, "timings": {}, "seconds": 1.0}
        records[rb.job_name(job)] = record
        path = out / "runs" / f"{rb.job_name(job)}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record))
    if any(job.get("save_model") for job in jobs):
        (out / "models").mkdir(exist_ok=True)
        (out / "models" / "comfort_MPC-CDCEM_0.zip").write_bytes(b"x")
    return records


def test_results_schema_and_floors(rb: ModuleType, tmp_path: Path) -> None:
    s = _tiny_settings(rb)
    records = _fake_records(rb, tmp_path, s, seeds=2)
    results = rb.build_results(records, list(rb.EXPERIMENTS), 2, s["alphas"], s["alpha"])
    for exp in ("comfort", "chiller"):
        agents = results[exp]["agents"]
        assert list(agents) == ["NSU", "MPC-CEM", "MPC-CDCEM", "MPC-CDCEM-paper", "CPO"]
        for rows in agents.values():
            assert [r["seed"] for r in rows] == [0, 1]
            for r in rows:
                assert {"seed", "kwh_day", "kwh_week", "comfort_day", "comfort_week", "chiller_week"} <= set(r)
    assert all(r["trained_on"] == "comfort" for r in results["chiller"]["agents"]["MPC-CEM"])
    assert [r["alpha"] for r in results["sweep"]] == [0.0, 1.0]
    saved = results["summary"]["comfort"]["MPC-CDCEM"]["saved_pct_day"]
    assert saved["n"] == 2 and saved["mean"] == pytest.approx((13.0 + 100 * (1 - 871 / 1001)) / 2)
    assert len(results["floors"]) == 4
    day = next(f for f in results["floors"] if "weekday = 0" in f["name"])
    assert not day["passed"] and "1/2 seeds at 0" in day["detail"]  # seed 1 has one violation
    assert next(f for f in results["floors"] if "<= 5" in f["name"])["passed"]
    energy = next(f for f in results["floors"] if "saved" in f["name"])
    assert energy["passed"] and "2/2 seeds >= 12.3 %" in energy["detail"]
    assert next(f for f in results["floors"] if "chiller" in f["name"])["passed"]
    assert json.loads(json.dumps(results)) == results


def test_resume_reuses_matching_run_files_without_a_process(rb: ModuleType, tmp_path: Path) -> None:
    s = _tiny_settings(rb)
    records = _fake_records(rb, tmp_path, s, seeds=1)
    jobs, followers = rb.make_jobs(list(rb.EXPERIMENTS), 1, s, tmp_path)
    got, reused = rb.run_jobs(jobs, followers, n_jobs=2, resume=True)  # all stored: no process is started
    assert set(reused) == set(records) == set(got)
    job = jobs[0]
    assert rb.cached(job) == records[rb.job_name(job)]
    assert rb.cached({**job, "settings": {**s, "seed_days": 3}}) is None  # other settings: rerun
    assert rb.cached({**job, "settings": {**s, "seed_policy": "random"}}) is None
    (tmp_path / "traces" / records[rb.job_name(job)]["traces"]["comfort"]).unlink()
    assert rb.cached(job) is None  # a missing trace: rerun


def test_report_only_reuses_the_stored_runs_and_lists_the_missing_ones(rb: ModuleType, tmp_path: Path) -> None:
    s = _tiny_settings(rb)
    records = _fake_records(rb, tmp_path, s, seeds=1)
    (tmp_path / "runs" / "chiller_CPO_0.json").unlink()
    jobs, followers = rb.make_jobs(list(rb.EXPERIMENTS), 1, s, tmp_path)
    missing: list[str] = []
    # resume=False: --report-only implies it; a job to run would need a process, and this one has none to run
    got, reused = rb.run_jobs(jobs, followers, n_jobs=1, resume=False, missing=missing)
    assert missing == ["chiller_CPO_0"]
    assert set(got) == set(reused) == set(records) - {"chiller_CPO_0"}
    results = rb.build_results(got, list(rb.EXPERIMENTS), 1, s["alphas"], s["alpha"])
    assert "CPO" in results["comfort"]["agents"] and "CPO" not in results["chiller"]["agents"]


def test_report_only_needs_the_run_files_only(rb: ModuleType, tmp_path: Path) -> None:
    """A fresh clone has the committed run files but not the traces: --report-only still reuses every run."""
    s = _tiny_settings(rb)
    records = _fake_records(rb, tmp_path, s, seeds=1)
    for trace in (tmp_path / "traces").iterdir():
        trace.unlink()
    jobs, followers = rb.make_jobs(list(rb.EXPERIMENTS), 1, s, tmp_path)
    assert all(rb.cached(j) is None for j in jobs)  # --resume would rerun them
    missing: list[str] = []
    got, reused = rb.run_jobs(jobs, followers, n_jobs=1, resume=False, missing=missing)
    assert missing == [] and set(got) == set(reused) == set(records)
    results = rb.build_results(got, list(rb.EXPERIMENTS), 1, s["alphas"], s["alpha"])
    (tmp_path / "fig7_comfort_weekday.png").write_bytes(b"stored")
    made = rb.figures(tmp_path, got, results, list(rb.EXPERIMENTS))
    assert "fig7_comfort_weekday.png" in made and "fig8_chiller_weekday.png" not in made  # kept / nothing to keep
    assert (tmp_path / "fig7_comfort_weekday.png").read_bytes() == b"stored"


def test_train_mpc_keeps_the_seed_data_and_plans_after_it(rb: ModuleType) -> None:
    s = _tiny_settings(rb, seed_days=1, plan_weeks=48 / 1008)
    s["mpc"] = {**s["mpc"], "update_interval": 24}
    agent, timings = rb.train_mpc("MPC-CEM", "comfort", s, seed=0)
    buf = agent.replay_buffer
    assert buf.size() == 144 + 48 and timings["seed_steps"] == 144
    assert agent.num_timesteps == 48 and agent._n_updates == 3  # the first fit and learn's two refits
    env = gym.make("SafeBuildingComfort-v0", episode_days=7)
    first, _ = env.reset(seed=0, options={"start": (5, 1)})
    np.testing.assert_allclose(buf.observations[0, 0], first)  # the seed data is still there, first
    assert timings["first_fit"] > 0 and timings["planning"] > 0
