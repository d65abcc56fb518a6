"""Trust: which entries the leaderboard can re-run, the refusal of checkpoints that are not weights-only, and
``build.py --verify`` (seeds derived from the checkpoint or from the policy and protocol, a verified record next to
the submission, rows marked verified or flagged)."""

from __future__ import annotations

import hashlib
import json
import pathlib
import time

import pytest
import torch
from test_leaderboard import MIXED, board, v1_results, v2_results, write

from mani_assembly.evaluation import evaluate as ev


class ArbitraryObject:
    """Unpickling this runs code: it touches the file it was made with."""

    def __init__(self, marker: pathlib.Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def save_checkpoint(root: pathlib.Path, rel: str, extra: dict | None = None) -> str:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": {"w": torch.zeros(2)}, "config": {"obs_dim": 2, "act_dim": 1}, **(extra or {})}, path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_checkpoint_that_is_not_weights_only_is_refused_without_running_it(tmp_path, capsys):
    root, marker = tmp_path / "repo", tmp_path / "code-ran"
    sha = save_checkpoint(root, "ckpt/evil.pt", {"payload": ArbitraryObject(marker)})
    doc = v2_results(MIXED, policy="ppo:ckpt/evil.pt", checkpoint_sha256=sha)
    expected = (
        "checkpoint ckpt/evil.pt is not weights-only: torch.load(weights_only=True) refused it (UnpicklingError: "
        "WeightsUnpickler error: Unsupported global: GLOBAL "
    )
    errors = board.check_results(doc, root)
    assert len(errors) == 1 and errors[0].startswith(expected), errors
    path = write(tmp_path / "submissions", "evil", doc)
    with pytest.raises(board.VerificationRefused, match=r"evil\.json: checkpoint ckpt/evil\.pt is not weights-only"):
        board.verify(path, tmp_path / "verified", root, evaluate_fn=pytest.fail)
    assert not marker.exists() and not (tmp_path / "verified").exists()
    torch.load(root / "ckpt/evil.pt", weights_only=False)  # what the refusal prevents: the file does run code
    assert marker.exists()


def test_the_plain_build_leaves_the_weights_only_load_to_check_and_verify(tmp_path, capsys):
    """``build.py`` alone stays free of torch (tests/test_imports.py): it checks the hash, while ``--check``,
    ``--verify`` and this suite (every committed file) open the checkpoint and refuse it."""
    root, marker = tmp_path / "repo", tmp_path / "code-ran"
    sha = save_checkpoint(root, "ckpt/evil.pt", {"payload": ArbitraryObject(marker)})
    subs = tmp_path / "submissions"
    path = write(subs, "evil", v2_results(MIXED, policy="ppo:ckpt/evil.pt", checkpoint_sha256=sha))
    common = ["--submissions", str(subs), "--verified", str(tmp_path / "verified"), "--root", str(root)]
    assert board.main([*common, "--out", str(tmp_path / "LB.md"), "--site", str(tmp_path / "site")]) == 0
    assert "| 1 | evil | not re-run |" in (tmp_path / "LB.md").read_text()
    assert board.main([*common, "--check", str(path)]) == 1
    assert "evil.json: checkpoint ckpt/evil.pt is not weights-only" in capsys.readouterr().err
    outputs = ["--out", str(tmp_path / "LB.md"), "--site", str(tmp_path / "site")]
    assert board.main([*common, *outputs, "--verify", str(path)]) == 1
    err = capsys.readouterr().err
    assert "refused: evil.json: checkpoint ckpt/evil.pt is not weights-only" in err
    assert "evil.json: checkpoint ckpt/evil.pt is not weights-only" in err.splitlines()[-1]  # and the build fails
    _, errors = board.load_submissions(subs, tmp_path / "verified", root)
    assert len(errors) == 1 and not marker.exists()


def test_the_shipped_baseline_checkpoints_are_weights_only():
    for path in sorted((board.ROOT / "baselines" / "checkpoints").glob("*.pt")):
        assert board.weights_only_problem(path) is None, path


@pytest.mark.parametrize(
    ("policy", "sha", "reason"),
    [
        ("ppo:ckpt/missing.pt", "0" * 64, "checkpoint ckpt/missing.pt is not shipped"),
        ("ppo:/abs/policy.pt", "0" * 64, "checkpoint path '/abs/policy.pt' is not relative to the repository root"),
        ("hybrid:../outside.pt", "0" * 64, "checkpoint path '../outside.pt' is not relative to the repository root"),
        ("ppo:ckpt/good.pt", None, "no checkpoint_sha256: the claim is not tied to the shipped ckpt/good.pt"),
        ("diffusion_policy_v3", None, "policy 'diffusion_policy_v3' cannot be re-run here"),
        (None, None, "no policy named"),
    ],
)
def test_what_cannot_be_re_run_is_self_reported(tmp_path, policy, sha, reason):
    save_checkpoint(tmp_path, "ckpt/good.pt")
    errors, trust = board.inspect(v2_results(MIXED, policy=policy, checkpoint_sha256=sha), tmp_path)
    assert errors == [] and trust.level == board.SELF_REPORTED and trust.reason.startswith(reason)


def test_a_shipped_checkpoint_with_another_sha256_is_rejected(tmp_path):
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")
    assert board.inspect(v2_results(MIXED, policy="hybrid:ckpt/good.pt", checkpoint_sha256=sha), tmp_path)[1].level == (
        board.UNVERIFIED
    )
    errors = board.check_results(v2_results(MIXED, policy="ppo:ckpt/good.pt", checkpoint_sha256="ab" * 32), tmp_path)
    assert errors == [f"checkpoint_sha256 {'ab' * 32} is not the sha256 of ckpt/good.pt ({sha})"]


def test_verification_seeds_come_from_the_checkpoint_or_the_policy_and_protocol():
    ppo = v2_results(MIXED, policy="ppo:ckpt/good.pt", checkpoint_sha256="cd" * 32)
    assert board.seed_key(ppo) == "cd" * 32
    scripted = v2_results(MIXED)
    key = board.seed_key(scripted)
    assert len(key) == 64 and key != board.seed_key(v2_results(MIXED, noise_mode="in_hand"))
    assert key == board.seed_key(v2_results([0] * 8))  # the claimed numbers do not move the seeds
    assert board.seed_key(scripted, salt="2027-01") not in (key, board.seed_key(scripted, salt="2027-02"))


class FakeEvaluate:
    """``evaluate`` without the simulator: every task measures ``successes`` (a fraction of the episodes)."""

    def __init__(self, rate: float):
        self.rate, self.calls = rate, []

    def __call__(self, policy, suite, episodes, robot, noise, workers, max_steps, tasks, until_success, **kw):
        args = {"policy": policy, "suite": suite, "episodes": episodes, "robot": robot, "noise": noise}
        self.calls.append({**args, "max_steps": max_steps, "tasks": tasks, "until_success": until_success, **kw})
        doc = v2_results(
            lambda t: round(self.rate * episodes), suite, robot, kw["preset"], kw["noise_mode"], policy, episodes
        )
        doc["protocol"].update(seed_start=kw["seed_start"], horizon=max_steps)
        return doc


def _verified_board(tmp_path, claim: float, measured: float, **verify_kw):
    subs = tmp_path / "submissions"
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")
    path = write(subs, "mine", v2_results([claim] * 8, policy="ppo:ckpt/good.pt", checkpoint_sha256=sha, name="mine"))
    fake = FakeEvaluate(measured / 100)
    record = board.verify(path, tmp_path / "verified", tmp_path, evaluate_fn=fake, **verify_kw)
    entries, errors = board.load_submissions(subs, tmp_path / "verified", tmp_path)
    assert errors == []
    return record, fake, entries[0], path, sha


def test_verify_re_runs_the_protocol_on_derived_seeds_and_marks_the_row_verified(tmp_path):
    record, fake, entry, path, sha = _verified_board(tmp_path, claim=80, measured=75, episodes=20)
    (call,) = fake.calls
    assert call["seed_start"] == ev.verification_seed_start(sha) == record["seed_start"]
    assert call["policy"] == f"ppo:{tmp_path / 'ckpt/good.pt'}"
    assert record["result"]["policy"] == "ppo:ckpt/good.pt"  # recorded as submitted, not as this machine's path
    assert (call["suite"], call["robot"], call["preset"], call["noise_mode"]) == (
        "fmb",
        "panda",
        "paper",
        "observation",
    )
    assert (call["episodes"], call["max_steps"], call["tasks"], call["until_success"], call["noise"]) == (
        20,
        100,
        None,
        False,
        1.0,
    )
    assert json.loads((tmp_path / "verified" / "mine.json").read_text()) == record
    assert record["episodes"] == 20 and record["protocol_episodes"] == 100 and record["salt"] is None
    assert entry.status == board.VERIFIED
    row = board.tables([entry])[0].rows[0]
    assert row.cell_flags == [True] * 8
    text = board.render_markdown(board.tables([entry]))
    assert "| 1 | mine | verified | 0.80 |" in text and "0.75 [" in text and "(20/task, seeds " in text


def test_a_submission_measured_on_the_verification_seeds_needs_a_salt(tmp_path):
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")  # the seeds follow from the hash: a submitter can find them
    doc = v2_results(MIXED, policy="ppo:ckpt/good.pt", checkpoint_sha256=sha)
    doc["protocol"]["seed_start"] = ev.verification_seed_start(sha) - 50
    path = write(tmp_path, "lucky", doc)
    with pytest.raises(board.VerificationRefused, match=r"lucky.json: the submission was measured on seeds .* --salt"):
        board.verify(path, tmp_path / "verified", tmp_path, evaluate_fn=pytest.fail)
    record = board.verify(path, tmp_path / "verified", tmp_path, salt="x", evaluate_fn=FakeEvaluate(0.6))
    assert record["salt"] == "x" and record["seed_start"] == ev.verification_seed_start(board.seed_key(doc, "x"))


def test_a_claim_outside_the_re_measured_interval_is_flagged(tmp_path):
    record, _, entry, _, _ = _verified_board(tmp_path, claim=95, measured=40)
    assert not record["comparison"]["consistent"] and entry.status == board.FLAGGED
    assert board.tables([entry])[0].rows[0].cell_flags == [False] * 8
    assert "**flagged**: claim outside the re-measured interval" in board.render_markdown(board.tables([entry]))


def test_editing_a_verified_submission_makes_its_verification_stale(tmp_path):
    _, _, _, path, _ = _verified_board(tmp_path, claim=80, measured=80, salt="s")
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "name": "mine, renamed"}))
    (entry,), errors = board.load_submissions(path.parent, tmp_path / "verified", tmp_path)
    assert errors == [] and entry.stale and entry.status == board.UNVERIFIED
    assert "verification is of an earlier version of this file" in board.tables([entry])[0].rows[0].note


