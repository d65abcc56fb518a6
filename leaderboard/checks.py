"""The checks of one results file: the schema, every task's numbers against its outcomes, the protocol's fields, the
mean and its interval, and the checkpoint it names (shipped, its hash, weights-only, trained under what it claims).

:func:`check_submission` returns the problems (one line each) and the :class:`Trust` of a document: whether this
leaderboard can re-run it. Nothing here runs an episode; torch is imported only to open a checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from mani_assembly.evaluation import stats
from mani_assembly.evaluation.results import assembly_summaries
from mani_assembly.evaluation.runner import task_env
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import (
    CHECKPOINT_KINDS,
    ENV_HORIZON_LIMITS,
    POSE_NOISE,
    RESET_MODE,
    ROBOTS,
    SCRIPTED_POLICIES,
    STEP_SUCCESS,
    check_noise_mode,
    protocol_episodes,
    suite_presets,
    suites,
)

ROOT = Path(__file__).resolve().parents[1]
"""The repository: checkpoint paths in a submission are relative to it."""

SCHEMA_VERSION = 2
LEGACY_SCHEMA_VERSION = 1

PROTOCOL_FIELDS = (
    "robot",
    "preset",
    "noise_mode",
    "pose_noise",
    "horizon",
    "env_horizon_limit",
    "reset_mode",
    "episodes",
    "seed_start",
    "until_success",
)
TRAINING_FIELDS = ("robot", "preset", "noise_mode")  # what a checkpoint's config may say it was trained under
BOOTSTRAP_TOLERANCE = 0.02  # mean_ci95 vs our recomputation: room for another bootstrap seed or resample count

# Trust levels, best first: how much of a row's claim this leaderboard has checked itself.
VERIFIED, FLAGGED, UNVERIFIED, SELF_REPORTED, LEGACY = "verified", "flagged", "unverified", "self-reported", "legacy"


def suite_env(suite: str) -> str:
    return task_env(suites()[suite][0])[0]


def is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def is_hex(value, digits: int) -> bool:
    return isinstance(value, str) and len(value) >= digits and all(c in "0123456789abcdef" for c in value)


# ------------------------------------------------------------------------------------------------- checkpoints
@dataclass(frozen=True)
class Trust:
    """Whether this leaderboard can re-run an entry: ``level`` is ``unverified`` (it can: a shipped weights-only
    checkpoint or a scripted policy), ``self-reported`` (it cannot, ``reason`` says why) or ``legacy``.
    ``weights_sha256`` is known when the checkpoint was opened (see :func:`weights_sha256`)."""

    level: str
    reason: str
    checkpoint: str | None = None  # repo-relative path of a shipped checkpoint
    weights_sha256: str | None = None


def read_checkpoint(path: Path, shown: str | None = None) -> tuple[dict | None, str | None]:
    """The checkpoint at ``path`` and None, or None and why it is refused. Nothing in it is executed: the
    weights-only unpickler rejects any global outside tensors and containers before building it."""
    import torch

    shown = shown or str(path)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # UnpicklingError for code, RuntimeError/EOFError for a broken file
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        detail = next((line for line in lines if "WeightsUnpickler error" in line), lines[0] if lines else "")
        detail = detail.split(". Please use", 1)[0]  # drop torch's advice to allowlist the global
        return None, (
            f"checkpoint {shown} is not weights-only: torch.load(weights_only=True) refused it "
            f"({type(error).__name__}: {detail})"
        )
    if (
        not isinstance(checkpoint, dict)
        or not {"model", "config"} <= set(checkpoint)
        or not isinstance(checkpoint["model"], Mapping)
        or not isinstance(checkpoint["config"], Mapping)
        or not all(isinstance(t, torch.Tensor) for t in checkpoint["model"].values())
    ):
        return None, (
            f"checkpoint {shown} is not a policy checkpoint (a dict of 'model', a state dict of tensors, and "
            "'config', as baselines/ppo.py saves)"
        )
    return checkpoint, None


def weights_only_problem(path: Path, shown: str | None = None) -> str | None:
    """Why ``path`` is refused as a checkpoint, None when it loads weights-only and looks like a policy."""
    return read_checkpoint(path, shown)[1]


def weights_sha256(state: Mapping) -> str:
    """SHA-256 over a state dict in sorted name order, each tensor as name, dtype, shape and raw bytes.

    The verification seeds come from this, not from the file: a config edit (a new ``run_name``) or a re-save
    leaves the weights, and so the seeds, unchanged, so re-labelled copies of one policy cannot fish for seeds."""
    import torch

    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        header = json.dumps([name, str(tensor.dtype), list(tensor.shape)], separators=(",", ":")).encode()
        digest.update(len(header).to_bytes(8, "little") + header)
        data = tensor.reshape(-1).view(torch.uint8).numpy().tobytes()
        digest.update(len(data).to_bytes(8, "little") + data)
    return digest.hexdigest()


def transfer_problems(doc: dict, config: Mapping, shown: str) -> list[str]:
    """The claim's robot, preset and noise mode against what the checkpoint's config says it was trained with.

    Evaluating under another one is legitimate (a gripper-trained policy on the Panda), but only declared: a
    top-level ``"zero_shot": true``, shown in the row. An undeclared difference is a relabelled result."""
    protocol = doc["protocol"]
    differ = {f: config[f] for f in TRAINING_FIELDS if f in config and config[f] != protocol[f]}
    declared = doc.get("zero_shot", False)
    if differ and declared is not True:
        fields = ", ".join(f"{f} {protocol[f]!r} (trained: {trained!r})" for f, trained in differ.items())
        return [
            f"checkpoint {shown} was trained under another protocol than claimed: {fields}; "
            'a zero-shot transfer must say so with a top-level "zero_shot": true'
        ]
    stated = [f for f in TRAINING_FIELDS if f in config]
    if declared is True and stated and not differ:
        return [f"zero_shot is true but checkpoint {shown} was trained with this {', '.join(stated)}"]
    return []


def _checkpoint_trust(doc: dict, kind: str, rel: str, root: Path, load: bool) -> tuple[list[str], Trust]:
    path = Path(rel)
    if not rel or path.is_absolute() or ".." in path.parts:
        return [], Trust(SELF_REPORTED, f"checkpoint path {rel!r} is not relative to the repository root")
    file = root / path
    if not file.is_file():
        return [], Trust(SELF_REPORTED, f"checkpoint {rel} is not shipped")
    claimed = doc.get("checkpoint_sha256")
    if claimed is None:
        return [], Trust(SELF_REPORTED, f"no checkpoint_sha256: the claim is not tied to the shipped {rel}")
    actual = file_sha256(file)
    if claimed != actual:
        return [f"checkpoint_sha256 {claimed} is not the sha256 of {rel} ({actual})"], Trust(SELF_REPORTED, "")
    weights = None
    if load:
        checkpoint, problem = read_checkpoint(file, rel)
        if problem:
            return [problem], Trust(SELF_REPORTED, "")
        problems = transfer_problems(doc, checkpoint["config"], rel)
        if problems:
            return problems, Trust(SELF_REPORTED, "")
        weights = weights_sha256(checkpoint["model"])
    return [], Trust(UNVERIFIED, f"{kind} checkpoint {rel} (sha256 {actual[:12]})", rel, weights)


def trust_of(doc: dict, root: Path = ROOT, load_checkpoints: bool = True) -> tuple[list[str], Trust]:
    """Errors about the checkpoint a v2 document names, and whether it can be re-run. ``load_checkpoints=False``
    skips the weights-only load (and torch's import, and the config and weights checks): the hash is still checked."""
    policy = doc.get("policy")
    if not isinstance(policy, str) or not policy:
        return [], Trust(SELF_REPORTED, "no policy named")
    if policy in SCRIPTED_POLICIES:
        return [], Trust(UNVERIFIED, f"scripted policy {policy}")
    kind, sep, rel = policy.partition(":")
    if sep and kind in CHECKPOINT_KINDS:
        return _checkpoint_trust(doc, kind, rel, root, load_checkpoints)
    kinds = ", ".join((*SCRIPTED_POLICIES, *(f"{k}:" for k in CHECKPOINT_KINDS)))
    return [], Trust(SELF_REPORTED, f"policy {policy!r} cannot be re-run here (not one of: {kinds})")


# ------------------------------------------------------------------------------------------------- checks
def check_tasks(doc: dict, suite: str, outcomes_required: bool) -> list[str]:
    """Every task of the suite, each consistent: rate, Wilson interval and (schema 2) the per-episode outcomes."""
    errors = []
    tasks = doc.get("tasks")
    if not isinstance(tasks, dict) or not tasks:
        return ["tasks missing"]
    known = suites()[suite]
    missing = [t for t in known if t not in tasks]
    if missing:
        errors.append(f"tasks missing from suite {suite!r}: {', '.join(missing)}")
    extra = [t for t in tasks if t not in known]
    if extra:
        errors.append(f"tasks not in suite {suite!r}: {', '.join(extra)}")
    for name, task in tasks.items():
        if not isinstance(task, dict):
            errors.append(f"task {name}: not an object")
            continue
        n, k = task.get("episodes"), task.get("successes")
        if not is_int(n) or not is_int(k) or not 0 <= k <= n or n == 0:
            errors.append(f"task {name}: episodes/successes must be integers with 0 <= successes <= episodes")
            continue
        rate = task.get("success_rate")
        if not is_number(rate) or abs(rate - k / n) > 1e-9:
            errors.append(f"task {name}: success_rate {rate} != successes/episodes = {k / n}")
        low, high = stats.wilson_interval(k, n)
        ci = task.get("ci95")
        if not (isinstance(ci, list) and len(ci) == 2 and all(is_number(c) for c in ci)) or any(
            abs(a - b) > 1e-6 for a, b in zip(ci, (low, high))
        ):
            errors.append(f"task {name}: ci95 {ci} is not the Wilson interval [{low:.4f}, {high:.4f}]")
        if not outcomes_required:
            continue
        outcomes = task.get("outcomes")
        if not isinstance(outcomes, list) or not all(is_int(o) and o in (0, 1) for o in outcomes):
            errors.append(f"task {name}: outcomes must be a list of 0/1, one per episode in seed order")
        elif len(outcomes) != n:
            errors.append(f"task {name}: {len(outcomes)} outcomes for {n} episodes")
        elif sum(outcomes) != k:
            errors.append(f"task {name}: outcomes sum to {sum(outcomes)}, successes is {k}")
        once, at_end = task.get("success_once"), task.get("success_at_end")
        if not is_number(once) or abs(once - k / n) > 1e-9:
            errors.append(f"task {name}: success_once {once} != success_rate {k / n}")
        if not is_number(at_end) or not 0 <= at_end <= k / n + 1e-9:
            errors.append(f"task {name}: success_at_end {at_end} must be a rate <= success_once (full horizon)")
    return errors


def _check_protocol(doc: dict, suite: str) -> list[str]:
    protocol = doc.get("protocol")
    if not isinstance(protocol, dict):
        return [f"protocol fields missing: {', '.join(PROTOCOL_FIELDS)}"]
    missing = [f for f in PROTOCOL_FIELDS if f not in protocol]
    if missing:
        return [f"protocol fields missing: {', '.join(missing)}"]
    errors = []
    robot = protocol["robot"]
    if robot not in ROBOTS:
        errors.append(f"protocol.robot {robot!r} is not one of: {', '.join(ROBOTS)}")
    if doc.get("robot") != robot:
        errors.append(f"robot {doc.get('robot')!r} != protocol.robot {robot!r}")
    presets = suite_presets(suite)
    if protocol["preset"] not in presets:
        errors.append(f"protocol.preset {protocol['preset']!r} is not one of: {', '.join(presets)} (suite {suite})")
    try:
        check_noise_mode(protocol["noise_mode"])
    except ValueError as error:
        errors.append(f"protocol.{error}")
    noise = protocol["pose_noise"]
    if not isinstance(noise, dict) or any(
        not is_number(noise.get(k)) or abs(noise[k] - v) > 1e-9 for k, v in POSE_NOISE.items()
    ):
        errors.append(f"protocol.pose_noise {noise} is not the protocol's 4 mm / 4 deg")
    env_id = suite_env(suite)
    limit = ENV_HORIZON_LIMITS[env_id]
    horizon, claimed_limit = protocol["horizon"], protocol["env_horizon_limit"]
    if claimed_limit != limit:
        errors.append(f"protocol.env_horizon_limit {claimed_limit!r} is not {env_id}'s limit {limit}")
    if not is_int(horizon) or horizon < 1:
        errors.append(f"protocol.horizon {horizon!r} must be a positive number of steps")
    elif horizon > limit:
        errors.append(f"protocol.horizon {horizon} is beyond the env limit {limit} ({env_id})")
    if protocol["reset_mode"] != RESET_MODE:
        errors.append(f"protocol.reset_mode {protocol['reset_mode']!r} is not {RESET_MODE!r}")
    episodes, wanted = protocol["episodes"], protocol_episodes(suite)
    if episodes != wanted:
        unit = "task" if suite == "fmb" else "step"
        errors.append(f"protocol.episodes {episodes!r} is not the protocol's {wanted} per {unit} (suite {suite})")
    tasks = doc.get("tasks") if isinstance(doc.get("tasks"), dict) else {}
    off = sorted(t for t, r in tasks.items() if isinstance(r, dict) and r.get("episodes") != episodes)
    if off:
        errors.append(f"tasks with other than protocol.episodes = {episodes!r} episodes: {', '.join(off)}")
    if not is_int(protocol["seed_start"]) or protocol["seed_start"] < 0:
        errors.append(f"protocol.seed_start {protocol['seed_start']!r} must be a non-negative integer")
    if protocol["until_success"] is not False:
        errors.append(
            f"protocol.until_success is {protocol['until_success']!r}: the protocol runs every episode to the horizon"
        )
    if protocol.get("step_success", STEP_SUCCESS) != STEP_SUCCESS:
        errors.append(f"protocol.step_success {protocol['step_success']!r} is not the protocol's {STEP_SUCCESS!r}")
    if doc.get("zero_shot", False) not in (True, False):
        errors.append(f"zero_shot {doc['zero_shot']!r} must be true or false")
    return errors


def _check_mean(doc: dict, with_interval: bool) -> list[str]:
    tasks = doc["tasks"]
    mean = sum(t["success_rate"] for t in tasks.values()) / len(tasks)
    claimed = doc.get("mean_success")
    if not is_number(claimed) or abs(claimed - mean) > 1e-9:
        return [f"mean_success {claimed} != mean of the task rates {mean}"]
    if not with_interval:
        return []
    _, low, high = stats.paired_bootstrap_mean([t["outcomes"] for t in tasks.values()])
    ci = doc.get("mean_ci95")
    if (
        not (isinstance(ci, list) and len(ci) == 2 and all(is_number(c) for c in ci))
        or abs(ci[0] - low) > BOOTSTRAP_TOLERANCE
        or abs(ci[1] - high) > BOOTSTRAP_TOLERANCE
    ):
        return [f"mean_ci95 {ci} is not the paired bootstrap interval of the outcomes [{low:.4f}, {high:.4f}]"]
    return []


def check_submission(doc: dict, root: Path = ROOT, load_checkpoints: bool = True) -> tuple[list[str], Trust]:
    """Everything wrong with one results document (empty when it is a valid submission), and its trust level.

    ``load_checkpoints`` opens a shipped checkpoint with ``torch.load(weights_only=True)`` and checks its config
    against the claim; the plain build skips that to stay free of torch (tests/test_imports.py), ``--check``,
    ``--verify``, ``--audit`` and the test suite do it."""
    if not isinstance(doc, dict):
        return ["not a JSON object"], Trust(SELF_REPORTED, "")
    version = doc.get("schema_version")
    if version not in (SCHEMA_VERSION, LEGACY_SCHEMA_VERSION):
        return [f"schema_version is {version!r}, expected {SCHEMA_VERSION}"], Trust(SELF_REPORTED, "")
    suite = doc.get("suite")
    known = suites()
    if suite not in known:
        return [f"suite {suite!r} is not one of: {', '.join(known)}"], Trust(SELF_REPORTED, "")
    legacy = version == LEGACY_SCHEMA_VERSION
    errors = check_tasks(doc, suite, outcomes_required=not legacy)
    if legacy:
        trust = Trust(LEGACY, "legacy, unranked: no protocol fields")
    else:
        errors += _check_protocol(doc, suite)
        for key in ("package_version", "checkpoint_sha256"):
            if key not in doc:
                errors.append(f"{key} missing")
        trust = Trust(SELF_REPORTED, "")
        if not errors:
            checkpoint_errors, trust = trust_of(doc, root, load_checkpoints)
            errors += checkpoint_errors
    if not errors:
        errors += _check_mean(doc, with_interval=not legacy)
    return errors, trust


def check_results(doc: dict, root: Path = ROOT) -> list[str]:
    """What is wrong with one results document (empty when it is a valid submission)."""
    return check_submission(doc, root)[0]


def read_json(path: Path) -> tuple[dict | None, str | None]:
    try:
        return json.loads(path.read_text()), None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        return None, f"{path.name}: not JSON ({error})"


def columns(doc: dict) -> dict[str, tuple[float, float, float]]:
    """The table's columns, ``name -> (rate, low, high)``: per task (per step for one assembly), or per assembly
    (mean step success and the pooled Wilson interval) for the ``assemblies`` suite."""
    tasks = doc["tasks"]
    if doc["suite"] == "assemblies":
        return {n: (a["mean_step_success"], *a["ci95"]) for n, a in assembly_summaries(tasks).items()}
    return {t: (tasks[t]["success_rate"], *tasks[t]["ci95"]) for t in suites()[doc["suite"]] if t in tasks}
