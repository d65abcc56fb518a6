"""The leaderboard: check the results files under ``leaderboard/submissions/``, re-run what can be re-run, rank it
within one protocol, and render ``LEADERBOARD.md`` and the static site ``leaderboard/site/``.

    python leaderboard/build.py                      # check everything, write LEADERBOARD.md and site/
    python leaderboard/build.py --check FILE         # check one results file, exit 1 with one line per problem
    python leaderboard/build.py --verify [FILE ...]  # re-evaluate on fresh salted seeds (default: every verifiable
                                                     # entry not verified yet), write verified/<name>.json, rebuild
        --episodes N   episodes per task of a verification (recorded; default: the protocol's, at least half of it)
    python leaderboard/build.py --audit K            # re-run K random episodes of every claim and every verified
                                                     # record; any outcome that differs refuses the board
        --audit-seed S fix the choice of episodes (default: drawn at random each time, and printed)

A submission is the JSON that ``mani-assembly evaluate ... --out FILE`` writes (``schema_version`` 2), unchanged, with
an optional top-level ``"name"`` (what the tables call it) and ``"zero_shot": true`` for a checkpoint evaluated under
another robot or protocol than the one it was trained with. One table per protocol (suite x robot x preset x noise
mode); only entries this leaderboard can re-run are ranked, verified ones first; self-reported entries are listed
apart, unranked, and so is every entry under the ``observation`` reading. Anything off-protocol is rejected (exit 1,
one line per reason, naming the file). Schema-1 files carry no protocol fields: they are listed, unranked, as legacy.
See leaderboard/README.md for the protocol, the verification records, the audit and what the badges mean.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import numbers
import random
import secrets
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from mani_assembly.evaluation import evaluate as ev
from mani_assembly.evaluation import stats
from mani_assembly.evaluation.protocol import (
    CHECKPOINT_KINDS,
    ENV_HORIZON_LIMITS,
    FLOOR_POLICIES,
    NOISE_MODES,
    POSE_NOISE,
    RESET_MODE,
    ROBOTS,
    SCRIPTED_POLICIES,
    check_noise_mode,
    is_ranked,
    protocol_episodes,
    suite_presets,
    suites,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(HERE) not in sys.path:  # html_site.py sits next to this script, which also runs as a plain script
    sys.path.insert(0, str(HERE))

SCHEMA_VERSION = 2
LEGACY_SCHEMA_VERSION = 1
VERIFICATION_SCHEMA_VERSION = 2  # 2: salted seeds from the canonical weights; 1 (unsalted, file-hash seeds) refused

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
SALT_HEX_DIGITS = 32  # secrets.token_hex(16): nobody, the submitter included, knows the seeds before --verify runs

# Trust levels, best first: how much of a row's claim this leaderboard has checked itself.
VERIFIED, FLAGGED, UNVERIFIED, SELF_REPORTED, LEGACY = "verified", "flagged", "unverified", "self-reported", "legacy"

# What a blind push (a 1 cm push along the insertion axis, reading no observation) scores under the observation
# reading where no blind_push entry measures it: (mean success, episodes), measured with evaluate.
BLIND_PUSH_OBSERVATION = {("fmb", "floating_panda_gripper", "paper", "observation"): (0.975, 40)}
OBSERVATION_REASON = (
    "a blind push that reads no observation passes this reading: it does not measure adaptation (rows not audited: "
    "an episode here depends on the episodes run before it)"
)


def min_verification_episodes(suite: str) -> int:
    """The fewest episodes per task a verification may run: half the protocol's, so a re-measurement means something."""
    return math.ceil(protocol_episodes(suite) / 2)


def suite_env(suite: str) -> str:
    return ev.task_env(suites()[suite][0])[0]


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _is_hex(value, digits: int) -> bool:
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
    actual = sha256_file(file)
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
def _check_tasks(doc: dict, suite: str, outcomes_required: bool) -> list[str]:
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
        if not _is_int(n) or not _is_int(k) or not 0 <= k <= n or n == 0:
            errors.append(f"task {name}: episodes/successes must be integers with 0 <= successes <= episodes")
            continue
        rate = task.get("success_rate")
        if not _is_number(rate) or abs(rate - k / n) > 1e-9:
            errors.append(f"task {name}: success_rate {rate} != successes/episodes = {k / n}")
        low, high = stats.wilson_interval(k, n)
        ci = task.get("ci95")
        if not (isinstance(ci, list) and len(ci) == 2 and all(_is_number(c) for c in ci)) or any(
            abs(a - b) > 1e-6 for a, b in zip(ci, (low, high))
        ):
            errors.append(f"task {name}: ci95 {ci} is not the Wilson interval [{low:.4f}, {high:.4f}]")
        if not outcomes_required:
            continue
        outcomes = task.get("outcomes")
        if not isinstance(outcomes, list) or not all(_is_int(o) and o in (0, 1) for o in outcomes):
            errors.append(f"task {name}: outcomes must be a list of 0/1, one per episode in seed order")
        elif len(outcomes) != n:
            errors.append(f"task {name}: {len(outcomes)} outcomes for {n} episodes")
        elif sum(outcomes) != k:
            errors.append(f"task {name}: outcomes sum to {sum(outcomes)}, successes is {k}")
        once, at_end = task.get("success_once"), task.get("success_at_end")
        if not _is_number(once) or abs(once - k / n) > 1e-9:
            errors.append(f"task {name}: success_once {once} != success_rate {k / n}")
        if not _is_number(at_end) or not 0 <= at_end <= k / n + 1e-9:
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
        not _is_number(noise.get(k)) or abs(noise[k] - v) > 1e-9 for k, v in POSE_NOISE.items()
    ):
        errors.append(f"protocol.pose_noise {noise} is not the protocol's 4 mm / 4 deg")
    env_id = suite_env(suite)
    limit = ENV_HORIZON_LIMITS[env_id]
    horizon, claimed_limit = protocol["horizon"], protocol["env_horizon_limit"]
    if claimed_limit != limit:
        errors.append(f"protocol.env_horizon_limit {claimed_limit!r} is not {env_id}'s limit {limit}")
    if not _is_int(horizon) or horizon < 1:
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
    if not _is_int(protocol["seed_start"]) or protocol["seed_start"] < 0:
        errors.append(f"protocol.seed_start {protocol['seed_start']!r} must be a non-negative integer")
    if protocol["until_success"] is not False:
        errors.append(
            f"protocol.until_success is {protocol['until_success']!r}: the protocol runs every episode to the horizon"
        )
    if doc.get("zero_shot", False) not in (True, False):
        errors.append(f"zero_shot {doc['zero_shot']!r} must be true or false")
    return errors


