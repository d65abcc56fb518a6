"""The console script: every subcommand has --help, and the commands that are quick run for real."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mani_assembly.cli import main


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mani_assembly.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize(
    "argv", [["--help"], ["assets", "build", "--help"], ["demo", "--help"], ["demo-peg", "--help"], ["bench", "--help"]]
)
def test_help(argv):
    out = _run(*argv)
    assert out.returncode == 0, out.stderr
    assert "usage: mani-assembly" in out.stdout


def test_ladder_plan_and_rollout_forward_their_help():
    for name in ("ladder", "plan", "rollout"):
        out = _run(name, "--help")
        assert out.returncode == 0, out.stderr[-2000:]
        assert "usage" in out.stdout.lower()


def test_peg_demo_writes_a_summary_without_video(tmp_path, capsys):
    assert main(["demo-peg", "--robot", "floating_panda_gripper", "--no-video", "--out", str(tmp_path)]) == 0
    summary = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert summary["task"] == "FMBPegInsert-v1" and summary["success"] is True
    assert "SUCCESS" in capsys.readouterr().out


def test_the_assembly_demo_refuses_an_unknown_joint_preset_by_name(tmp_path):
    with pytest.raises(ValueError, match="preset 'hard' is not one of: plan, paper"):
        main(["demo", "--preset", "hard", "--no-video", "--out", str(tmp_path)])