def test_a_verified_record_of_another_protocol_is_rejected(tmp_path):
    _, _, _, path, _ = _verified_board(tmp_path, claim=80, measured=80)
    record_path = tmp_path / "verified" / "mine.json"
    record = json.loads(record_path.read_text())
    record["result"]["protocol"]["noise_mode"] = "in_hand"
    record_path.write_text(json.dumps(record))
    _, errors = board.load_submissions(path.parent, tmp_path / "verified", tmp_path)
    assert errors == ["verified/mine.json: result was measured under another protocol (noise_mode differ)"]


def test_a_verified_record_without_its_submission_is_an_error(tmp_path):
    _, _, _, path, _ = _verified_board(tmp_path, claim=80, measured=80)
    path.rename(path.with_name("renamed.json"))
    _, errors = board.load_submissions(path.parent, tmp_path / "verified", tmp_path)
    assert errors == ["verified/mine.json: no submission mine.json"]


def test_legacy_and_self_reported_entries_are_not_re_run(tmp_path):
    legacy = write(tmp_path, "old", v1_results(MIXED))
    with pytest.raises(board.VerificationRefused, match="old.json: legacy"):
        board.verify(legacy, tmp_path / "verified", tmp_path, evaluate_fn=pytest.fail)
    mine = write(tmp_path, "mine", v2_results(MIXED, policy="ppo:elsewhere.pt", checkpoint_sha256="0" * 64))
    with pytest.raises(board.VerificationRefused, match="self-reported .checkpoint elsewhere.pt is not shipped"):
        board.verify(mine, tmp_path / "verified", tmp_path, evaluate_fn=pytest.fail)


