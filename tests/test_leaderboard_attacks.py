"""A leaderboard that cannot be forged: each attack a dishonest submitter made on a copy of the repository, and the
refusal (with its message) that now meets it. Forged ``verified/`` records, seed fishing through re-labelled copies of
one checkpoint, an inflated self-reported file, a result re-labelled with another robot, fabricated outcomes."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch
from test_leaderboard import MIXED, board, v2_results, write
from test_leaderboard_trust import SALT, FakeEvaluate, save_checkpoint

from leaderboard import audit, checks, submissions, tables, trust
from mani_assembly.evaluation.results import verification_seed_start

AUDIT_SEED = 0  # fixed here so a failure can be reproduced; the command draws it at random


def forged_record(file: str, doc: dict, rate: float, per_task: int = 50, weights: str | None = None, **changes):
    """A ``verified/`` record written by hand: the seeds derived correctly from ``SALT`` (the derivation is public),
    the re-measurement made up (``rate`` of every task's episodes succeed)."""
    key = trust.seed_key(doc, SALT, weights)
    seed_start = verification_seed_start(key)
    protocol = doc["protocol"]
    result = v2_results(
        lambda t: round(rate * per_task),
        doc["suite"],
        protocol["robot"],
        protocol["preset"],
        protocol["noise_mode"],
        doc["policy"],
        per_task,
    )
    result["protocol"].update(seed_start=seed_start, horizon=protocol["horizon"])
    record = {
        "verification_schema": trust.VERIFICATION_SCHEMA_VERSION,
        "submission": file,
        "submission_sha256": hashlib.sha256(json.dumps(doc).encode()).hexdigest(),
        "policy": doc["policy"],
        "checkpoint_sha256": doc["checkpoint_sha256"],
        "weights_sha256": weights,
        "salt": SALT,
        "seed_key": key,
        "seed_start": seed_start,
        "episodes": per_task,
        "protocol_episodes": protocol["episodes"],
        "comparison": trust.compare(doc, result),
        "result": result,
    }
    return {**record, **changes}


def one_step_claim(rate: float) -> dict:
    """A motion-tracking claim with a one-step horizon (on protocol, shown in the row): no episode can succeed in one
    step, so re-running any claimed success costs a second and gives 0."""
    doc = v2_results([round(rate * 100)] * 8, robot="floating_panda_gripper", name="motion tracking")
    doc["protocol"]["horizon"] = 1
    return doc


def audit_lines(stderr: str) -> list[str]:
    """The audit's mismatch lines (the episodes' progress bars share stderr)."""
    return [line for line in stderr.splitlines() if ": audit: " in line]


def board_with(tmp_path, doc: dict, record: dict | None = None, file: str = "mt.json"):
    subs, verified = tmp_path / "submissions", tmp_path / "verified"
    write(subs, file.removesuffix(".json"), doc)
    if record is not None:
        write(verified, file.removesuffix(".json"), record)
    return subs, verified


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"salt": None}, "verified/mt.json: salt None is not a random salt of 32 hex digits"),
        ({"seed_start": 0}, "verified/mt.json: seed_start 0 is not the one the seed key gives"),
        ({"seed_key": "feed" * 16}, "verified/mt.json: seed_key 'feedfeed"),
        ({"verification_schema": 1}, "verified/mt.json: verification_schema is 1, expected 2"),
        ({"episodes": 1}, "verified/mt.json: episodes 1 is not the result's 50 per task"),
    ],
)
def test_a_hand_written_record_with_seeds_that_do_not_follow_from_its_salt_is_refused(tmp_path, change, message):
    doc = v2_results([99] * 8, name="motion tracking")
    subs, verified = board_with(tmp_path, doc, forged_record("mt.json", doc, 0.99, **change))
    _, errors = submissions.load_submissions(subs, verified, tmp_path)
    assert len(errors) == 1 and errors[0].startswith(message), errors


