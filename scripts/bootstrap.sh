#!/usr/bin/env bash
# Install whatever is missing for mani-assembly on a fresh Debian machine; safe to run twice.
#  1. a Vulkan device (SAPIEN needs one even for physics): Mesa's lavapipe >= 24.3
#  2. a virtual environment in .venv
#  3. the locked dependencies (requirements.lock: the package's and the extras the suite needs, dev and ray) and the
#     package in editable mode
#  4. their bytecode, compiled once after each install
# Usage: scripts/bootstrap.sh   (prints nothing much when everything is already there)
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
[ "$(id -u)" = 0 ] || SUDO="sudo"

have_lavapipe() {
  ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || return 1
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || echo 0)
  dpkg --compare-versions "$v" ge 24.3
}

if ! have_lavapipe; then
  echo "[bootstrap] installing Mesa's Vulkan software driver (lavapipe >= 24.3)"
  codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
  target=()
  if [ "$codename" = bookworm ]; then
    # Debian 12's own Mesa (22.3) lacks VK_KHR_external_semaphore_fd; bookworm-backports has 25.x.
    src=/etc/apt/sources.list.d/debian-backports.sources
    if [ ! -f "$src" ]; then
      uri=$(awk '/^URIs:/{print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
      key=$(awk '/^Signed-By:/{print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
      uri=${uri:-$(grep -m1 -oE 'https?://[^ ]+/debian' /etc/apt/sources.list 2>/dev/null || true)}
      key=${key:-/usr/share/keyrings/debian-archive-keyring.gpg}
      printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' "$uri" "$key" | $SUDO tee "$src" >/dev/null
    fi
    target=(-t bookworm-backports)
  fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${target[@]}" mesa-vulkan-drivers libvulkan1 >/dev/null
fi

PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
if [ ! -x .venv/bin/python ]; then
  echo "[bootstrap] creating .venv with $PY"
  "$PY" -m venv .venv
fi
# 3. exactly the versions in requirements.lock (hashed), installed by the uv version the lock itself pins. `make lock`
#    compiles the lock with the dev and ray extras, so installing it installs them; the check below says so if not.
stamp=.venv/.mani-assembly-installed
if [ ! -f "$stamp" ] || [ requirements.lock -nt "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[bootstrap] installing the locked dependencies (requirements.lock) into .venv"
  # uv first, its pinned version and hashes taken from the lock's own entry
  awk '/^uv==/{on=1} on&&!/^uv==|^ +--hash/{exit} on' requirements.lock > .venv/uv.lock.txt
  .venv/bin/python -m pip install -q --disable-pip-version-check --require-hashes --no-deps -r .venv/uv.lock.txt
  .venv/bin/uv pip install -q --python .venv/bin/python --require-hashes -r requirements.lock
  # the package itself, editable; its build backend (hatchling) is locked too, so no isolated build env
  .venv/bin/uv pip install -q --python .venv/bin/python --no-deps --no-build-isolation -e .
  .venv/bin/python -c "import pytest, ray" || { echo "[bootstrap] requirements.lock lacks the dev or ray extra: make lock" >&2; exit 1; }
  touch "$stamp"
  rm -f .venv/.mani-assembly-bytecode
fi
# 4. the installed packages' bytecode, after every install: every process imports torch and ManiSkill (the suite
#    starts dozens), and where PYTHONDONTWRITEBYTECODE is set nothing caches them, so each one compiled them again
#    (about 13 s a process here). compileall skips what is compiled already; a few packages ship files that do not
#    compile (hence || true); tests/test_imports.py checks the heavy ones have their bytecode.
if [ ! -f .venv/.mani-assembly-bytecode ]; then
  echo "[bootstrap] compiling the installed packages' bytecode"
  .venv/bin/python -m compileall -q -j 0 .venv/lib/python*/site-packages >/dev/null || true
  touch .venv/.mani-assembly-bytecode
fi
