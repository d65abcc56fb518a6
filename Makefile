# The two commands of README.md (demo, test). Each installs what is missing first (scripts/bootstrap.sh, idempotent).
.PHONY: demo test bootstrap lint lock test-latest leaderboard

LINTED = mani_assembly planners baselines leaderboard tests

bootstrap:
	@bash scripts/bootstrap.sh

demo: bootstrap
	.venv/bin/mani-assembly demo
	.venv/bin/mani-assembly demo --assembly plumber_block --noise 1 --seed 2 \
		--controller ppo:baselines/checkpoints/assembly_finetune/equiv_guided_seat3.pt

test: bootstrap
	.venv/bin/ruff check $(LINTED)
	@.venv/bin/python -m compileall -q $(LINTED) >/dev/null  # the workers' subprocesses read it (see bootstrap.sh)
	.venv/bin/python -m pytest -q -n 2 --dist loadfile tests

lint: bootstrap
	.venv/bin/ruff check $(LINTED)
	.venv/bin/ruff format --check $(LINTED)

# Re-lock: keeps every pin that still satisfies pyproject.toml. Upgrade one library with
#   make lock UPGRADE="--upgrade-package trimesh"     or all of them with   make lock UPGRADE=--upgrade
lock: bootstrap
	.venv/bin/uv pip compile pyproject.toml --extra dev --extra ray --universal --python-version 3.10 --generate-hashes \
		--custom-compile-command "make lock" -q -o requirements.lock $(UPGRADE)

# The suite against the newest versions pyproject.toml allows, in its own venv (.venv-latest), ignoring the lock.
test-latest: bootstrap
	@[ -x .venv-latest/bin/python ] || python3.11 -m venv .venv-latest || python3 -m venv .venv-latest
	.venv/bin/uv pip install -q --python .venv-latest/bin/python --upgrade --resolution highest -e '.[dev]'
	.venv/bin/uv pip list --python .venv-latest/bin/python --format freeze > .venv-latest/versions.txt
	.venv-latest/bin/python -m pytest -q tests

# The leaderboard: check leaderboard/submissions/, write LEADERBOARD.md and the static site leaderboard/site/, then
# screenshot the site with headless Chromium (installed with apt-get if missing) into leaderboard/site/screenshot.png.
leaderboard: bootstrap
	.venv/bin/python leaderboard/build.py
	bash leaderboard/screenshot.sh leaderboard/site
