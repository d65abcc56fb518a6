"""The benchmark protocol: the one owner of its facts, free of torch, SAPIEN and ManiSkill.

The envs take their defaults from here (``gym.make(id)`` gives the benchmark task, as in ManiSkill), and so do
``mani-assembly evaluate``, ``rollout``, ``demo``, ``baselines/ppo.py`` and the leaderboard. A parser can offer the
choices without importing the simulator.

**The pose error and its readings.** The paper injects "a 4 mm translational noise and a 4 degree rotational noise to
the pose of the object to be inserted" (:data:`POSE_NOISE`); its policy observes "the pose and velocity of the
object" and its tracker follows the plan. ``noise_mode`` says where the error lives:

- ``in_hand`` (the default, ranked): a physical error. The part really sits off its planned grasp; controllers
  observe the true part pose, as the simulator gives it, and the tracker follows the plan through the planned grasp.
- ``hidden`` (ranked in its own tables): the same physical error, but every controller observes only the believed
  pose (the tool pose through the planned grasp). The error shows only through contact: the admittance's give, the
  velocities, motion that does not follow the command.
- ``observation`` (unranked, kept to reproduce earlier numbers): an exact grasp whose *observed* pose is off by the
  error. A controller that ignores its observation passes it (the blind push scores about 0.98 on the pegs), so it
  measures "learn to ignore a wrong pose", not adaptation. Never a ranked protocol, never a main table.

**Floors.** Every table shows two scripted controllers that no benchmark should let pass: ``blind_push`` (a 1 cm
push along the insertion axis every step, reading no observation) and ``random`` (uniform actions).
:data:`BLIND_PUSH_CEILING` is what the suite's test holds the default protocol to.
"""

from __future__ import annotations

from functools import lru_cache
from types import MappingProxyType

from mani_assembly.plans.dataset import GENERATED_RELEASE

# ------------------------------------------------------------------------------------------------- the pose error
NOISE_MODES = ("in_hand", "hidden", "observation")
"""Where the 4 mm / 4 deg error lives (see the module docstring)."""
RANKED_NOISE_MODES = ("in_hand", "hidden")
"""The readings a leaderboard table may rank: the error is physical in both."""
DEFAULT_NOISE_MODE = "in_hand"
"""The benchmark's reading: the envs', ``evaluate``'s, ``rollout``'s, ``ppo.py``'s and the leaderboard's default."""
POSE_NOISE = MappingProxyType({"position_m": 0.004, "rotation_deg": 4.0})
"""The full error (``noise=1``): 4 mm of translation and 4 deg of rotation."""


def env_pose_noise(fraction: float) -> dict[str, float]:
    """The insertion envs' keyword arguments for ``fraction`` of :data:`POSE_NOISE` (``noise`` on the commands)."""
    return {
        "pose_noise_pos": POSE_NOISE["position_m"] * fraction,
        "pose_noise_rot_deg": POSE_NOISE["rotation_deg"] * fraction,
    }


def check_noise_mode(noise_mode: str, task_id: str | None = None) -> str:
    """``noise_mode`` if it is one of :data:`NOISE_MODES`, else a ValueError naming them (and the task, if given)."""
    if noise_mode not in NOISE_MODES:
        prefix = f"{task_id}: " if task_id else ""
        raise ValueError(f"{prefix}noise_mode {noise_mode!r} is not one of: {', '.join(NOISE_MODES)}")
    return noise_mode


def is_ranked(noise_mode: str) -> bool:
    """Whether results under ``noise_mode`` may be ranked (the error is physical)."""
    return noise_mode in RANKED_NOISE_MODES


# ------------------------------------------------------------------------------------------------- suites
ASSEMBLY_NAMES = ("beams", "stool", "plumber_block", "gamepad", "toy_car", "drone")
FMB_PRESET = "paper"
"""The pegs' default board: 0.5 mm per side and a 2 mm lead-in (``mani_assembly.cad.fmb.PRESETS``)."""
ASSEMBLY_PRESET = "plan"
"""An assembly step's default geometry: its plan's joints (``paper`` adds the 2 mm lead-in at every joint)."""
ROBOTS = ("panda", "floating_panda_gripper", "xarm7")
STEP_SUCCESS_MODES = ("1cm", "seat")
"""What an assembly step's success asks: ``1cm``, the paper's 1 cm of insertion (Table 2's protocol, the
``AssemblyStep-v1`` default), or ``seat``, the part within :data:`SEAT_TOLERANCE_M` of its full depth (what a
whole-assembly rollout's insertions ask, and what fine-tuning on the assemblies trains to)."""
STEP_SUCCESS = "1cm"
"""The protocol's step success (Table 2, the leaderboard's assembly suites)."""
TRANSIT_CONTACT_MODES = ("record", "fail")
TRANSIT_CONTACTS = "fail"
"""What an ``Assembly-v1`` transit's contact the plan does not expect (above 10 N) does under the protocol: fail the
rollout with ``collision_in_transit`` (``record``: note it in the report and go on)."""
REGRASP_OPEN_M = 0.03
"""Each finger's opening (m) while ``Assembly-v1``'s holding arm lets go of the sub-assembly and takes it again (at
least: a wider planned grasp opens wider), and the opening the planner checks that regrasp and its approach with:
wider than a grasp's planned 4 mm a side, which the sub-assembly's offset in the inserting hand closes; fully open
(0.04), the stool's holding finger touched the inserting hand at its step-2 regrasp (13-16 N at zero error)."""
SEAT_TOLERANCE_M = 0.0003
"""A seated part is within this of its full depth: a part left 0.9 mm proud jams the next one (measured on the
stool's seat), so the seat is stricter than the 0.5 mm a seat could be taken to mean."""


