"""What this leaderboard measures itself: the verification of a claim on seeds nobody knew before it ran (salted
from the canonical weights), the record it writes to ``verified/``, and the comparison of the claim with it."""

from __future__ import annotations

import hashlib
import json
import math
import secrets
from collections.abc import Callable
from pathlib import Path

from leaderboard.checks import (
    PROTOCOL_FIELDS,
    ROOT,
    UNVERIFIED,
    Trust,
    check_submission,
    check_tasks,
    columns,
    is_hex,
    read_json,
)
from mani_assembly.evaluation import stats
from mani_assembly.evaluation.evaluate import evaluate
from mani_assembly.evaluation.results import verification_seed_start
from mani_assembly.hashing import file_sha256
from mani_assembly.protocol import (
    CHECKPOINT_KINDS,
    protocol_episodes,
)

VERIFICATION_SCHEMA_VERSION = 2  # 2: salted seeds from the canonical weights; 1 (unsalted, file-hash seeds) refused
SALT_HEX_DIGITS = 32  # secrets.token_hex(16): nobody, the submitter included, knows the seeds before --verify runs


def min_verification_episodes(suite: str) -> int:
    """The fewest episodes per task a verification may run: half the protocol's, so a re-measurement means something."""
    return math.ceil(protocol_episodes(suite) / 2)


# ------------------------------------------------------------------------------------------------- seeds
def seed_base(doc: dict, weights: str | None = None) -> str:
    """What a verification's seeds follow from before the salt: the canonical weights of a checkpoint policy
    (:func:`weights_sha256`), or the sha256 of a scripted policy's name and protocol."""
    if doc["policy"].partition(":")[0] in CHECKPOINT_KINDS:
        if not is_hex(weights, 64):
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


def measured_interval(result: dict) -> tuple[float, float, float]:
    """``(mean, low, high)`` of a results document (a claim or its re-measurement): the wider of the paired bootstrap
    interval and the pooled Wilson interval (the bootstrap collapses to a point on a few episodes or a perfect score;
    Wilson ignores the pairing)."""
    tasks = result["tasks"]
    mean, low, high = stats.paired_bootstrap_mean([t["outcomes"] for t in tasks.values()])
    wins, n = sum(t["successes"] for t in tasks.values()), sum(t["episodes"] for t in tasks.values())
    w_low, w_high = stats.wilson_interval(wins, n)
    return mean, min(low, w_low), max(high, w_high)


def difference_interval(claim: dict, result: dict) -> tuple[float, float]:
    """95 % interval of the claimed mean minus the re-measured one, from the two documents' own intervals
    (:func:`measured_interval`) as Newcombe's hybrid score interval combines two Wilson intervals: the claim is a
    sample too, so its noise counts as much as the re-run's. Testing the claimed mean against the re-run's interval
    alone flags about 1 honest entry in 6 for equal episode counts (1.96 / sqrt 2 standard errors of the
    difference), and every perfect claim whose re-run misses one episode."""
    return _difference(measured_interval(claim), measured_interval(result))


def _difference(claimed: tuple[float, float, float], measured: tuple[float, float, float]) -> tuple[float, float]:
    (c, c_low, c_high), (m, m_low, m_high) = claimed, measured
    return c - m - math.hypot(c - c_low, m_high - m), c - m + math.hypot(c_high - c, m - m_low)


def compare(claim: dict, result: dict) -> dict:
    """The claimed numbers against a re-measurement: the row is consistent when the interval of their difference
    (:func:`difference_interval`) holds 0; per column, whether the claimed rate lies in its re-measured Wilson
    interval (informative only: with 8 columns one falls outside by chance a third of the time)."""
    mean, low, high = remeasured = measured_interval(result)  # a bootstrap each: computed once
    diff_low, diff_high = _difference(measured_interval(claim), remeasured)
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
        "difference_ci95": [diff_low, diff_high],
        "consistent": diff_low - 1e-9 <= 0.0 <= diff_high + 1e-9,
        "episodes": episodes[0] if len(episodes) == 1 else episodes,
        "columns": per_column,
    }


# ------------------------------------------------------------------------------------------------- records
def _provenance_problem(record: dict, file: str, doc: dict, trust: Trust) -> str | None:
    """What is wrong with what a record says it is of (the file, policy, checkpoint and weights) and with the seed key
    it derived from them and its salt; None when nothing is."""
    schema = record.get("verification_schema")
    if schema != VERIFICATION_SCHEMA_VERSION:
        return (
            f"verification_schema is {schema!r}, expected {VERIFICATION_SCHEMA_VERSION} "
            "(salted seeds from the canonical weights): re-run build.py --verify"
        )
    if record.get("submission") != file:
        return f"submission {record.get('submission')!r} is not {file!r}"
    if record.get("policy") != doc["policy"]:
        return f"policy {record.get('policy')!r} is not the submission's {doc['policy']!r}"
    if record.get("checkpoint_sha256") != doc["checkpoint_sha256"]:
        return f"checkpoint_sha256 {record.get('checkpoint_sha256')!r} is not the submission's"
    salt = record.get("salt")
    if not is_hex(salt, SALT_HEX_DIGITS):
        return (
            f"salt {salt!r} is not a random salt of {SALT_HEX_DIGITS} hex digits: without one the submitter knows "
            "the verification seeds in advance; re-run build.py --verify"
        )
    weights = record.get("weights_sha256")
    checkpoint_policy = doc["policy"].partition(":")[0] in CHECKPOINT_KINDS
    if checkpoint_policy and not is_hex(weights, 64):
        return f"weights_sha256 {weights!r} is not a SHA-256 hex digest of the checkpoint's weights"
    if not checkpoint_policy and weights is not None:
        return f"weights_sha256 {weights!r} for the scripted policy {doc['policy']!r}: expected null"
    if trust.weights_sha256 is not None and weights != trust.weights_sha256:
        return f"weights_sha256 {weights} is not that of {trust.checkpoint}'s weights ({trust.weights_sha256})"
    key = seed_key(doc, salt, weights)
    if record.get("seed_key") != key:
        what = "weights" if checkpoint_policy else "policy and protocol"
        return f"seed_key {record.get('seed_key')!r} is not sha256(<{what}>:<salt>) = {key}"
    return None


