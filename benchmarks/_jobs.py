"""What the benchmark scripts share to run their jobs: one thread per process, a spawned pool, the run's commit.

Every (agent, seed) run of a reproduction or selection script is its own spawned process with one OpenMP and
one torch thread, so ``--jobs N`` runs ``N`` independent runs on ``N`` cores without oversubscribing them.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import torch as th

ROOT = Path(__file__).resolve().parent.parent


def init_worker() -> None:
    """Each job process: one OpenMP and one torch thread (the parent sets ``OMP_NUM_THREADS`` before spawning)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    th.set_num_threads(1)


def spawn_pool(n_jobs: int, n_todo: int | None = None) -> ProcessPoolExecutor:
    """A pool of spawned processes, each initialised by :func:`init_worker`.

    :param n_jobs: processes at a time, ``>= 1``
    :param n_todo: the number of jobs to run, if known (no more processes than jobs)
    :return: the pool (use it as a context manager)
    :raises ValueError: when ``n_jobs < 1``
    """
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
        raise ValueError(f"n_jobs must be an integer >= 1, got {n_jobs!r}; pass --jobs 1 or more.")
    os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the spawned processes before they import torch
    workers = n_jobs if n_todo is None else max(1, min(n_jobs, n_todo))
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=init_worker)


def git_commit(*paths: str) -> str:
    """The repository's ``git rev-parse HEAD``, with ``+dirty`` when ``paths`` have local edits.

    :param paths: paths relative to the repository root whose edits make the run not reproducible from the
        commit (default: ``sb3_cdcem`` and ``benchmarks``)
    :return: the commit, ``<sha>+dirty``, or ``"unknown"`` outside git
    """
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *(paths or ("sb3_cdcem", "benchmarks"))],
                               cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")
