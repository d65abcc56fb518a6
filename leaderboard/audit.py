"""The audit: re-run randomly chosen episodes of every re-runnable claim and verification record; any outcome that
differs (after a replay in the claim's own order) refuses the board."""

from __future__ import annotations

import random
import secrets
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from leaderboard.checks import ROOT, UNVERIFIED
from leaderboard.submissions import Entry
from leaderboard.trust import runnable_policy
from mani_assembly.evaluation.runner import evaluate_task
from mani_assembly.protocol import (
    is_ranked,
)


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
    row = evaluate_task(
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
        policy = runnable_policy(entry.trust, entry.doc["policy"], root)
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
