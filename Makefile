.PHONY: install test test-slow lint format type bench

install:
	pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
	pip install -e ".[dev]"

test:
	python -m pytest -n 2

test-slow:
	python -m pytest -m slow

lint:
	ruff check .

format:
	ruff format . && ruff check --fix .

type:
	mypy sb3_cdcem

bench:
	python benchmarks/lml_speed.py
	python benchmarks/planner_speed.py