@lru_cache(maxsize=1)
def suites() -> dict[str, tuple[str, ...]]:
    """Every suite and its task names: ``fmb`` (pegs), each shipped assembly (``<assembly>/<step>``), ``assemblies``
    and ``generated`` (:func:`generated_tasks`)."""
    from mani_assembly.cad.fmb import PEG_NAMES
    from mani_assembly.plans import load_plan

    out: dict[str, tuple[str, ...]] = {"fmb": tuple(PEG_NAMES)}
    for name in ASSEMBLY_NAMES:
        out[name] = tuple(f"{name}/{s.index}" for s in load_plan(name).steps)
    out["assemblies"] = tuple(t for name in ASSEMBLY_NAMES for t in out[name])
    out["generated"] = generated_tasks()
    return out


def generated_tasks(release: str = GENERATED_RELEASE) -> tuple[str, ...]:
    """The ``generated`` suite: every step of the held-out (``test``) assemblies of the dataset release shipped in
    ``tasks/``, named ``<release>/<id>/<step>`` (none when the release is not there)."""
    from mani_assembly.plans import load_plan
    from mani_assembly.plans.dataset import dataset_path, load_index, planned_rows

    try:
        folder = dataset_path(release)
    except FileNotFoundError:
        return ()
    rows = planned_rows(load_index(folder), split="test")
    return tuple(f"{release}/{r['id']}/{s.index}" for r in rows for s in load_plan(folder / r["id"]).steps)


def check_suite(suite: str) -> str:
    known = suites()
    if suite not in known:
        raise ValueError(f"suite {suite!r} is not one of: {', '.join(known)}")
    return suite


def default_preset(suite: str) -> str:
    """The geometry a suite is evaluated on when no ``--preset`` is given: ``paper`` pegs, the plans' joints."""
    return FMB_PRESET if suite == "fmb" else ASSEMBLY_PRESET


def suite_presets(suite: str) -> tuple[str, ...]:
    """The geometries ``suite`` can be evaluated on, its :func:`default_preset` first."""
    if suite == "generated":  # a dataset's variants are built with their plans' joints only (no lead-in pieces)
        return (ASSEMBLY_PRESET,)
    if suite != "fmb":
        from mani_assembly.cad.assemblies import ASSEMBLY_PRESETS as presets
    else:
        from mani_assembly.cad.fmb import PRESETS as presets
    default = default_preset(suite)
    return (default, *(preset for preset in presets if preset != default))


def default_robot(suite: str) -> str:
    """The robot a suite is evaluated with when none is given: the Panda arm on the pegs, the gripper on steps."""
    return "panda" if suite == "fmb" else "floating_panda_gripper"


def check_protocol(suite: str, preset: str | None, noise_mode: str) -> str:
    """Validate ``preset`` (``None``: :func:`default_preset`) and ``noise_mode`` for ``suite``; returns the preset."""
    check_noise_mode(noise_mode)
    preset = preset or default_preset(suite)
    presets = suite_presets(suite)
    if preset not in presets:
        raise ValueError(f"preset {preset!r} is not one of: {', '.join(presets)} (suite {suite!r})")
    return preset


# ------------------------------------------------------------------------------------------------- episodes
ENV_HORIZON_LIMITS = MappingProxyType({"FMBPegInsert-v1": 100, "AssemblyStep-v1": 100})
"""The registered ``max_episode_steps`` of the step tasks: an episode's horizon, at most this."""
RESET_MODE = "nominal"
"""Every evaluation episode starts at the pre-insertion pose (the guided reset is a training device)."""
SEED_START = 0
"""Evaluation episodes are seeded ``SEED_START .. SEED_START + episodes - 1``."""
FMB_EPISODES = 100
"""Episodes per peg of a leaderboard result."""
ASSEMBLY_STEP_EPISODES = 50
"""Episodes per step of a leaderboard result: 30 steps x 50 episodes is what two cores evaluate in hours."""


def protocol_episodes(suite: str) -> int:
    """Episodes per task of a leaderboard result on ``suite``."""
    return FMB_EPISODES if suite == "fmb" else ASSEMBLY_STEP_EPISODES


# ------------------------------------------------------------------------------------------------- controllers
SCRIPTED_POLICIES = ("motion_tracking", "blind_push", "random")
"""Controllers that need no checkpoint; ``evaluate``, ``rollout`` and the leaderboard take them by name."""
FLOOR_POLICIES = ("blind_push", "random")
"""The sanity floors shown beside every table."""
CHECKPOINT_KINDS = ("ppo", "hybrid")
"""``<kind>:<checkpoint>`` policies."""
POLICY_KINDS = (*SCRIPTED_POLICIES, *(f"{kind}:<checkpoint>" for kind in CHECKPOINT_KINDS))
BLIND_PUSH_CEILING = MappingProxyType({"fmb": 0.35, "first_steps": 0.5})
"""The most a blind push may score under the default protocol: mean over the 8 pegs, and over the first step of each
assembly (looser there only because two gamepad steps are placements, not insertions)."""


def check_policy(policy: str) -> str:
    """``policy`` if it names a scripted controller or ``<kind>:<checkpoint>``, else a ValueError listing them."""
    kind, sep, path = policy.partition(":")
    if (not sep and kind in SCRIPTED_POLICIES) or (kind in CHECKPOINT_KINDS and path):
        return policy
    raise ValueError(f"policy {policy!r} is not one of: {', '.join(POLICY_KINDS)}")
