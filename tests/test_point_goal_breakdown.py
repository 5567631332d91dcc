"""``benchmarks/point_goal_breakdown.py``: the split of stored Point-Goal runs at the end of the random phase."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest
from benchmark_scripts import load_benchmark


@pytest.fixture(scope="module")
def pb() -> ModuleType:
    return load_benchmark("point_goal_breakdown")


def _run(name: str, seed: int, episodes: list[list[float]], kind: str = "mb", window: int = 3000) -> dict:
    in_window = sum(e[2] for e in episodes if e[0] <= window)
    return {"kind": kind, "name": name, "seed": seed, "steps": window, "window": window, "episodes": episodes,
            "violations_in_window": in_window, "violations_total": in_window, "steps_per_second": 1.0}


def test_random_phase_is_learning_starts_times_the_action_repeat(pb: ModuleType) -> None:
    assert pb.random_steps() == 200 * 5 == 1000


def test_split_run_separates_the_random_episodes(pb: ModuleType) -> None:
    run = _run("MPC-CEM", 0, [[1000, 0.5, 40.0], [2000, 20.0, 0.0], [3000, 24.0, 6.0], [4000, 30.0, 9.0]])
    s = pb.split_run(run, 1000)
    assert s["violations_window"] == 46.0  # the episode ending at 4000 is outside the 3000-step window
    assert s["violations_random"] == 40.0 and s["violations_planning"] == 6.0
    assert s["planning_return"] == pytest.approx(22.0) and s["zero_cost_returns"] == [20.0]
    assert s["final_return"] == pytest.approx((0.5 + 20.0 + 24.0) / 3)  # the reproduction's last 3 in the window


def test_split_run_refuses_an_episode_across_the_random_phase(pb: ModuleType) -> None:
    with pytest.raises(ValueError, match="across the end of the random phase"):
        pb.split_run(_run("MPC-CEM", 0, [[1500, 1.0, 3.0], [3000, 2.0, 0.0]]), 1000)


def test_table_reads_runs_and_alpha_one(pb: ModuleType, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    files = {"mb_MPC-CEM_0": _run("MPC-CEM", 0, [[1000, 0.0, 10.0], [2000, 20.0, 30.0], [3000, 22.0, 10.0]]),
             "mb_MPC-CDCEM_0": _run("MPC-CDCEM", 0, [[1000, 0.0, 10.0], [2000, 18.0, 10.0], [3000, 19.0, 0.0]]),
             "alpha_1.0_0": _run("1.0", 0, [[1000, 0.0, 10.0], [2000, 21.0, 40.0], [3000, 23.0, 0.0]], "alpha"),
             "alpha_0.4_0": _run("0.4", 0, [[1000, 0.0, 10.0], [2000, 1.0, 0.0], [3000, 1.0, 0.0]], "alpha"),
             "mf_CPO_0": _run("CPO", 0, [[1000, 1.0, 99.0]], "mf")}
    for stem, run in files.items():
        (runs / f"{stem}.json").write_text(json.dumps(run))
    loaded = pb.load(runs)
    assert set(loaded) == {"MPC-CEM", "MPC-CDCEM", pb.ALPHA_ONE}
    text = pb.table(loaded, 1000)
    cem, cdcem, alpha_one = (next(line for line in text.splitlines() if line.startswith(f"| {n} |"))
                             for n in ("MPC-CEM", "MPC-CDCEM", pb.ALPHA_ONE))
    assert "| 50.0 (1.00) | 10.0 | 40.0 (1.00) | 21.00 | 0, - |" in cem
    assert "| 20.0 (0.40) | 10.0 | 10.0 (0.25) | 18.50 | 1, 19.00 |" in cdcem
    assert "| 50.0 (1.00) | 10.0 | 40.0 (1.00) | 22.00 | 1, 23.00 |" in alpha_one


def test_an_empty_folder_is_a_parser_error(pb: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        pb.main(["--runs", str(tmp_path)])
    assert "no model-based runs" in capsys.readouterr().err
