"""A built wheel carries the task data and assets: install it outside the repo, against the lock, and make an env."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _uv() -> str:
    uv = Path(sys.executable).with_name("uv")
    return str(uv) if uv.exists() else shutil.which("uv") or "uv"


def test_wheel_installs_outside_the_repo_against_the_lock_and_makes_an_env(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(REPO)],
        check=True,
    )
    wheel = next(dist.glob("mani_assembly-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    uv = [_uv(), "pip", "install", "-q", "--python", str(python)]
    env = {**os.environ, "UV_LINK_MODE": os.environ.get("UV_LINK_MODE", "hardlink")}
    # exactly the locked versions (from uv's cache after the bootstrap), then the wheel without resolving again
    subprocess.run([*uv, "--require-hashes", "-r", str(REPO / "requirements.lock")], check=True, env=env)
    subprocess.run([*uv, "--no-deps", str(wheel)], check=True, env=env)
    # the wheel's declared dependencies are satisfied by the locked set
    check = subprocess.run([_uv(), "pip", "check", "--python", str(python)], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    script = textwrap.dedent(
        """
        import gymnasium as gym, mani_assembly, mani_assembly.envs
        from mani_assembly.paths import assets_dir
        assert "venv" in mani_assembly.__file__, mani_assembly.__file__
        assert (assets_dir() / "fmb" / "three_prong" / "peg.json").is_file(), assets_dir()
        assert "_data" in str(assets_dir()), assets_dir()
        env = gym.make("FMBPegInsert-v1", peg="three_prong", robot_uids="floating_panda_gripper")
        obs, info = env.reset(seed=0)
        env.step(env.action_space.sample())
        print("OK", mani_assembly.__file__, obs.shape)
        """
    )
    out = subprocess.run([str(python), "-c", script], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout
