"""Trust: which entries the leaderboard can re-run, the refusal of checkpoints that are not weights-only, a
checkpoint's config against the claim (robot and protocol, zero-shot transfers declared), and ``build.py --verify``
(seeds from the canonical weights, or the policy and protocol, and a fresh random salt; a verified record next to the
submission; rows marked verified or flagged)."""

from __future__ import annotations

import hashlib
import json
import pathlib
import random

import pytest
import torch
from test_leaderboard import MIXED, board, v1_results, v2_results, write

from leaderboard import checks, submissions, tables, trust
from mani_assembly.evaluation.results import verification_seed_start


class ArbitraryObject:
    """Unpickling this runs code: it touches the file it was made with."""

    def __init__(self, marker: pathlib.Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def save_checkpoint(
    root: pathlib.Path, rel: str, extra: dict | None = None, config: dict | None = None, weights=None
) -> str:
    """A policy checkpoint as baselines/ppo.py saves it (``config`` is added to a config that states no protocol);
    returns the file's sha256."""
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    model = {"w": torch.zeros(2)} if weights is None else weights
    torch.save({"model": model, "config": {"obs_dim": 2, "act_dim": 1, **(config or {})}, **(extra or {})}, path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_checkpoint_that_is_not_weights_only_is_refused_without_running_it(tmp_path, capsys):
    root, marker = tmp_path / "repo", tmp_path / "code-ran"
    sha = save_checkpoint(root, "ckpt/evil.pt", {"payload": ArbitraryObject(marker)})
    doc = v2_results(MIXED, policy="ppo:ckpt/evil.pt", checkpoint_sha256=sha)
    expected = (
        "checkpoint ckpt/evil.pt is not weights-only: torch.load(weights_only=True) refused it (UnpicklingError: "
        "WeightsUnpickler error: Unsupported global: GLOBAL "
    )
    errors = checks.check_results(doc, root)
    assert len(errors) == 1 and errors[0].startswith(expected), errors
    path = write(tmp_path / "submissions", "evil", doc)
    with pytest.raises(trust.VerificationRefused, match=r"evil\.json: checkpoint ckpt/evil\.pt is not weights-only"):
        trust.verify(path, tmp_path / "verified", root, evaluate_fn=pytest.fail)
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
    _, errors = submissions.load_submissions(subs, tmp_path / "verified", root)
    assert len(errors) == 1 and not marker.exists()


def test_the_shipped_baseline_checkpoints_are_weights_only():
    for path in sorted((board.ROOT / "baselines" / "checkpoints").glob("*.pt")):
        assert checks.weights_only_problem(path) is None, path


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
    errors, trusted = checks.check_submission(v2_results(MIXED, policy=policy, checkpoint_sha256=sha), tmp_path)
    assert errors == [] and trusted.level == checks.SELF_REPORTED and trusted.reason.startswith(reason)


def test_a_shipped_checkpoint_with_another_sha256_is_rejected(tmp_path):
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")
    hybrid = v2_results(MIXED, policy="hybrid:ckpt/good.pt", checkpoint_sha256=sha)
    assert checks.check_submission(hybrid, tmp_path)[1].level == checks.UNVERIFIED
    errors = checks.check_results(v2_results(MIXED, policy="ppo:ckpt/good.pt", checkpoint_sha256="ab" * 32), tmp_path)
    assert errors == [f"checkpoint_sha256 {'ab' * 32} is not the sha256 of ckpt/good.pt ({sha})"]


SALT = "5a" * 16


def test_verification_seeds_come_from_the_canonical_weights_not_the_file(tmp_path):
    """Changing only ``config["run_name"]`` changes the file's sha256 but not the weights, so not the seeds."""
    first = save_checkpoint(tmp_path, "ckpt/a.pt", config={"run_name": "a"})
    renamed = save_checkpoint(tmp_path, "ckpt/b.pt", config={"run_name": "b"})
    other = save_checkpoint(tmp_path, "ckpt/c.pt", weights={"w": torch.ones(2)})
    docs = {
        name: v2_results(MIXED, policy=f"ppo:ckpt/{name}.pt", checkpoint_sha256=sha)
        for name, sha in (("a", first), ("b", renamed), ("c", other))
    }
    weights = {name: checks.check_submission(doc, tmp_path)[1].weights_sha256 for name, doc in docs.items()}
    assert first != renamed and weights["a"] == weights["b"] != weights["c"]
    assert trust.seed_key(docs["a"], SALT, weights["a"]) == trust.seed_key(docs["b"], SALT, weights["b"])
    assert trust.seed_key(docs["a"], SALT, weights["a"]) != trust.seed_key(docs["c"], SALT, weights["c"])
    with pytest.raises(ValueError, match="a checkpoint policy's seeds need its weights_sha256"):
        trust.seed_key(docs["a"], SALT)


def test_the_weights_hash_covers_every_name_dtype_shape_and_byte_in_a_canonical_order():
    base = checks.weights_sha256({"a": torch.zeros(2), "b": torch.ones(3)})
    assert base == checks.weights_sha256({"b": torch.ones(3), "a": torch.zeros(2)})  # insertion order is not kept
    for changed in (
        {"a": torch.zeros(2), "c": torch.ones(3)},
        {"a": torch.zeros(2, dtype=torch.float64), "b": torch.ones(3)},
        {"a": torch.zeros(1, 2), "b": torch.ones(3)},
        {"a": torch.tensor([0.0, 1e-8]), "b": torch.ones(3)},
    ):
        assert checks.weights_sha256(changed) != base, changed


def test_scripted_seeds_come_from_the_policy_and_protocol_and_the_salt():
    scripted = v2_results(MIXED)
    key = trust.seed_key(scripted, SALT)
    assert len(key) == 64 and key != trust.seed_key(v2_results(MIXED, noise_mode="hidden"), SALT)
    assert key != trust.seed_key(v2_results(MIXED, policy="blind_push"), SALT)
    assert key == trust.seed_key(v2_results([0] * 8), SALT)  # the claimed numbers do not move the seeds
    assert key != trust.seed_key(scripted, "6b" * 16)


def test_a_robot_or_protocol_other_than_the_checkpoints_must_be_declared_a_zero_shot_transfer(tmp_path):
    trained = {"robot": "floating_panda_gripper", "noise_mode": "in_hand", "preset": "paper"}
    sha = save_checkpoint(tmp_path, "ckpt/gripper.pt", config=trained)
    on_panda = v2_results(MIXED, robot="panda", policy="ppo:ckpt/gripper.pt", checkpoint_sha256=sha)
    assert checks.check_results(on_panda, tmp_path) == [
        "checkpoint ckpt/gripper.pt was trained under another protocol than claimed: robot 'panda' (trained: "
        "'floating_panda_gripper'); a zero-shot transfer must say so with a top-level \"zero_shot\": true"
    ]
    errors, trusted = checks.check_submission({**on_panda, "zero_shot": True}, tmp_path)
    assert errors == [] and trusted.level == checks.UNVERIFIED
    entry = submissions.Entry("t.json", {**on_panda, "zero_shot": True}, trusted, "0" * 64)
    assert "zero-shot transfer: trained under another robot or protocol" in tables.tables([entry])[0].rows[0].note
    at_home = v2_results(MIXED, robot="floating_panda_gripper", policy="ppo:ckpt/gripper.pt", checkpoint_sha256=sha)
    assert checks.check_results(at_home, tmp_path) == []
    assert checks.check_results({**at_home, "zero_shot": True}, tmp_path) == [
        "zero_shot is true but checkpoint ckpt/gripper.pt was trained with this robot, preset, noise_mode"
    ]
    observed = v2_results(
        MIXED, robot="floating_panda_gripper", noise_mode="hidden", policy="ppo:ckpt/gripper.pt", checkpoint_sha256=sha
    )
    assert "noise_mode 'hidden' (trained: 'in_hand')" in checks.check_results(observed, tmp_path)[0]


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
    record = trust.verify(path, tmp_path / "verified", tmp_path, evaluate_fn=fake, **verify_kw)
    entries, errors = submissions.load_submissions(subs, tmp_path / "verified", tmp_path)
    assert errors == []
    return record, fake, entries[0], path, sha


def test_verify_re_runs_the_protocol_on_derived_seeds_and_marks_the_row_verified(tmp_path):
    record, fake, entry, path, sha = _verified_board(tmp_path, claim=80, measured=75, episodes=50)
    (call,) = fake.calls
    weights = checks.weights_sha256({"w": torch.zeros(2)})
    assert record["weights_sha256"] == weights and record["checkpoint_sha256"] == sha
    assert len(record["salt"]) == 32 and int(record["salt"], 16) >= 0  # secrets.token_hex(16), drawn by verify
    key = trust.seed_key(entry.doc, record["salt"], weights)
    assert record["seed_key"] == key and call["seed_start"] == verification_seed_start(key) == record["seed_start"]
    assert call["policy"] == f"ppo:{tmp_path / 'ckpt/good.pt'}"
    assert record["result"]["policy"] == "ppo:ckpt/good.pt"  # recorded as submitted, not as this machine's path
    assert (call["suite"], call["robot"], call["preset"], call["noise_mode"]) == (
        "fmb",
        "panda",
        "paper",
        "in_hand",
    )
    assert (call["episodes"], call["max_steps"], call["tasks"], call["until_success"], call["noise"]) == (
        50,
        100,
        None,
        False,
        1.0,
    )
    assert json.loads((tmp_path / "verified" / "mine.json").read_text()) == record
    assert record["episodes"] == 50 and record["protocol_episodes"] == 100
    assert entry.status == checks.VERIFIED
    row = tables.tables([entry])[0].rows[0]
    assert row.cell_flags == [True] * 8
    text = tables.render_markdown(tables.tables([entry]))
    assert "| 1 | mine | verified | 0.80 |" in text and "0.76 [" in text and "(50/task, seeds " in text


def test_every_verification_draws_a_fresh_salt(tmp_path):
    first, *_ = _verified_board(tmp_path, claim=80, measured=80)
    second, *_ = _verified_board(tmp_path, claim=80, measured=80)
    assert first["salt"] != second["salt"] and first["seed_start"] != second["seed_start"]


def test_a_verification_runs_at_least_half_the_protocols_episodes(tmp_path):
    path = write(tmp_path, "mt", v2_results(MIXED))
    with pytest.raises(trust.VerificationRefused, match=r"--episodes 49: a verification runs at least 50 per task"):
        trust.verify(path, tmp_path / "verified", tmp_path, episodes=49, evaluate_fn=pytest.fail)


def test_verification_seeds_that_overlap_the_claims_are_refused(tmp_path):
    sha = save_checkpoint(tmp_path, "ckpt/good.pt")
    doc = v2_results(MIXED, policy="ppo:ckpt/good.pt", checkpoint_sha256=sha)
    weights = checks.weights_sha256({"w": torch.zeros(2)})
    doc["protocol"]["seed_start"] = verification_seed_start(trust.seed_key(doc, SALT, weights)) - 50
    path = write(tmp_path, "lucky", doc)
    with pytest.raises(trust.VerificationRefused, match=r"lucky.json: the verification seeds .* overlap the claim's"):
        trust.verify(path, tmp_path / "verified", tmp_path, salt=SALT, evaluate_fn=pytest.fail)


def test_a_claim_beyond_the_re_measurement_s_noise_is_flagged(tmp_path):
    record, _, entry, _, _ = _verified_board(tmp_path, claim=95, measured=40)
    assert not record["comparison"]["consistent"] and entry.status == checks.FLAGGED
    assert record["comparison"]["difference_ci95"][0] > 0.4
    assert tables.tables([entry])[0].rows[0].cell_flags == [False] * 8
    rendered = tables.render_markdown(tables.tables([entry]))
    assert "**flagged**: claim and re-measurement differ beyond their noise" in rendered


def _doc(failures_per_task: list[int], seed: int) -> dict:
    """A results document of 100 episodes per task with these failures each, at episodes drawn from ``seed``."""
    rng = random.Random(seed)
    tasks = {}
    for k, failures in enumerate(failures_per_task):
        failed = set(rng.sample(range(100), failures))
        outcomes = [int(e not in failed) for e in range(100)]
        tasks[f"t{k}"] = {"outcomes": outcomes, "successes": sum(outcomes), "episodes": 100}
    return {"tasks": tasks, "mean_success": sum(t["successes"] for t in tasks.values()) / (100 * len(tasks))}


def test_a_claim_is_compared_as_a_sample_not_as_an_exact_number():
    """A perfect claim (800 of 800) against a re-run that misses 5 of 800 lies outside the re-run's interval, yet the
    two are one policy's samples (Fisher's exact test: p = 0.06); the difference's interval holds 0. A claim of 0.90
    against a re-run at 0.80 does not; 0.80 against 0.78 does."""
    perfect, rerun = _doc([0] * 8, seed=0), _doc([1] * 5 + [0] * 3, seed=1)
    assert trust.measured_interval(rerun)[2] < perfect["mean_success"]  # alone, outside the re-run's interval
    low, high = trust.difference_interval(perfect, rerun)
    assert low < 0 < high
    honest = _doc([20] * 8, seed=2)
    assert trust.difference_interval(_doc([10] * 8, seed=3), honest)[0] > 0
    low, high = trust.difference_interval(honest, _doc([22] * 8, seed=4))
    assert low < 0 < high


def test_editing_a_verified_submission_makes_its_verification_stale(tmp_path):
    _, _, _, path, _ = _verified_board(tmp_path, claim=80, measured=80)
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "name": "mine, renamed"}))
    (entry,), errors = submissions.load_submissions(path.parent, tmp_path / "verified", tmp_path)
    assert errors == [] and entry.stale and entry.status == checks.UNVERIFIED
    assert "verification is of an earlier version of this file" in tables.tables([entry])[0].rows[0].note


def test_a_verified_record_of_another_protocol_is_rejected(tmp_path):
    _, _, _, path, _ = _verified_board(tmp_path, claim=80, measured=80)
    record_path = tmp_path / "verified" / "mine.json"
    record = json.loads(record_path.read_text())
    record["result"]["protocol"]["noise_mode"] = "hidden"
    record_path.write_text(json.dumps(record))
    _, errors = submissions.load_submissions(path.parent, tmp_path / "verified", tmp_path)
    assert errors == ["verified/mine.json: result was measured under another protocol (noise_mode differ)"]


def test_a_verified_record_without_its_submission_is_an_error(tmp_path):
    _, _, _, path, _ = _verified_board(tmp_path, claim=80, measured=80)
    path.rename(path.with_name("renamed.json"))
    _, errors = submissions.load_submissions(path.parent, tmp_path / "verified", tmp_path)
    assert errors == ["verified/mine.json: no submission mine.json"]


def test_legacy_and_self_reported_entries_are_not_re_run(tmp_path):
    legacy = write(tmp_path, "old", v1_results(MIXED))
    with pytest.raises(trust.VerificationRefused, match="old.json: legacy"):
        trust.verify(legacy, tmp_path / "verified", tmp_path, evaluate_fn=pytest.fail)
    mine = write(tmp_path, "mine", v2_results(MIXED, policy="ppo:elsewhere.pt", checkpoint_sha256="0" * 64))
    with pytest.raises(trust.VerificationRefused, match="self-reported .checkpoint elsewhere.pt is not shipped"):
        trust.verify(mine, tmp_path / "verified", tmp_path, evaluate_fn=pytest.fail)
