"""A built wheel carries the task data and assets: install it outside the repo and make an env from it."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_wheel_installs_outside_the_repo_and_makes_an_env(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(REPO)],
        check=True,
    )
    wheel = next(dist.glob("mani_assembly-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    # the heavy dependencies come from this venv's site-packages through a .pth file: its site-packages and the
    # folders its own .pth files add inside it (pinocchio's cmeel prefix), but not the repo our editable install adds
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    purelib = sysconfig.get_paths()["purelib"]
    deps = [p for p in sys.path if p.startswith(purelib)]
    Path(site, "deps.pth").write_text("\n".join(deps) + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], check=True)
    script = textwrap.dedent(
        """
        import gymnasium as gym, mani_assembly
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
