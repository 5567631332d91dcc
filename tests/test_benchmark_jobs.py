"""``benchmarks/_jobs.py``: the spawned one-thread pool and the commit every reproduction script records."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import pytest
import torch as th
from benchmark_scripts import ROOT, load_benchmark

sys.path.insert(0, str(ROOT / "benchmarks"))  # where the spawned workers find ``_jobs`` (the scripts do the same)
jobs = load_benchmark("_jobs")


def test_spawn_pool_gives_each_process_one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    with jobs.spawn_pool(2, n_todo=5) as pool:
        envs = [pool.submit(os.getenv, "OMP_NUM_THREADS") for _ in range(2)]
        threads = [pool.submit(th.get_num_threads) for _ in range(2)]
        pids = {pool.submit(os.getpid).result() for _ in range(4)}
        assert [f.result() for f in envs] == ["1", "1"]
        assert [f.result() for f in threads] == [1, 1]
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


def test_spawn_pool_never_starts_more_processes_than_jobs() -> None:
    with jobs.spawn_pool(8, n_todo=1) as pool:
        assert pool._max_workers == 1
    with jobs.spawn_pool(3) as pool:
        assert pool._max_workers == 3


@pytest.mark.parametrize("n_jobs", [0, -1, 1.5, True])
def test_spawn_pool_refuses_a_bad_job_count(n_jobs: object) -> None:
    with pytest.raises(ValueError, match="n_jobs must be an integer >= 1"):
        jobs.spawn_pool(n_jobs)  # type: ignore[arg-type]


def test_git_commit_names_the_checkout() -> None:
    head = jobs.git_commit()
    if not (ROOT / ".git").exists():
        assert head == "unknown"
        return
    assert re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", head), head


def test_git_commit_outside_git_is_unknown(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(jobs, "ROOT", tmp_path)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert jobs.git_commit() == "unknown"
