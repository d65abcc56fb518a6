"""The leaderboard: check the results files under ``leaderboard/submissions/``, rank them within one protocol, re-run
the ones that can be re-run, and render ``LEADERBOARD.md`` and the static site ``leaderboard/site/``.

    python leaderboard/build.py                      # check everything, write LEADERBOARD.md and site/
    python leaderboard/build.py --check FILE         # check one results file, exit 1 with one line per problem
    python leaderboard/build.py --verify [FILE ...]  # re-evaluate on fresh seeds (default: every verifiable entry
                                                     # not verified yet), write verified/<name>.json, rebuild
        --episodes N   episodes per task for a quicker verification (recorded; default: the protocol's)
        --salt TEXT    mixed into the verification seeds (recorded), for seeds nobody could compute beforehand

A submission is the JSON that ``mani-assembly evaluate ... --out FILE`` writes (``schema_version`` 2), unchanged,
with an optional top-level ``"name"`` (what the tables call it). Entries are ranked by ``mean_success`` (success at
any step, averaged over the suite's tasks) within one protocol: one table per suite x robot x preset x noise mode.
Anything off-protocol is rejected (exit 1, one line per reason, naming the file). Schema-1 files carry no protocol
fields: they are listed, unranked, as legacy. See leaderboard/README.md for the protocol and what the badges mean.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import numbers
import sys
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from mani_assembly.evaluation import evaluate as ev
from mani_assembly.evaluation import stats
from mani_assembly.pose_noise import BENCHMARK_NOISE_MODE, NOISE_MODES, POSE_NOISE, check_noise_mode

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(HERE) not in sys.path:  # html_site.py sits next to this script, which also runs as a plain script
    sys.path.insert(0, str(HERE))

SCHEMA_VERSION = 2
LEGACY_SCHEMA_VERSION = 1
VERIFICATION_SCHEMA_VERSION = 1

# ------------------------------------------------------------------------------------------------- the protocol
ROBOTS = ("panda", "floating_panda_gripper", "xarm7")
FMB_EPISODES = 100  # per peg
ASSEMBLY_STEP_EPISODES = 50  # per step: the assembly suites have 30 steps, 50 episodes each is the CPU's budget
ENV_HORIZON_LIMITS = {"FMBPegInsert-v1": 100, "AssemblyStep-v1": 100}  # their registered max_episode_steps
RESET_MODE = "nominal"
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
BOOTSTRAP_TOLERANCE = 0.02  # mean_ci95 vs our recomputation: room for another bootstrap seed or resample count
SCRIPTED_POLICIES = ("motion_tracking",)
CHECKPOINT_KINDS = ("ppo", "hybrid")

# Trust levels, best first: how much of a row's claim this leaderboard has checked itself.
VERIFIED, FLAGGED, UNVERIFIED, SELF_REPORTED, LEGACY = "verified", "flagged", "unverified", "self-reported", "legacy"


def protocol_episodes(suite: str) -> int:
    return FMB_EPISODES if suite == "fmb" else ASSEMBLY_STEP_EPISODES


def suite_env(suite: str) -> str:
    return ev.task_env(ev.suites()[suite][0])[0]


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


# ------------------------------------------------------------------------------------------------- trust
@dataclass(frozen=True)
class Trust:
    """Whether this leaderboard can re-run an entry: ``level`` is ``unverified`` (it can: a shipped weights-only
    checkpoint or a scripted policy), ``self-reported`` (it cannot, ``reason`` says why) or ``legacy``."""

    level: str
    reason: str
    checkpoint: str | None = None  # repo-relative path of a shipped checkpoint


def weights_only_problem(path: Path, shown: str | None = None) -> str | None:
    """Why ``path`` is refused as a checkpoint (None when it loads with ``weights_only=True`` and looks like a
    policy). Nothing in it is executed: the weights-only unpickler rejects any global outside tensors and
    containers before building it."""
    import torch

    shown = shown or str(path)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # UnpicklingError for code, RuntimeError/EOFError for a broken file
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        detail = next((line for line in lines if "WeightsUnpickler error" in line), lines[0] if lines else "")
        detail = detail.split(". Please use", 1)[0]  # drop torch's advice to allowlist the global
        return (
            f"checkpoint {shown} is not weights-only: torch.load(weights_only=True) refused it "
            f"({type(error).__name__}: {detail})"
        )
    if not isinstance(checkpoint, dict) or not {"model", "config"} <= set(checkpoint):
        return (
            f"checkpoint {shown} is not a policy checkpoint (a dict of 'model' and 'config', as baselines/ppo.py saves)"
        )
    return None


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
    problem = weights_only_problem(file, rel) if load else None
    if problem:
        return [problem], Trust(SELF_REPORTED, "")
    return [], Trust(UNVERIFIED, f"{kind} checkpoint {rel} (sha256 {actual[:12]})", checkpoint=rel)


def trust_of(doc: dict, root: Path = ROOT, load_checkpoints: bool = True) -> tuple[list[str], Trust]:
    """Errors about the checkpoint a v2 document names, and whether it can be re-run. ``load_checkpoints=False``
    skips the weights-only load (and torch's import): the hash is still checked."""
    policy = doc.get("policy")
    if not isinstance(policy, str) or not policy:
        return [], Trust(SELF_REPORTED, "no policy named")
    if policy in SCRIPTED_POLICIES:
        return [], Trust(UNVERIFIED, f"scripted policy {policy}")
    kind, sep, rel = policy.partition(":")
    if sep and kind in CHECKPOINT_KINDS:
        return _checkpoint_trust(doc, kind, rel, root, load_checkpoints)
    return [], Trust(SELF_REPORTED, f"policy {policy!r} cannot be re-run here (not motion_tracking, ppo: or hybrid:)")


# ------------------------------------------------------------------------------------------------- checks
def _check_tasks(doc: dict, suite: str, outcomes_required: bool) -> list[str]:
    """Every task of the suite, each consistent: rate, Wilson interval and (schema 2) the per-episode outcomes."""
    errors = []
    tasks = doc.get("tasks")
    if not isinstance(tasks, dict) or not tasks:
        return ["tasks missing"]
    known = ev.suites()[suite]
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
    presets = ev.suite_presets(suite)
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


def inspect(doc: dict, root: Path = ROOT, load_checkpoints: bool = True) -> tuple[list[str], Trust]:
    """Everything wrong with one results document (empty when it is a valid submission), and its trust level.

    ``load_checkpoints`` opens a shipped checkpoint with ``torch.load(weights_only=True)``; the plain build skips
    that to stay free of torch (tests/test_imports.py), ``--check``, ``--verify`` and the test suite do it."""
    if not isinstance(doc, dict):
        return ["not a JSON object"], Trust(SELF_REPORTED, "")
    version = doc.get("schema_version")
    if version not in (SCHEMA_VERSION, LEGACY_SCHEMA_VERSION):
        return [f"schema_version is {version!r}, expected {SCHEMA_VERSION}"], Trust(SELF_REPORTED, "")
    suite = doc.get("suite")
    known = ev.suites()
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
        checkpoint_errors, trust = trust_of(doc, root, load_checkpoints)
        errors += checkpoint_errors
    if not errors:
        errors += _check_mean(doc, with_interval=not legacy)
    return errors, trust


def check_results(doc: dict, root: Path = ROOT) -> list[str]:
    """What is wrong with one results document (empty when it is a valid submission)."""
    return inspect(doc, root)[0]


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
    def key(self) -> tuple[str, ...]:
        """The protocol it is ranked in: (suite, robot, preset, noise_mode); (suite,) for legacy files."""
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


def columns(doc: dict) -> dict[str, tuple[float, float, float]]:
    """The table's columns, ``name -> (rate, low, high)``: per task (per step for one assembly), or per assembly
    (mean step success and the pooled Wilson interval) for the ``assemblies`` suite."""
    tasks = doc["tasks"]
    if doc["suite"] == "assemblies":
        return {n: (a["mean_step_success"], *a["ci95"]) for n, a in ev.assembly_summaries(tasks).items()}
    return {t: (tasks[t]["success_rate"], *tasks[t]["ci95"]) for t in ev.suites()[doc["suite"]] if t in tasks}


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


def _read_json(path: Path) -> tuple[dict | None, str | None]:
    try:
        return json.loads(path.read_text()), None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        return None, f"{path.name}: not JSON ({error})"


def _check_verification(record: dict, entry: Entry) -> list[str]:
    """What is wrong with a verified/<name>.json record (written by :func:`verify`)."""
    if not isinstance(record, dict):
        return ["not a JSON object"]
    if record.get("verification_schema") != VERIFICATION_SCHEMA_VERSION:
        return [f"verification_schema is {record.get('verification_schema')!r}, expected {VERIFICATION_SCHEMA_VERSION}"]
    result = record.get("result")
    if not isinstance(result, dict) or result.get("suite") != entry.doc["suite"]:
        return ["result missing or of another suite"]
    errors = _check_tasks(result, result["suite"], outcomes_required=True)
    if errors:
        return [f"result: {e}" for e in errors]
    if record.get("policy") != entry.doc.get("policy"):
        return [f"policy {record.get('policy')!r} is not the submission's {entry.doc.get('policy')!r}"]
    if len({t["episodes"] for t in result["tasks"].values()}) != 1:
        return ["result: every task needs the same episodes (paired seeds)"]
    mine, theirs = entry.doc["protocol"], result.get("protocol") or {}
    differ = [k for k in PROTOCOL_FIELDS if k not in ("episodes", "seed_start") and theirs.get(k) != mine.get(k)]
    if differ:
        return [f"result was measured under another protocol ({', '.join(differ)} differ)"]
    if theirs.get("seed_start") != record.get("seed_start"):
        return [f"result's seed_start {theirs.get('seed_start')!r} is not the record's {record.get('seed_start')!r}"]
    return []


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
        problems, trust = inspect(doc, root, load_checkpoints)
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
            bad = _check_verification(record, entry)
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
@dataclass
class Row:
    rank: str
    entry: Entry
    note: str
    cells: list[tuple[float, float, float]]
    cell_flags: list[bool | None]  # per column: claimed rate inside the re-measured interval (None: not re-run)


@dataclass
class Table:
    key: tuple[str, ...]
    columns: list[str]
    rows: list[Row] = field(default_factory=list)

    @property
    def legacy(self) -> bool:
        return len(self.key) == 1

    @property
    def suite(self) -> str:
        return self.key[0]

    @property
    def title(self) -> str:
        if self.legacy:
            return f"{self.suite} (legacy, unranked: no protocol fields)"
        suite, robot, preset, noise_mode = self.key
        return f"{suite} · {robot} · preset {preset} · noise {noise_mode}"

    @property
    def slug(self) -> str:
        return "-".join(("legacy", *self.key) if self.legacy else self.key).replace("_", "-").replace("/", "-")

    @property
    def protocol_line(self) -> str:
        if self.legacy:
            return "schema 1 results: no preset, noise mode, horizon or seeds recorded, and no per-episode outcomes"
        unit, geometry = ("task", "board") if self.suite == "fmb" else ("step", "joint")
        env = suite_env(self.suite)
        return (
            f"{len(ev.suites()[self.suite])} {unit}s of {env}, {protocol_episodes(self.suite)} seeded episodes per "
            f"{unit}, pose error 4 mm / 4 deg in the {self.key[3].replace('_', '-')} mode, "
            f"{geometry} preset {self.key[2]}, "
            f"horizon up to {ENV_HORIZON_LIMITS[env]} steps, nominal resets, full-horizon episodes"
        )


def _order(key: tuple[str, ...]) -> tuple:
    suites = list(ev.suites())
    if len(key) == 1:
        return (1, suites.index(key[0]))
    suite, robot, preset, noise_mode = key
    return (
        0,
        suites.index(suite),
        ROBOTS.index(robot),
        ev.suite_presets(suite).index(preset),
        noise_mode != BENCHMARK_NOISE_MODE,  # the benchmark's reading first
        NOISE_MODES.index(noise_mode),
    )


def _note(entry: Entry) -> str:
    if entry.legacy:
        episodes = min(t["episodes"] for t in entry.doc["tasks"].values())
        noise = entry.doc.get("pose_noise", {}).get("position_m", 0.0) * 1000
        return f"{entry.doc.get('robot', '?')}, {episodes} episodes per task, {noise:.0f} mm noise"
    notes = []
    protocol = entry.doc["protocol"]
    if protocol["horizon"] < protocol["env_horizon_limit"]:
        notes.append(f"horizon {protocol['horizon']} of {protocol['env_horizon_limit']}")
    if entry.trust.level == SELF_REPORTED:
        notes.append(entry.trust.reason)
    elif entry.stale:
        notes.append("verification is of an earlier version of this file")
    return "; ".join(notes)


def tables(entries: list[Entry]) -> list[Table]:
    """One table per protocol (suite x robot x preset x noise mode), ranked by claimed mean (ties share a rank),
    then one legacy table per suite; tables in suite, robot, preset, noise-mode order."""
    out: dict[tuple[str, ...], Table] = {}
    for entry in entries:
        key = entry.key
        if key not in out:
            out[key] = Table(key, list(columns(entry.doc)))
        out[key].rows.append(Row("", entry, _note(entry), [], []))
    for table in out.values():
        table.rows.sort(key=lambda r: (-r.entry.doc["mean_success"], r.entry.name))
        previous, rank = None, 0
        for i, row in enumerate(table.rows, 1):
            mean = row.entry.doc["mean_success"]
            if mean != previous:
                rank, previous = i, mean
            row.rank = "–" if table.legacy else str(rank)
            cols = columns(row.entry.doc)
            row.cells = [cols[c] for c in table.columns]
            comparison = row.entry.comparison
            flags = comparison["columns"] if comparison else {}
            row.cell_flags = [flags[c]["inside"] if c in flags else None for c in table.columns]
    return [out[k] for k in sorted(out, key=_order)]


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
    """The markdown leaderboard: one ranked table per protocol, then the legacy results."""
    lines = [
        "# Leaderboard",
        "",
        "Generated by `python leaderboard/build.py` from `leaderboard/submissions/` (and `leaderboard/verified/`);",
        "the same tables with charts: `leaderboard/site/index.html`. What the protocol is and what the status",
        "column means: [README.md](README.md).",
        "",
    ]
    if not board:
        lines += ["No submissions yet.", ""]
    for table in board:
        lines += [f"## {table.title}", "", table.protocol_line + ".", ""]
        cols = table.columns
        if table.legacy:
            lines.append("| # | entry | status | " + " | ".join(cols) + " | mean |")
            lines.append("|---" * (len(cols) + 4) + "|")
        else:
            lines.append("| # | entry | status | " + " | ".join(cols) + " | mean [95% CI] | re-measured |")
            lines.append("|---" * (len(cols) + 5) + "|")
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
                line += f" | **{doc['mean_success']:.2f}** [{low:.2f}, {high:.2f}] | {_remeasured(row.entry)} |"
            lines.append(line)
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------- verification
class VerificationRefused(Exception):
    """A submission this leaderboard will not (or cannot) re-run; the message says why."""


def seed_key(doc: dict, salt: str | None = None) -> str:
    """The hex digest the verification seeds come from: the checkpoint's sha256, or for a scripted policy the
    sha256 of its policy name and protocol; with a ``salt``, the sha256 of that digest and the salt."""
    if doc.get("checkpoint_sha256") and doc["policy"].partition(":")[0] in CHECKPOINT_KINDS:
        key = doc["checkpoint_sha256"]
    else:
        canonical = json.dumps(
            {"policy": doc["policy"], "protocol": doc["protocol"]}, sort_keys=True, separators=(",", ":")
        )
        key = hashlib.sha256(canonical.encode()).hexdigest()
    return key if salt is None else hashlib.sha256(f"{key}:{salt}".encode()).hexdigest()


def verify(
    path: Path,
    verified: Path,
    root: Path = ROOT,
    episodes: int | None = None,
    workers: int = 2,
    salt: str | None = None,
    evaluate_fn=None,
) -> dict:
    """Re-evaluate the submission at ``path`` under its own protocol on seeds derived from its checkpoint (or its
    policy and protocol), with ``episodes`` per task (default: the protocol's), and write ``verified/<file>``.

    Refuses (:class:`VerificationRefused`) an invalid submission, a legacy or self-reported one, and a checkpoint
    that is not weights-only. Returns the written record.
    """
    doc, problem = _read_json(path)
    if problem:
        raise VerificationRefused(problem)
    problems, trust = inspect(doc, root)
    if problems:
        raise VerificationRefused(f"{path.name}: " + "; ".join(problems))
    if trust.level != UNVERIFIED:
        raise VerificationRefused(f"{path.name}: {trust.level} ({trust.reason}): nothing this leaderboard can re-run")
    policy = doc["policy"]
    if trust.checkpoint is not None:  # weights-only: inspect() just loaded it with weights_only=True
        policy = f"{policy.partition(':')[0]}:{root / trust.checkpoint}"
    if evaluate_fn is None and ev.RESULTS_SCHEMA_VERSION < SCHEMA_VERSION:
        raise VerificationRefused("mani_assembly.evaluation.evaluate does not write schema-2 results yet")
    if not hasattr(ev, "verification_seed_start"):
        raise VerificationRefused("mani_assembly.evaluation.evaluate has no verification_seed_start yet")
    protocol = doc["protocol"]
    key = seed_key(doc, salt)
    seed_start = int(ev.verification_seed_start(key))
    n = protocol["episodes"] if episodes is None else int(episodes)
    if n < 1:
        raise VerificationRefused(f"--episodes must be >= 1, got {n}")
    claimed = range(protocol["seed_start"], protocol["seed_start"] + protocol["episodes"])
    if seed_start < claimed.stop and claimed.start < seed_start + n:
        raise VerificationRefused(
            f"{path.name}: the submission was measured on seeds {claimed.start}..{claimed.stop - 1}, which overlap "
            f"the verification seeds from {seed_start}: pass --salt for seeds of its own"
        )
    result = (evaluate_fn or ev.evaluate)(
        policy,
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
    got = result.get("protocol") or {}
    differ = [k for k in PROTOCOL_FIELDS if k != "episodes" and k != "seed_start" and got.get(k) != protocol.get(k)]
    if differ or got.get("seed_start") != seed_start:
        raise RuntimeError(f"evaluate ran another protocol than asked ({', '.join(differ) or 'seed_start'} differ)")
    record = {
        "verification_schema": VERIFICATION_SCHEMA_VERSION,
        "submission": path.name,
        "submission_sha256": sha256_file(path),
        "policy": doc["policy"],
        "checkpoint_sha256": doc.get("checkpoint_sha256"),
        "seed_key": key,
        "salt": salt,
        "seed_start": seed_start,
        "episodes": n,
        "protocol_episodes": protocol["episodes"],
        "comparison": compare(doc, result),
        "result": result,
    }
    verified.mkdir(parents=True, exist_ok=True)
    (verified / path.name).write_text(json.dumps(record, indent=2) + "\n")
    return record


# ------------------------------------------------------------------------------------------------- the command
def build(
    submissions: Path, verified: Path, out: Path | None, site: Path | None, root: Path = ROOT, load_checkpoints=True
) -> int:
    """Check every submission and write the markdown and the site; 1 (and nothing written) if any is rejected."""
    entries, errors = load_submissions(submissions, verified, root, load_checkpoints)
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
    problems, trust = ([problem], None) if problem else inspect(doc, root)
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
    parser.add_argument("--salt", default=None, help="--verify: mixed into the verification seeds (recorded)")
    parser.add_argument("--force", action="store_true", help="--verify (no FILE): also re-run verified entries")
    parser.add_argument("--submissions", type=Path, default=HERE / "submissions")
    parser.add_argument("--verified", type=Path, default=HERE / "verified")
    parser.add_argument("--out", type=Path, default=HERE / "LEADERBOARD.md")
    parser.add_argument("--site", type=Path, default=HERE / "site")
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkpoint paths are relative to it")
    args = parser.parse_args(argv)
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
                record = verify(path, args.verified, args.root, args.episodes, args.workers, args.salt)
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
    # The plain build leaves the weights-only loads to --check, --verify and the tests: it stays free of torch.
    status = build(args.submissions, args.verified, args.out, args.site, args.root, args.verify is not None)
    return 1 if refused else status


if __name__ == "__main__":
    sys.exit(main())
