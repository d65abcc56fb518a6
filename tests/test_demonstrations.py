"""Demonstrations in ManiSkill's format replay with ManiSkill's own tool, and the task classes carry its task cards.

Recorded here: two zero-error motion-tracker episodes of the hexagon peg (the Panda) and one hybrid episode of the
beams' step 1 under the protocol's 4 mm / 4 deg in-hand error (the floating gripper, the checkpoint acting through
its observation wrapper). Each file is replayed by ``mani_skill.trajectory.replay_trajectory`` in this process, as
``mani-assembly demos replay`` runs it, three ways, and the replayed states and success compared with the recorded.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mani_assembly.demonstrations import record_suite, replay
from mani_assembly.envs.assembly.env import AssemblyEnv
from mani_assembly.envs.assembly_step import AssemblyStepEnv
from mani_assembly.envs.fmb_peg_insert import FMBPegInsertEnv

REPO = Path(__file__).resolve().parents[1]
HYBRID = "hybrid:" + str(REPO / "baselines/checkpoints/assembly_finetune/equiv_guided_seat_floating.pt")
CARD_BLOCKS = ("**Task Description:**", "**Randomizations:**", "**Success Conditions:**")


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("demos")
    pegs = record_suite("fmb", out, episodes=2, tasks=["hexagon"], progress=False)
    step = record_suite("beams", out, HYBRID, episodes=1, noise=1.0, tasks=["beams/1"], progress=False)
    assert (pegs["episodes"], pegs["successes"], step["episodes"]) == (2, 2, 1)
    assert (out / "summary.json").is_file()  # the last run's
    for summary in (pegs, step):
        assert all((out / f).is_file() for f in summary["files"])
    return {s["tasks"][0]["task"]: out / s["tasks"][0]["trajectory"] for s in (pegs, step)}


def _replayed(trajectory: Path, *options: str) -> h5py.File:
    """Replay ``trajectory`` with ManiSkill's tool (every episode, failures kept) and open what it saved."""
    for old in trajectory.parent.glob("trajectory.*.h5"):
        old.unlink()
    assert replay([str(trajectory), "--save-traj", "--allow-failure", *options]) == 0
    (saved,) = trajectory.parent.glob("trajectory.*.h5")
    return h5py.File(saved, "r")


def _states(group: h5py.Group) -> dict[str, np.ndarray]:
    """Every env-state array of one episode, by its path (actors and articulations: pose, velocity, joints)."""
    out: dict[str, np.ndarray] = {}
    group.visititems(lambda name, item: out.update({name: item[()]}) if isinstance(item, h5py.Dataset) else None)
    return out


def _compare(trajectory: Path, replayed: h5py.File, first: int, position_tol: float) -> None:
    """Each episode's success flags equal the recorded ones; from state ``first`` on, every body's position within
    ``position_tol`` (m) and every joint position within it (rad)."""
    with h5py.File(trajectory, "r") as recorded:
        assert sorted(replayed) == sorted(recorded)
        for name in recorded:
            np.testing.assert_array_equal(replayed[name]["success"][()], recorded[name]["success"][()])
            want, got = _states(recorded[name]["env_states"]), _states(replayed[name]["env_states"])
            assert sorted(got) == sorted(want)
            for key, value in want.items():
                n_q = (value.shape[1] - 13) // 2  # articulations: root pose and velocity (13), qpos, qvel
                columns = [*range(3), *range(13, 13 + n_q)] if key.startswith("articulations") else [0, 1, 2]
                error = np.abs(got[key][first:, columns] - value[first:, columns]).max()
                assert error <= position_tol, f"{name} {key}: {error:.2e} off (tolerance {position_tol:g})"


@pytest.mark.parametrize("task", ["hexagon", "beams/1"])
def test_action_replay_is_exact_and_converts_observations(demos, task):
    """Replaying the actions from the seeded reset (the tool's default) gives the recorded episode again (CPU
    PhysX, the same episodes in the same order), and ``-o state`` fills in the observations."""
    with _replayed(demos[task], "-o", "state") as replayed:
        _compare(demos[task], replayed, first=0, position_tol=1e-6)
        obs = replayed["traj_0"]["obs"]
        assert obs.shape[0] == replayed["traj_0"]["actions"].shape[0] + 1 and obs.shape[1] > 20


@pytest.mark.parametrize("task", ["hexagon", "beams/1"])
def test_replay_from_first_env_state(demos, task):
    """``--use-first-env-state`` sets the recorded start and replays the actions. ManiSkill 3.0.1 saves the
    trajectory's second state in the first slot (``ori_env_states[1:]`` before the replace), so state 0 is not
    compared; the rest matches to float32 round-off."""
    with _replayed(demos[task], "--use-first-env-state") as replayed:
        _compare(demos[task], replayed, first=1, position_tol=1e-5)


@pytest.mark.parametrize("task", ["hexagon", "beams/1"])
def test_replay_by_env_states(demos, task):
    """``--use-env-states`` sets every recorded state after its step. Setting a body's pose drops PhysX's contact
    cache for it (even to the pose it has), so a step from a set state can end apart from the recorded one while
    the part is in contact (measured: up to 1.5 mm on the hybrid's beams step); success matches."""
    with _replayed(demos[task], "--use-env-states") as replayed:
        _compare(demos[task], replayed, first=1, position_tol=3e-3)


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["demos", "--help"], "--suite"),
        (["demos", "videos", "--help"], "--out"),
        (["demos", "replay", "--help"], "--use-env-states"),
    ],
)
def test_the_command_and_its_replay_answer_help(argv, says):
    """``mani-assembly demos`` is forwarded by the console script; ``replay --help`` is ManiSkill's tool's own."""
    out = subprocess.run([sys.executable, "-m", "mani_assembly.cli", *argv], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert says in out.stdout


@pytest.mark.parametrize("env_class", [FMBPegInsertEnv, AssemblyStepEnv, AssemblyEnv])
def test_task_cards(env_class):
    """ManiSkill's task card: the three headed blocks, in order, and a sample video that exists, linked from the
    docstring as ManiSkill's tasks link theirs (``_sample_video_link`` and a ``<video>`` tag)."""
    doc = env_class.__doc__ or ""
    places = [doc.find(block) for block in CARD_BLOCKS]
    assert -1 not in places and places == sorted(places), f"{env_class.__name__}: blocks {CARD_BLOCKS} in order"
    link = env_class._sample_video_link
    assert link and not re.match(r"\w+://", link), "a relative path in the repository, no web host"
    assert (REPO / link).is_file() and (REPO / link).stat().st_size < 400_000
    assert f'src="{link}"' in doc