def test_a_hand_written_record_of_one_episode_per_task_is_refused(tmp_path):
    doc = v2_results([99] * 8, name="motion tracking")
    subs, verified = board_with(tmp_path, doc, forged_record("mt.json", doc, 1.0, per_task=1))
    _, errors = submissions.load_submissions(subs, verified, tmp_path)
    least = "a verification runs at least 50 (half the protocol's)"
    assert errors == [f"verified/mt.json: result has 1 episodes per task: {least}"]


def test_a_record_on_seeds_that_overlap_the_claim_is_refused(tmp_path):
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")
    weights = checks.weights_sha256({"w": torch.zeros(2)})
    doc = v2_results(MIXED, policy="ppo:ckpt/good.pt", checkpoint_sha256=sha)
    doc["protocol"]["seed_start"] = verification_seed_start(trust.seed_key(doc, SALT, weights)) - 10
    subs, verified = board_with(tmp_path, doc, forged_record("mt.json", doc, 0.5, weights=weights))
    _, errors = submissions.load_submissions(subs, verified, tmp_path)
    assert len(errors) == 1 and "overlap the claim's" in errors[0], errors


def test_a_forged_record_with_correctly_derived_seeds_is_refused_by_the_audit(tmp_path, capsys):
    """The derivation is public, so a forger can write a record whose seeds check out: only re-running some of its
    episodes shows the outcomes are made up. Without ``--audit`` the forgery renders as verified; with it, the board
    is refused, one line per mismatch naming the file, the task, the seed and both outcomes."""
    doc = one_step_claim(1.0)
    subs, verified = board_with(tmp_path, doc, forged_record("mt.json", doc, 1.0))
    entries, errors = submissions.load_submissions(subs, verified, tmp_path)
    assert errors == [] and entries[0].status == checks.VERIFIED
    out = tmp_path / "LEADERBOARD.md"
    assert board.build(subs, verified, out, None, tmp_path, audit_episodes=1, audit_seed=AUDIT_SEED) == 1
    lines = audit_lines(capsys.readouterr().err)
    assert len(lines) == 2 and not out.exists(), lines
    claim, record = lines
    assert claim.startswith("mt.json: audit: task ") and claim.endswith(": claimed 1, re-run 0")
    assert record.startswith("verified/mt.json: audit: task ") and ", seed " in record
    seed = int(record.split(", seed ")[1].split(":")[0])
    assert seed >= entries[0].verification["seed_start"]  # an episode of the record's own window


def test_renaming_a_run_neither_moves_the_seeds_nor_lets_a_submitter_choose_them(tmp_path):
    """20 copies that differ only in ``config["run_name"]`` used to give 20 seed windows to pick the best of. The
    seeds now follow from the weights, identical in every copy, and from a salt drawn at ``--verify`` time."""
    subs = tmp_path / "submissions"
    keys, weights = set(), set()
    for i in range(3):
        sha = save_checkpoint(tmp_path, f"ckpt/run{i}.pt", config={"run_name": f"variant_{i}"})
        doc = v2_results(MIXED, policy=f"ppo:ckpt/run{i}.pt", checkpoint_sha256=sha)
        trusted = checks.check_submission(doc, tmp_path)[1]
        weights.add(trusted.weights_sha256)
        keys.add(trust.seed_key(doc, SALT, trusted.weights_sha256))
        path = write(subs, f"run{i}", doc)
    assert len(weights) == 1 and len(keys) == 1
    salts = {trust.verify(path, tmp_path / "v", tmp_path, evaluate_fn=FakeEvaluate(0.5))["salt"] for _ in range(2)}
    assert len(salts) == 2