def _record_result(record: dict, doc: dict, seed_start: int) -> list[str]:
    """What is wrong with the result a record holds: its tasks, its episodes, its protocol and its seeds."""
    result = record.get("result")
    if not isinstance(result, dict) or result.get("suite") != doc["suite"]:
        return ["result missing or of another suite"]
    errors = check_tasks(result, result["suite"], outcomes_required=True)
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


def check_record(record: dict, file: str, doc: dict, trust: Trust) -> list[str]:
    """What is wrong with ``verified/<file>`` (written by :func:`verify`) for the submission ``doc``.

    Everything the record says is re-derived: the seed key from the weights (or the policy and protocol) and the
    salt, the first seed from the key, the episode counts, the protocol. What it measured is checked by ``--audit``,
    which re-runs some of its episodes."""
    if not isinstance(record, dict):
        return ["not a JSON object"]
    problem = _provenance_problem(record, file, doc, trust)
    if problem:
        return [problem]
    seed_start = verification_seed_start(record["seed_key"])
    if record.get("seed_start") != seed_start:
        return [f"seed_start {record.get('seed_start')!r} is not the one the seed key gives ({seed_start})"]
    return _record_result(record, doc, seed_start)


# ------------------------------------------------------------------------------------------------- verification
class VerificationRefused(Exception):
    """A submission this leaderboard will not (or cannot) re-run; the message says why."""


def runnable_policy(trust: Trust, policy: str, root: Path) -> str:
    """The policy as ``evaluate`` loads it on this machine: a shipped checkpoint by its absolute path."""
    if trust.checkpoint is None:
        return policy
    return f"{policy.partition(':')[0]}:{root / trust.checkpoint}"


def _verifiable(path: Path, root: Path, episodes: int | None) -> tuple[dict, Trust, int]:
    """The submission at ``path``, its trust and the episodes per task to run; refuses what cannot be verified."""
    doc, problem = read_json(path)
    if problem:
        raise VerificationRefused(problem)
    problems, trust = check_submission(doc, root)
    if problems:
        raise VerificationRefused(f"{path.name}: " + "; ".join(problems))
    if trust.level != UNVERIFIED:
        raise VerificationRefused(f"{path.name}: {trust.level} ({trust.reason}): nothing this leaderboard can re-run")
    n = doc["protocol"]["episodes"] if episodes is None else int(episodes)
    least = min_verification_episodes(doc["suite"])
    if n < least:
        raise VerificationRefused(f"--episodes {n}: a verification runs at least {least} per task (half the protocol)")
    return doc, trust, n


def _fresh_seeds(name: str, doc: dict, trust: Trust, n: int, salt: str | None) -> tuple[str, str, int]:
    """``(salt, seed key, first seed)`` of a verification of ``n`` episodes per task: a fresh salt unless given."""
    salt = secrets.token_hex(SALT_HEX_DIGITS // 2) if salt is None else salt
    if not is_hex(salt, SALT_HEX_DIGITS):
        raise VerificationRefused(f"salt {salt!r} is not {SALT_HEX_DIGITS} hex digits")
    key = seed_key(doc, salt, trust.weights_sha256)
    seed_start = verification_seed_start(key)
    window, claimed = range(seed_start, seed_start + n), claimed_seeds(doc)
    if _overlap(window, claimed):  # about one salt in 10^7 for a claim on seeds 0..99: draw another
        raise VerificationRefused(
            f"{name}: the verification seeds {window.start}.. overlap the claim's {claimed.start}..: run again"
        )
    return salt, key, seed_start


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
    doc, trust, n = _verifiable(path, root, episodes)
    salt, key, seed_start = _fresh_seeds(path.name, doc, trust, n, salt)
    protocol = doc["protocol"]
    result = (evaluate_fn or evaluate)(
        policy=runnable_policy(trust, doc["policy"], root),
        suite=doc["suite"],
        episodes=n,
        robot=protocol["robot"],
        noise=1.0,  # the fraction of the 4 mm / 4 deg error: the protocol's full error
        workers=workers,
        max_steps=protocol["horizon"],
        tasks=None,  # every task of the suite
        until_success=False,  # full horizon: until_success is off-protocol
        preset=protocol["preset"],
        noise_mode=protocol["noise_mode"],
        seed_start=seed_start,
    )
    result = {**result, "policy": doc["policy"]}  # as the submission names it, not this machine's absolute path
    record = {
        "verification_schema": VERIFICATION_SCHEMA_VERSION,
        "submission": path.name,
        "submission_sha256": file_sha256(path),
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
