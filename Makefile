# The two commands of README.md. Each installs what is missing first (scripts/bootstrap.sh, idempotent).
.PHONY: demo test bootstrap lint

bootstrap:
	@bash scripts/bootstrap.sh

demo: bootstrap
	.venv/bin/mani-assembly demo

test: bootstrap
	.venv/bin/ruff check mani_assembly planners baselines leaderboard tests
	.venv/bin/python -m pytest -q tests

lint: bootstrap
	.venv/bin/ruff check mani_assembly planners baselines leaderboard tests
	.venv/bin/ruff format --check mani_assembly planners baselines leaderboard tests