@pytest.mark.slow
def test_verify_motion_tracking_on_the_fmb_suite_with_one_episode_per_task(tmp_path, capsys):
    """The real thing, shortened: ``build.py --verify FILE --episodes 1`` re-runs the scripted policy on the 8 pegs
    (floating gripper, 30-step horizon: about 30 s on a free CPU)."""
    if ev.RESULTS_SCHEMA_VERSION < 2 or not hasattr(ev, "verification_seed_start"):
        pytest.skip("mani_assembly.evaluation.evaluate does not write schema-2 results yet")
    subs, verified = tmp_path / "submissions", tmp_path / "verified"
    claim = v2_results([4, 11, 9, 9, 9, 9, 5, 9], robot="floating_panda_gripper", name="motion tracking")
    claim["protocol"]["horizon"] = 30
    write(subs, "mt", claim)
    start = time.perf_counter()
    args = ["--submissions", str(subs), "--verified", str(verified), "--out", str(tmp_path / "LB.md")]
    code = board.main([*args, "--site", str(tmp_path / "site"), "--verify", "--episodes", "1", "--workers", "2"])
    assert code == 0, capsys.readouterr().err
    record = json.loads((verified / "mt.json").read_text())
    assert record["seed_start"] == ev.verification_seed_start(board.seed_key(claim)) >= 1_000_000
    assert record["episodes"] == 1 and record["protocol_episodes"] == 100
    result = record["result"]
    assert result["protocol"]["seed_start"] == record["seed_start"] and result["protocol"]["horizon"] == 30
    assert [len(t["outcomes"]) for t in result["tasks"].values()] == [1] * 8
    assert board.check_results(result) != []  # 1 episode per task: a quick check, not a submission
    assert "mt.json: claimed 0.081, re-measured" in capsys.readouterr().out
    assert "(1/task, seeds" in (tmp_path / "LB.md").read_text()
    print(f"verify: {time.perf_counter() - start:.1f} s")