def test_an_inflated_self_reported_file_never_ranks_above_a_verified_row(tmp_path):
    subs, verified = tmp_path / "submissions", tmp_path / "verified"
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")
    honest = v2_results([50] * 8, policy="ppo:ckpt/good.pt", checkpoint_sha256=sha, name="honest")
    trust.verify(write(subs, "honest", honest), verified, tmp_path, evaluate_fn=FakeEvaluate(0.5))
    write(subs, "inflated", v2_results([100] * 8, policy="ppo:private/best.pt", checkpoint_sha256="0" * 64))
    write(subs, "pending", v2_results([99] * 8, name="pending"))  # verifiable, not re-run yet
    entries, errors = submissions.load_submissions(subs, verified, tmp_path)
    assert errors == []
    ranked, apart = tables.tables(entries)
    assert [(r.rank, r.entry.name, r.entry.status) for r in ranked.rows] == [
        ("1", "honest", checks.VERIFIED),
        ("2", "pending", checks.UNVERIFIED),
    ]
    assert apart.kind == tables.SELF_REPORTED_TABLE and [(r.rank, r.entry.name) for r in apart.rows] == [
        ("–", "inflated")
    ]
    text = tables.render_markdown([ranked, apart])
    assert "| – | inflated (checkpoint private/best.pt is not shipped) | self-reported |" in text
    assert text.index("| 1 | honest | verified |") < text.index("| 2 | pending |") < text.index("| – | inflated")


def test_an_inflated_verifiable_claim_is_refused_by_the_audit(tmp_path, capsys):
    subs, verified = board_with(tmp_path, one_step_claim(1.0))
    assert board.build(subs, verified, None, None, tmp_path, audit_episodes=2, audit_seed=AUDIT_SEED) == 1
    lines = audit_lines(capsys.readouterr().err)
    assert len(lines) == 2 and all(line.startswith("mt.json: audit: task ") for line in lines), lines
    assert all(line.endswith("claimed 1, re-run 0") for line in lines)


def test_a_gripper_checkpoint_relabelled_panda_is_refused_unless_declared_zero_shot(tmp_path, capsys):
    sha = save_checkpoint(tmp_path, "ckpt/gripper.pt", config={"robot": "floating_panda_gripper"})
    relabelled = v2_results([99] * 8, robot="panda", policy="ppo:ckpt/gripper.pt", checkpoint_sha256=sha)
    path = write(tmp_path / "submissions", "relabelled", relabelled)
    assert board.main(["--check", str(path), "--root", str(tmp_path)]) == 1
    assert (
        f"{path}: checkpoint ckpt/gripper.pt was trained under another protocol than claimed: robot 'panda' "
        "(trained: 'floating_panda_gripper'); a zero-shot transfer must say so with a top-level "
        '"zero_shot": true'
    ) in capsys.readouterr().err
    write(tmp_path / "submissions", "relabelled", {**relabelled, "zero_shot": True})
    assert board.main(["--check", str(path), "--root", str(tmp_path)]) == 0


def test_the_audit_re_runs_a_claim_under_its_own_robot_and_protocol(tmp_path):
    """A scripted result re-labelled with another robot has no config to contradict it: the audit re-runs its
    episodes on the robot it claims, and the outcomes there are what they are."""
    relabelled = v2_results([100] * 8, robot="panda", name="gripper result, relabelled")
    entry = submissions.Entry("mt.json", relabelled, checks.check_submission(relabelled)[1], "0" * 64)
    calls = []

    def on_the_claimed_robot(policy, protocol, task, seed):
        calls.append((policy, protocol["robot"], protocol["noise_mode"], protocol["horizon"], task, seed))
        return 0 if protocol["robot"] == "panda" else 1

    mismatches = audit.audit([entry], 3, AUDIT_SEED, tmp_path, run=on_the_claimed_robot)
    # each of the 3 episodes re-run alone, then once more as a replay after its predecessors (it still differs)
    assert len(calls) == 6 and len(set(calls)) == 3
    assert {c[:4] for c in calls} == {("motion_tracking", "panda", "in_hand", 100)}
    assert all(0 <= c[5] < 100 for c in calls)  # the claim's own seeds
    assert len(mismatches) == 3 and all(m.endswith("claimed 1, re-run 0") for m in mismatches)
    again = audit.audit([entry], 3, AUDIT_SEED, tmp_path, run=on_the_claimed_robot)
    assert again == mismatches  # --audit-seed fixes the choice