def _check_mean(doc: dict, with_interval: bool) -> list[str]:
    tasks = doc["tasks"]
    mean = sum(t["success_rate"] for t in tasks.values()) / len(tasks)
    claimed = doc.get("mean_success")
    if not _is_number(claimed) or abs(claimed - mean) > 1e-9:
        return [f"mean_success {claimed} != mean of the task rates {mean}"]
    if not with_interval:
        return []
    _, low, high = stats.paired_bootstrap_mean([t["outcomes"] for t in tasks.values()])
    ci = doc.get("mean_ci95")
    if (
        not (isinstance(ci, list) and len(ci) == 2 and all(_is_number(c) for c in ci))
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
    errors = _check_tasks(doc, suite, outcomes_required=not legacy)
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


# ------------------------------------------------------------------------------------------------- seeds
def seed_base(doc: dict, weights: str | None = None) -> str:
    """What a verification's seeds follow from before the salt: the canonical weights of a checkpoint policy
    (:func:`weights_sha256`), or the sha256 of a scripted policy's name and protocol."""
    if doc["policy"].partition(":")[0] in CHECKPOINT_KINDS:
        if not _is_hex(weights, 64):
            raise ValueError(f"a checkpoint policy's seeds need its weights_sha256, got {weights!r}")
        return weights
    scripted = {"policy": doc["policy"], "protocol": doc["protocol"]}
    canonical = json.dumps(scripted, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def seed_key(doc: dict, salt: str, weights: str | None = None) -> str:
    """The hex digest the verification seeds come from: sha256 of :func:`seed_base` and the salt."""
    return hashlib.sha256(f"{seed_base(doc, weights)}:{salt}".encode()).hexdigest()


def _overlap(first: range, second: range) -> bool:
    return first.start < second.stop and second.start < first.stop


def claimed_seeds(doc: dict) -> range:
    protocol = doc["protocol"]
    return range(protocol["seed_start"], protocol["seed_start"] + protocol["episodes"])


# ------------------------------------------------------------------------------------------------- comparison
def columns(doc: dict) -> dict[str, tuple[float, float, float]]:
    """The table's columns, ``name -> (rate, low, high)``: per task (per step for one assembly), or per assembly
    (mean step success and the pooled Wilson interval) for the ``assemblies`` suite."""
    tasks = doc["tasks"]
    if doc["suite"] == "assemblies":
        return {n: (a["mean_step_success"], *a["ci95"]) for n, a in ev.assembly_summaries(tasks).items()}
    return {t: (tasks[t]["success_rate"], *tasks[t]["ci95"]) for t in suites()[doc["suite"]] if t in tasks}


def measured_interval(result: dict) -> tuple[float, float, float]:
    """``(mean, low, high)`` of a re-measured result: the wider of the paired bootstrap interval and the pooled
    Wilson interval (the bootstrap collapses to a point on a few episodes; Wilson ignores the pairing)."""
    tasks = result["tasks"]
    mean, low, high = stats.paired_bootstrap_mean([t["outcomes"] for t in tasks.values()])
    wins, n = sum(t["successes"] for t in tasks.values()), sum(t["episodes"] for t in tasks.values())
    w_low, w_high = stats.wilson_interval(wins, n)
    return mean, min(low, w_low), max(high, w_high)


def compare(claim: dict, result: dict) -> dict:
    """The claimed numbers against a re-measurement: the row is consistent when the claimed mean lies inside the
    re-measured interval (:func:`measured_interval`); per column, whether the claimed rate lies in its Wilson
    interval (informative only: with 8 columns one falls outside by chance a third of the time)."""
    mean, low, high = measured_interval(result)
    measured = columns(result)
    per_column = {}
    for name, (rate, _, _) in columns(claim).items():
        m, m_low, m_high = measured[name]
        inside = m_low - 1e-9 <= rate <= m_high + 1e-9
        per_column[name] = {"claimed": rate, "measured": m, "ci95": [m_low, m_high], "inside": inside}
    episodes = sorted({t["episodes"] for t in result["tasks"].values()})
    return {
        "claimed_mean": claim["mean_success"],
        "measured_mean": mean,
        "measured_ci95": [low, high],
        "consistent": low - 1e-9 <= claim["mean_success"] <= high + 1e-9,
        "episodes": episodes[0] if len(episodes) == 1 else episodes,
        "columns": per_column,
    }


# ------------------------------------------------------------------------------------------------- records
def check_record(record: dict, file: str, doc: dict, trust: Trust) -> list[str]:
    """What is wrong with ``verified/<file>`` (written by :func:`verify`) for the submission ``doc``.

    Everything the record says is re-derived: the seed key from the weights (or the policy and protocol) and the
    salt, the first seed from the key, the episode counts, the protocol. What it measured is checked by ``--audit``,
    which re-runs some of its episodes."""
    if not isinstance(record, dict):
        return ["not a JSON object"]
    schema = record.get("verification_schema")
    if schema != VERIFICATION_SCHEMA_VERSION:
        return [
            f"verification_schema is {schema!r}, expected {VERIFICATION_SCHEMA_VERSION} "
            "(salted seeds from the canonical weights): re-run build.py --verify"
        ]
    if record.get("submission") != file:
        return [f"submission {record.get('submission')!r} is not {file!r}"]
    if record.get("policy") != doc["policy"]:
        return [f"policy {record.get('policy')!r} is not the submission's {doc['policy']!r}"]
    if record.get("checkpoint_sha256") != doc["checkpoint_sha256"]:
        return [f"checkpoint_sha256 {record.get('checkpoint_sha256')!r} is not the submission's"]
    salt = record.get("salt")
    if not _is_hex(salt, SALT_HEX_DIGITS):
        return [
            f"salt {salt!r} is not a random salt of {SALT_HEX_DIGITS} hex digits: without one the submitter knows "
            "the verification seeds in advance; re-run build.py --verify"
        ]
    weights = record.get("weights_sha256")
    checkpoint_policy = doc["policy"].partition(":")[0] in CHECKPOINT_KINDS
    if checkpoint_policy and not _is_hex(weights, 64):
        return [f"weights_sha256 {weights!r} is not a SHA-256 hex digest of the checkpoint's weights"]
    if not checkpoint_policy and weights is not None:
        return [f"weights_sha256 {weights!r} for the scripted policy {doc['policy']!r}: expected null"]
    if trust.weights_sha256 is not None and weights != trust.weights_sha256:
        return [f"weights_sha256 {weights} is not that of {trust.checkpoint}'s weights ({trust.weights_sha256})"]
    key = seed_key(doc, salt, weights)
    if record.get("seed_key") != key:
        what = "weights" if checkpoint_policy else "policy and protocol"
        return [f"seed_key {record.get('seed_key')!r} is not sha256(<{what}>:<salt>) = {key}"]
    seed_start = ev.verification_seed_start(key)
    if record.get("seed_start") != seed_start:
        return [f"seed_start {record.get('seed_start')!r} is not the one the seed key gives ({seed_start})"]
    result = record.get("result")
    if not isinstance(result, dict) or result.get("suite") != doc["suite"]:
        return ["result missing or of another suite"]
    errors = _check_tasks(result, result["suite"], outcomes_required=True)
    if errors:
        return [f"result: {e}" for e in errors]
    if result.get("policy") != doc["policy"]:
        return [f"result.policy {result.get('policy')!r} is not the submission's {doc['policy']!r}"]
    counts = {t["episodes"] for t in result["tasks"].values()}
    if len(counts) != 1:
        return [f"result: every task needs the same episodes (paired seeds), got {sorted(counts)}"]
    (episodes,) = counts
    least = min_verification_episodes(doc["suite"])
    if record.get("episodes") != episodes:
        return [f"episodes {record.get('episodes')!r} is not the result's {episodes} per task"]
    if episodes < least:
        return [f"result has {episodes} episodes per task: a verification runs at least {least} (half the protocol's)"]
    mine, theirs = doc["protocol"], result.get("protocol") or {}
    differ = [k for k in PROTOCOL_FIELDS if k not in ("episodes", "seed_start") and theirs.get(k) != mine.get(k)]
    if differ:
        return [f"result was measured under another protocol ({', '.join(differ)} differ)"]
    if theirs.get("seed_start") != seed_start or theirs.get("episodes") != episodes:
        seeds = f"{theirs.get('seed_start')!r}, {theirs.get('episodes')!r} episodes"
        return [f"result's seeds ({seeds}) are not the record's ({seed_start}, {episodes} episodes)"]
    window, claimed = range(seed_start, seed_start + episodes), claimed_seeds(doc)
    if _overlap(window, claimed):
        return [f"verification seeds {window.start}..{window.stop - 1} overlap the claim's {claimed.start}.."]
    return []


# ------------------------------------------------------------------------------------------------- entries
@dataclass
class Entry:
    """One valid submission file: its document, trust and (when re-run) its verification."""

    file: str
    doc: dict
    trust: Trust
    sha256: str  # of the submission file's bytes: a verification is of exactly this file
    verification: dict | None = None
    stale: bool = False  # a verification exists but of an earlier version of the file

    @property
    def name(self) -> str:
        return str(self.doc.get("name") or Path(self.file).stem)

    @property
    def legacy(self) -> bool:
        return self.trust.level == LEGACY

    @property
    def floor(self) -> bool:
        """A sanity floor (blind push, random): shown beside the entries, never ranked among them."""
        return not self.legacy and self.doc.get("policy") in FLOOR_POLICIES

    @property
    def key(self) -> tuple[str, ...]:
        """The protocol it is measured under: (suite, robot, preset, noise_mode); (suite,) for legacy files."""
        if self.legacy:
            return (self.doc["suite"],)
        p = self.doc["protocol"]
        return (self.doc["suite"], p["robot"], p["preset"], p["noise_mode"])

    @cached_property  # a bootstrap: computed once (load_submissions sets verification and stale before any use)
    def comparison(self) -> dict | None:
        return None if self.verification is None or self.stale else compare(self.doc, self.verification["result"])

    @property
    def status(self) -> str:
        if self.trust.level != UNVERIFIED:
            return self.trust.level
        comparison = self.comparison
        if comparison is None:
            return UNVERIFIED
        return VERIFIED if comparison["consistent"] else FLAGGED


def _read_json(path: Path) -> tuple[dict | None, str | None]:
    try:
        return json.loads(path.read_text()), None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        return None, f"{path.name}: not JSON ({error})"


def load_submissions(
    folder: Path, verified: Path | None = None, root: Path = ROOT, load_checkpoints: bool = True
) -> tuple[list[Entry], list[str]]:
    """Every valid file in ``folder`` as an :class:`Entry` (with its ``verified/`` record when there is one), and
    one error line per problem, naming the file."""
    verified = verified if verified is not None else folder.parent / "verified"
    entries, errors = [], []
    for path in sorted(folder.glob("*.json")):
        doc, problem = _read_json(path)
        if problem:
            errors.append(problem)
            continue
        problems, trust = check_submission(doc, root, load_checkpoints)
        if problems:
            errors += [f"{path.name}: {p}" for p in problems]
            continue
        entry = Entry(path.name, doc, trust, sha256_file(path))
        record_path = verified / path.name
        if record_path.is_file():
            record, problem = _read_json(record_path)
            if problem:
                errors.append(f"verified/{problem}")
                continue
            if trust.level != UNVERIFIED:
                errors.append(f"verified/{path.name}: {path.name} is {trust.level}, it cannot have a verification")
                continue
            bad = check_record(record, path.name, doc, trust)
            if bad:
                errors += [f"verified/{path.name}: {p}" for p in bad]
                continue
            entry.verification, entry.stale = record, record.get("submission_sha256") != entry.sha256
        entries.append(entry)
    if verified.is_dir():
        names = {p.name for p in folder.glob("*.json")}
        errors += [
            f"verified/{p.name}: no submission {p.name}" for p in sorted(verified.glob("*.json")) if p.name not in names
        ]
    return entries, errors


# ------------------------------------------------------------------------------------------------- tables
RANKED, UNRANKED, SELF_REPORTED_TABLE, LEGACY_TABLE = "ranked", "unranked", "self-reported", "legacy"
TABLE_KINDS = (RANKED, UNRANKED, SELF_REPORTED_TABLE, LEGACY_TABLE)  # the order the tables are shown in
STATUS_TIERS = {VERIFIED: 0, UNVERIFIED: 1, FLAGGED: 2}  # within a ranked table: re-measured first, contradicted last
FLOOR = "floor"


@dataclass
class Row:
    rank: str  # a number in a ranked table, "floor" for a floor, "–" where nothing is ranked
    entry: Entry
    note: str
    cells: list[tuple[float, float, float]]
    cell_flags: list[bool | None]  # per column: claimed rate inside the re-measured interval (None: not re-run)


@dataclass
class Table:
    kind: str  # one of TABLE_KINDS
    key: tuple[str, ...]  # the protocol, (suite,) for legacy
    columns: list[str]
    rows: list[Row] = field(default_factory=list)
    blind_push: str = ""  # unranked (observation) tables: what a blind push scores there

    @property
    def legacy(self) -> bool:
        return self.kind == LEGACY_TABLE

    @property
    def ranked(self) -> bool:
        return self.kind == RANKED

    @property
    def remeasured(self) -> bool:
        """Whether the rows can carry a re-measurement (a column for it)."""
        return self.kind in (RANKED, UNRANKED)

    @property
    def suite(self) -> str:
        return self.key[0]

    @property
    def title(self) -> str:
        if self.legacy:
            return f"{self.suite} (legacy, unranked: no protocol fields)"
        suite, robot, preset, noise_mode = self.key
        title = f"{suite} · {robot} · preset {preset} · noise {noise_mode}"
        return (
            title
            + {RANKED: "", UNRANKED: " (unranked)", SELF_REPORTED_TABLE: " · self-reported (not ranked)"}[self.kind]
        )

    @property
    def slug(self) -> str:
        prefix = () if self.ranked else (self.kind,)
        return "-".join((*prefix, *self.key)).replace("_", "-").replace("/", "-")

    @property
    def protocol_line(self) -> str:
        if self.legacy:
            return "schema 1 results: no preset, noise mode, horizon or seeds recorded, and no per-episode outcomes"
        unit, geometry = ("task", "board") if self.suite == "fmb" else ("step", "joint")
        env = suite_env(self.suite)
        return (
            f"{len(suites()[self.suite])} {unit}s of {env}, {protocol_episodes(self.suite)} seeded episodes per "
            f"{unit}, pose error 4 mm / 4 deg in the {self.key[3].replace('_', '-')} mode, "
            f"{geometry} preset {self.key[2]}, "
            f"horizon up to {ENV_HORIZON_LIMITS[env]} steps, nominal resets, full-horizon episodes"
        )

    @property
    def ranking_line(self) -> str:
        """How the rows are ordered, or why they are not ranked."""
        if self.kind == RANKED:
            return (
                "Ranked by claimed mean success among the entries this leaderboard can re-run: verified rows first, "
                "then rows not re-run yet, then flagged ones; floors (blind push, random) below, unranked"
            )
        if self.kind == UNRANKED:
            return f"Unranked. Blind push: {self.blind_push}; {OBSERVATION_REASON}"
        if self.kind == SELF_REPORTED_TABLE:
            return "Not ranked: nothing here can be re-run by this leaderboard, the numbers are the submitters'"
        return "Not ranked: no protocol recorded"


def _table_kind(entry: Entry) -> str:
    if entry.legacy:
        return LEGACY_TABLE
    if entry.trust.level == SELF_REPORTED:
        return SELF_REPORTED_TABLE
    return RANKED if is_ranked(entry.key[3]) else UNRANKED


def _order(table: Table) -> tuple:
    suite_names = list(suites())
    position = (TABLE_KINDS.index(table.kind), suite_names.index(table.suite))
    if table.legacy:
        return position
    _, robot, preset, noise_mode = table.key
    return (*position, ROBOTS.index(robot), suite_presets(table.suite).index(preset), NOISE_MODES.index(noise_mode))


def _note(entry: Entry) -> str:
    if entry.legacy:
        episodes = min(t["episodes"] for t in entry.doc["tasks"].values())
        noise = entry.doc.get("pose_noise", {}).get("position_m", 0.0) * 1000
        return f"{entry.doc.get('robot', '?')}, {episodes} episodes per task, {noise:.0f} mm noise"
    notes = []
    if entry.floor:
        notes.append("floor: a scripted controller no benchmark should let pass")
    if entry.doc.get("zero_shot") is True:
        notes.append("zero-shot transfer: trained under another robot or protocol")
    protocol = entry.doc["protocol"]
    if protocol["horizon"] < protocol["env_horizon_limit"]:
        notes.append(f"horizon {protocol['horizon']} of {protocol['env_horizon_limit']}")
    if entry.trust.level == SELF_REPORTED:
        notes.append(entry.trust.reason)
    elif entry.stale:
        notes.append("verification is of an earlier version of this file")
    return "; ".join(notes)


def _blind_push_line(key: tuple[str, ...], entries: list[Entry]) -> str:
    pushes = [e for e in entries if e.key == key and e.doc.get("policy") == "blind_push"]
    if pushes:
        best = max(pushes, key=lambda e: e.doc["mean_success"])
        return f"{best.doc['mean_success']:.3f} mean success (entry {best.name})"
    if key in BLIND_PUSH_OBSERVATION:
        mean, episodes = BLIND_PUSH_OBSERVATION[key]
        return f"{mean:.3f} mean success (measured over {episodes} episodes)"
    return "not measured for this protocol (submit a blind_push entry)"


def _rank_rows(table: Table) -> None:
    """Order the rows; number them in a ranked table (equal tier and mean share a rank), floors last."""
    if not table.ranked:
        table.rows.sort(key=lambda r: (-r.entry.doc["mean_success"], r.entry.name))
        for row in table.rows:
            row.rank = "–"
        return
    table.rows.sort(
        key=lambda r: (r.entry.floor, STATUS_TIERS[r.entry.status], -r.entry.doc["mean_success"], r.entry.name)
    )
    previous, rank = None, 0
    for i, row in enumerate(table.rows, 1):
        if row.entry.floor:
            row.rank = FLOOR
            continue
        place = (STATUS_TIERS[row.entry.status], row.entry.doc["mean_success"])
        if place != previous:
            rank, previous = i, place
        row.rank = str(rank)


def tables(entries: list[Entry]) -> list[Table]:
    """One table per protocol and kind: the ranked readings (``in_hand`` first, then ``hidden``), then the unranked
    ``observation`` tables, then the self-reported entries, then one legacy table per suite."""
    out: dict[tuple, Table] = {}
    for entry in entries:
        kind = _table_kind(entry)
        if (kind, entry.key) not in out:
            blind_push = _blind_push_line(entry.key, entries) if kind == UNRANKED else ""
            out[kind, entry.key] = Table(kind, entry.key, list(columns(entry.doc)), blind_push=blind_push)
        out[kind, entry.key].rows.append(Row("", entry, _note(entry), [], []))
    for table in out.values():
        _rank_rows(table)
        for row in table.rows:
            cols = columns(row.entry.doc)
            row.cells = [cols[c] for c in table.columns]
            comparison = row.entry.comparison
            flags = comparison["columns"] if comparison else {}
            row.cell_flags = [flags[c]["inside"] if c in flags else None for c in table.columns]
    return sorted(out.values(), key=_order)


def _md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _badge_md(entry: Entry) -> str:
    status = entry.status
    if status == FLAGGED:
        return "**flagged**: claim outside the re-measured interval"
    return "not re-run" if status == UNVERIFIED else status


def _remeasured(entry: Entry) -> str:
    comparison = entry.comparison
    if comparison is None:
        return "–"
    low, high = comparison["measured_ci95"]
    seeds = entry.verification["seed_start"]
    return f"{comparison['measured_mean']:.2f} [{low:.2f}, {high:.2f}] ({comparison['episodes']}/task, seeds {seeds}+)"


def render_markdown(board: list[Table]) -> str:
    """The markdown leaderboard: the ranked tables, the unranked readings, the self-reported entries, legacy."""
    lines = [
        "# Leaderboard",
        "",
        "Generated by `python leaderboard/build.py` from `leaderboard/submissions/` (and `leaderboard/verified/`);",
        "the same tables with charts: `leaderboard/site/index.html`. What the protocol is and what the status",
        "column means: [README.md](README.md). Only entries this leaderboard can re-run are ranked, verified ones",
        "first; the `observation` reading and self-reported entries are listed apart, never ranked.",
        "",
    ]
    if not board:
        lines += ["No submissions yet.", ""]
    for table in board:
        lines += [f"## {table.title}", "", table.protocol_line + ".", "", table.ranking_line + ".", ""]
        cols = table.columns
        head = "| # | entry | status | " + " | ".join(cols)
        if table.legacy:
            lines += [head + " | mean |", "|---" * (len(cols) + 4) + "|"]
        elif table.remeasured:
            lines += [head + " | mean [95% CI] | re-measured |", "|---" * (len(cols) + 5) + "|"]
        else:
            lines += [head + " | mean [95% CI] |", "|---" * (len(cols) + 4) + "|"]
        for row in table.rows:
            doc = row.entry.doc
            name = _md(row.entry.name) + (f" ({_md(row.note)})" if row.note else "")
            cells = [
                f"{rate:.2f}" + ("" if flag is not False else " ⚠")
                for (rate, *_), flag in zip(row.cells, row.cell_flags)
            ]
            line = f"| {row.rank} | {name} | {_badge_md(row.entry)} | " + " | ".join(cells)
            if table.legacy:
                line += f" | **{doc['mean_success']:.2f}** |"
            else:
                low, high = doc["mean_ci95"]
                line += f" | **{doc['mean_success']:.2f}** [{low:.2f}, {high:.2f}] |"
                if table.remeasured:
                    line += f" {_remeasured(row.entry)} |"
            lines.append(line)
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------- verification
class VerificationRefused(Exception):
    """A submission this leaderboard will not (or cannot) re-run; the message says why."""


def _runnable_policy(trust: Trust, policy: str, root: Path) -> str:
    """The policy as ``evaluate`` loads it on this machine: a shipped checkpoint by its absolute path."""
    if trust.checkpoint is None:
        return policy
    return f"{policy.partition(':')[0]}:{root / trust.checkpoint}"


def verify(
    path: Path,
    verified: Path,
    root: Path = ROOT,
    episodes: int | None = None,
    workers: int = 2,
    salt: str | None = None,
    evaluate_fn: Callable[..., dict] | None = None,
) -> dict:
    """Re-evaluate the submission at ``path`` under its own protocol on seeds nobody knew before this call, with
    ``episodes`` per task (default: the protocol's), and write ``verified/<file>``.

    The seeds follow from the canonical weights (or the policy and protocol) and ``salt``, by default a fresh
    ``secrets.token_hex(16)``: recorded after the run, so anyone can re-derive them, nobody could tune on them.
    Refuses (:class:`VerificationRefused`) an invalid submission, a legacy or self-reported one, a checkpoint that
    is not weights-only, fewer episodes than :func:`min_verification_episodes`. Returns the written record."""
    doc, problem = _read_json(path)
    if problem:
        raise VerificationRefused(problem)
    problems, trust = check_submission(doc, root)
    if problems:
        raise VerificationRefused(f"{path.name}: " + "; ".join(problems))
    if trust.level != UNVERIFIED:
        raise VerificationRefused(f"{path.name}: {trust.level} ({trust.reason}): nothing this leaderboard can re-run")
    protocol = doc["protocol"]
    n = protocol["episodes"] if episodes is None else int(episodes)
    least = min_verification_episodes(doc["suite"])
    if n < least:
        raise VerificationRefused(f"--episodes {n}: a verification runs at least {least} per task (half the protocol)")
    salt = secrets.token_hex(SALT_HEX_DIGITS // 2) if salt is None else salt
    if not _is_hex(salt, SALT_HEX_DIGITS):
        raise VerificationRefused(f"salt {salt!r} is not {SALT_HEX_DIGITS} hex digits")
    key = seed_key(doc, salt, trust.weights_sha256)
    seed_start = ev.verification_seed_start(key)
    window, claimed = range(seed_start, seed_start + n), claimed_seeds(doc)
    if _overlap(window, claimed):  # about one salt in 10^7 for a claim on seeds 0..99: draw another
        raise VerificationRefused(
            f"{path.name}: the verification seeds {window.start}.. overlap the claim's {claimed.start}..: run again"
        )
    result = (evaluate_fn or ev.evaluate)(
        _runnable_policy(trust, doc["policy"], root),
        doc["suite"],
        n,
        protocol["robot"],
        1.0,  # the fraction of the 4 mm / 4 deg error: the protocol's full error
        workers,
        protocol["horizon"],
        None,  # every task of the suite
        False,  # full horizon: until_success is off-protocol
        preset=protocol["preset"],
        noise_mode=protocol["noise_mode"],
        seed_start=seed_start,
    )
    result = {**result, "policy": doc["policy"]}  # as the submission names it, not this machine's absolute path
    record = {
        "verification_schema": VERIFICATION_SCHEMA_VERSION,
        "submission": path.name,
        "submission_sha256": sha256_file(path),
        "policy": doc["policy"],
        "checkpoint_sha256": doc["checkpoint_sha256"],
        "weights_sha256": trust.weights_sha256,
        "salt": salt,
        "seed_key": key,
        "seed_start": seed_start,
        "episodes": n,
        "protocol_episodes": protocol["episodes"],
        "comparison": compare(doc, result),
        "result": result,
    }
    problems = check_record(record, path.name, doc, trust)
    if problems:
        raise RuntimeError(f"evaluate ran another protocol than asked: {'; '.join(problems)}")
    verified.mkdir(parents=True, exist_ok=True)
    (verified / path.name).write_text(json.dumps(record, indent=2) + "\n")
    return record


# ------------------------------------------------------------------------------------------------- the audit
@dataclass(frozen=True)
class AuditEpisode:
    """One claimed episode to re-run: ``source`` is the file that claims ``outcome`` for (task, seed)."""

    source: str
    policy: str  # as evaluate loads it here
    protocol: dict
    task: str
    seed: int
    outcome: int


def _last_outcome(policy: str, protocol: dict, task: str, first_seed: int, last_seed: int) -> int:
    """The outcome (1: success at any step) of ``last_seed`` after the episodes ``first_seed..`` before it, all in
    one fresh env of ``task`` under ``protocol``, with the full error."""
    row = ev.evaluate_task(
        task,
        policy,
        last_seed - first_seed + 1,
        protocol["robot"],
        1.0,
        protocol["horizon"],
        False,
        protocol["preset"],
        protocol["noise_mode"],
        first_seed,
    )
    return int(row["outcomes"][-1])


def run_episode(policy: str, protocol: dict, task: str, seed: int) -> int:
    """The outcome of one episode run alone in a fresh env: what the claim measured, unless PhysX's solver state
    from the episodes before it in the claim flipped it (:func:`replay_episode`)."""
    return _last_outcome(policy, protocol, task, seed, seed)


def replay_episode(policy: str, protocol: dict, task: str, seed: int) -> int:
    """The outcome of ``seed`` re-run after the episodes before it in its results (seeds from ``seed_start``), in
    one env, as the evaluation that claimed it ran them. PhysX keeps solver state across resets, so an episode run
    alone can end a fraction of a millimetre from the same episode run after others, and on a knife edge that flips
    its outcome; the replay repeats the claim's own history and with it the outcome."""
    return _last_outcome(policy, protocol, task, protocol["seed_start"], seed)


def _claimed_episodes(source: str, policy: str, result: dict) -> list[AuditEpisode]:
    protocol = result["protocol"]
    return [
        AuditEpisode(source, policy, protocol, task, protocol["seed_start"] + i, outcome)
        for task, row in result["tasks"].items()
        for i, outcome in enumerate(row["outcomes"])
    ]


def audit_sample(entries: list[Entry], per_source: int, rng: random.Random, root: Path = ROOT) -> list[AuditEpisode]:
    """``per_source`` episodes drawn by ``rng`` from every re-runnable claim and from every verified record of a
    ranked reading. Entries under an unranked reading (``observation``) are not audited: their episodes depend on the
    episodes run before them in the same env, so a re-run alone need not repeat them; they are never ranked."""
    chosen = []
    for entry in entries:
        if entry.trust.level != UNVERIFIED or not is_ranked(entry.doc["protocol"]["noise_mode"]):
            continue
        policy = _runnable_policy(entry.trust, entry.doc["policy"], root)
        sources = [(entry.file, entry.doc)]
        if entry.verification is not None:
            sources.append((f"verified/{entry.file}", entry.verification["result"]))
        for source, result in sources:
            episodes = _claimed_episodes(source, policy, result)
            chosen += rng.sample(episodes, min(per_source, len(episodes)))
    return chosen


def audit(
    entries: list[Entry],
    per_source: int,
    audit_seed: int | None = None,
    root: Path = ROOT,
    run: Callable[[str, dict, str, int], int] = run_episode,
    replay: Callable[[str, dict, str, int], int] | None = None,
) -> list[str]:
    """Re-run ``per_source`` randomly chosen episodes of every claim and record; one line per outcome that differs.

    The choice is random each time (``audit_seed`` None: drawn with :mod:`secrets`, and printed): a submitter cannot
    know which of the claimed episodes will be re-run, so any fabricated outcome risks being the one. An episode is
    re-run alone first; one whose outcome differs is re-run after its predecessors (``replay``, default
    :func:`replay_episode` for the real ``run``), and only a difference that survives the replay is a mismatch."""
    replay = replay or (replay_episode if run is run_episode else run)
    audit_seed = secrets.randbits(32) if audit_seed is None else audit_seed
    chosen = audit_sample(entries, per_source, random.Random(audit_seed), root)
    print(f"audit: re-running {len(chosen)} episode(s) (--audit-seed {audit_seed})")
    mismatches = []
    for episode in chosen:
        outcome = run(episode.policy, episode.protocol, episode.task, episode.seed)
        if outcome != episode.outcome:
            outcome = replay(episode.policy, episode.protocol, episode.task, episode.seed)
        if outcome != episode.outcome:
            mismatches.append(
                f"{episode.source}: audit: task {episode.task}, seed {episode.seed}: claimed {episode.outcome}, "
                f"re-run {outcome}"
            )
    return mismatches


# ------------------------------------------------------------------------------------------------- the command
def build(
    submissions: Path,
    verified: Path,
    out: Path | None,
    site: Path | None,
    root: Path = ROOT,
    load_checkpoints: bool = True,
    audit_episodes: int = 0,
    audit_seed: int | None = None,
    run: Callable[[str, dict, str, int], int] = run_episode,
) -> int:
    """Check every submission (and audit ``audit_episodes`` episodes of each claim and record), then write the
    markdown and the site; 1, and nothing written, if any file is rejected or any audited outcome differs."""
    entries, errors = load_submissions(submissions, verified, root, load_checkpoints or audit_episodes > 0)
    if not errors and audit_episodes > 0:
        errors = audit(entries, audit_episodes, audit_seed, root, run)
    for e in errors:
        print(e, file=sys.stderr)
    if errors:
        return 1
    board = tables(entries)
    if out is not None:
        out.write_text(render_markdown(board))
        print(f"wrote {out} ({len(entries)} entries, {len(board)} tables)")
    if site is not None:
        import html_site

        curves = root / "baselines" / "checkpoints" / "learning_curves.png"
        html_site.write_site(board, site, learning_curves=curves if curves.is_file() else None)
        print(f"wrote {site}/index.html")
    return 0


def _check_one(path: Path, root: Path) -> int:
    doc, problem = _read_json(path)
    problems, trust = ([problem], None) if problem else check_submission(doc, root)
    for p in problems:
        print(f"{path}: {p}", file=sys.stderr)
    if problems:
        print(f"{path}: invalid")
        return 1
    print(f"{path}: valid, {trust.level if trust.level != UNVERIFIED else 'verifiable'} ({trust.reason})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", type=Path, default=None, help="check one results file and exit")
    parser.add_argument("--verify", type=Path, nargs="*", default=None, metavar="FILE", help="re-run submissions")
    parser.add_argument("--episodes", type=int, default=None, help="--verify: episodes per task (default: protocol)")
    parser.add_argument("--workers", type=int, default=2, help="--verify: worker processes")
    parser.add_argument("--force", action="store_true", help="--verify (no FILE): also re-run verified entries")
    parser.add_argument("--audit", type=int, default=0, metavar="K", help="re-run K episodes of each claim and record")
    parser.add_argument("--audit-seed", type=int, default=None, help="--audit: fix the choice of episodes")
    parser.add_argument("--submissions", type=Path, default=HERE / "submissions")
    parser.add_argument("--verified", type=Path, default=HERE / "verified")
    parser.add_argument("--out", type=Path, default=HERE / "LEADERBOARD.md")
    parser.add_argument("--site", type=Path, default=HERE / "site")
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkpoint paths are relative to it")
    args = parser.parse_args(argv)
    if args.audit < 0:
        parser.error(f"--audit {args.audit}: the number of episodes per claim must be >= 0")
    if args.check:
        return _check_one(args.check, args.root)
    refused = 0
    if args.verify is not None:
        files = args.verify
        if not files:
            entries, _ = load_submissions(args.submissions, args.verified, args.root)
            files = [
                args.submissions / e.file
                for e in entries
                if e.trust.level == UNVERIFIED and (args.force or e.verification is None or e.stale)
            ]
            print(f"verifying {len(files)} submission(s)" + ("" if files else ": none left to verify"))
        for path in files:
            try:
                record = verify(path, args.verified, args.root, args.episodes, args.workers)
            except VerificationRefused as error:
                print(f"refused: {error}", file=sys.stderr)
                refused += 1
                continue
            c = record["comparison"]
            print(
                f"{path.name}: claimed {c['claimed_mean']:.3f}, re-measured {c['measured_mean']:.3f} "
                f"[{c['measured_ci95'][0]:.3f}, {c['measured_ci95'][1]:.3f}] on {record['episodes']} episodes per "
                f"task from seed {record['seed_start']}: {'consistent' if c['consistent'] else 'FLAGGED'}"
            )
    # The plain build leaves the weights-only loads to --check, --verify, --audit and the tests: it stays free of torch.
    status = build(
        args.submissions,
        args.verified,
        args.out,
        args.site,
        args.root,
        load_checkpoints=args.verify is not None,
        audit_episodes=args.audit,
        audit_seed=args.audit_seed,
    )
    return 1 if refused else status


if __name__ == "__main__":
    sys.exit(main())
