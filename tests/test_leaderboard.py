"""The leaderboard builder: protocol checks (one rejection line per reason, naming the file), one table per
suite x robot x preset x noise mode (ranked readings first, the observation reading unranked, self-reported entries
apart), schema-1 files listed as legacy. The helpers here (``v2_results``, ``board``)
are shared with ``test_leaderboard_trust.py`` and ``test_leaderboard_site.py``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _results import POSE_NOISE, protocol_block, task_result

from leaderboard import build as board
from leaderboard import checks, submissions, tables
from mani_assembly.cad.fmb import PEG_NAMES
from mani_assembly.evaluation.results import assembly_summaries
from mani_assembly.evaluation.stats import paired_bootstrap_mean, wilson_interval
from mani_assembly.protocol import DEFAULT_NOISE_MODE, ENV_HORIZON_LIMITS, ROBOTS, protocol_episodes, suites

ROOT = Path(__file__).resolve().parents[1]


def finalize(doc: dict) -> dict:
    """Recompute every derived number of a schema-2 document from its outcomes (after a fixture changed them)."""
    for task in doc["tasks"].values():
        n, k = len(task["outcomes"]), sum(task["outcomes"])
        task.update(episodes=n, successes=k, success_rate=k / n, success_once=k / n, ci95=list(wilson_interval(k, n)))
        task["success_at_end"] = min(task.get("success_at_end", k / n), k / n)
    doc["mean_success"] = sum(t["success_rate"] for t in doc["tasks"].values()) / len(doc["tasks"])
    _, low, high = paired_bootstrap_mean([t["outcomes"] for t in doc["tasks"].values()])
    doc["mean_ci95"] = [low, high]
    if doc["suite"] != "fmb":
        doc["assemblies"] = assembly_summaries(doc["tasks"])
    return doc


def v2_results(
    successes,
    suite: str = "fmb",
    robot: str = "panda",
    preset: str | None = None,
    noise_mode: str = DEFAULT_NOISE_MODE,
    policy: str = "motion_tracking",
    episodes: int | None = None,
    checkpoint_sha256: str | None = None,
    name: str | None = None,
    seed: int = 0,
) -> dict:
    """A schema-2 results document as ``mani-assembly evaluate`` writes it: ``successes`` per task (a list in suite
    order, or a function of the task name), outcomes spread over the episodes by ``seed``."""
    tasks = suites()[suite]
    episodes = episodes or protocol_episodes(suite)
    counts = successes if isinstance(successes, list) else [successes(t) for t in tasks]
    rng = np.random.default_rng(seed)
    doc_tasks = {}
    for task, k in zip(tasks, counts, strict=True):
        outcomes = [0] * episodes
        for i in rng.permutation(episodes)[:k]:
            outcomes[int(i)] = 1
        doc_tasks[task] = {"outcomes": outcomes, "success_at_end": k / episodes, "wall_time_s": 1.0}
    doc = {
        "schema_version": 2,
        "suite": suite,
        "policy": policy,
        "robot": robot,
        "protocol": protocol_block(robot, preset or ("paper" if suite == "fmb" else "plan"), noise_mode, episodes),
        "pose_noise": dict(POSE_NOISE),
        "package_version": "0.1.0",
        "checkpoint_sha256": checkpoint_sha256,
        "tasks": doc_tasks,
        "created": "2026-12-16T00:00:00+00:00",
        "wall_time_s": 10.0,
        "command": "mani-assembly evaluate ...",
    }
    if name:
        doc["name"] = name
    return finalize(doc)


def v1_results(successes: list[int], episodes: int = 100, noise: float = 1.0) -> dict:
    """A schema-1 document (what the committed submissions are): no protocol fields, no outcomes."""
    tasks = {peg: task_result(k, episodes) for peg, k in zip(PEG_NAMES, successes, strict=True)}
    return {
        "schema_version": 1,
        "suite": "fmb",
        "policy": "motion_tracking",
        "robot": "panda",
        "pose_noise": {"position_m": 0.004 * noise, "rotation_deg": 4.0 * noise},
        "mean_success": sum(t["success_rate"] for t in tasks.values()) / len(tasks),
        "tasks": tasks,
    }


def write(folder: Path, name: str, doc: dict) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.json"
    path.write_text(json.dumps(doc))
    return path


MIXED = [50, 60, 70, 80, 90, 100, 0, 10]


def test_a_schema_2_document_as_evaluate_writes_it_is_valid_and_verifiable():
    errors, trusted = checks.check_submission(v2_results(MIXED))
    assert errors == []
    assert trusted.level == checks.UNVERIFIED and trusted.reason == "scripted policy motion_tracking"


def _set(path: str, value):
    def tamper(doc):
        *parents, last = path.split(".")
        target = doc
        for p in parents:
            target = target[p]
        target[last] = value

    return tamper


def _outcomes(task: str, change):
    def tamper(doc):
        doc["tasks"][task]["outcomes"] = change(doc["tasks"][task]["outcomes"])

    return tamper


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (lambda d: d.pop("protocol"), "protocol fields missing: robot, preset, noise_mode, pose_noise, horizon"),
        (lambda d: d["protocol"].pop("noise_mode"), "protocol fields missing: noise_mode"),
        (_set("protocol.horizon", 150), "protocol.horizon 150 is beyond the env limit 100 (FMBPegInsert-v1)"),
        (_set("protocol.env_horizon_limit", 500), "protocol.env_horizon_limit 500 is not FMBPegInsert-v1's limit 100"),
        (_set("protocol.preset", "easy"), "protocol.preset 'easy' is not one of: paper, hard (suite fmb)"),
        (_set("protocol.preset", "plan"), "protocol.preset 'plan' is not one of: paper, hard (suite fmb)"),
        (_set("protocol.noise_mode", "none"), "protocol.noise_mode 'none' is not one of: in_hand, hidden, observation"),
        (_set("protocol.pose_noise", {"position_m": 0.002, "rotation_deg": 2.0}), "protocol.pose_noise"),
        (_set("protocol.reset_mode", "random"), "protocol.reset_mode 'random' is not 'nominal'"),
        (_set("protocol.until_success", True), "protocol.until_success is True: the protocol runs every episode"),
        (_set("protocol.seed_start", -1), "protocol.seed_start -1 must be a non-negative integer"),
        (_set("protocol.robot", "ur5"), "protocol.robot 'ur5' is not one of: panda, floating_panda_gripper, xarm7"),
        (_set("robot", "xarm7"), "robot 'xarm7' != protocol.robot 'panda'"),
        (_set("protocol.episodes", 20), "protocol.episodes 20 is not the protocol's 100 per task (suite fmb)"),
        (lambda d: d["tasks"]["arch"].update(episodes=99), "tasks with other than protocol.episodes = 100 episodes"),
        (_outcomes("oval", lambda o: [1 - o[0], *o[1:]]), "task oval: outcomes sum to"),
        (_outcomes("oval", lambda o: o[:-1]), "task oval: 99 outcomes for 100 episodes"),
        (_outcomes("oval", lambda o: [2, *o[1:]]), "task oval: outcomes must be a list of 0/1"),
        (lambda d: d["tasks"]["round"].update(success_at_end=0.99), "task round: success_at_end 0.99 must be a rate"),
        (lambda d: d["tasks"]["round"].update(ci95=[0.0, 1.0]), "task round: ci95 [0.0, 1.0] is not the Wilson"),
        (lambda d: d["tasks"]["oval"].update(successes=99), "task oval: success_rate"),
        (_set("mean_success", 0.99), "mean_success 0.99 != mean of the task rates"),
        (_set("mean_ci95", [0.0, 1.0]), "mean_ci95 [0.0, 1.0] is not the paired bootstrap interval"),
        (lambda d: d["tasks"].pop("arch"), "tasks missing from suite 'fmb': arch"),
        (lambda d: d["tasks"].update(drone=d["tasks"]["oval"]), "tasks not in suite 'fmb': drone"),
        (_set("schema_version", 3), "schema_version is 3, expected 2"),
        (_set("zero_shot", "yes"), "zero_shot 'yes' must be true or false"),
        (lambda d: d.pop("package_version"), "package_version missing"),
    ],
)
def test_an_off_protocol_or_inconsistent_document_is_rejected_naming_the_reason(tamper, message):
    doc = v2_results(MIXED)
    tamper(doc)
    errors = checks.check_results(doc)
    assert any(message in e for e in errors), errors


def test_the_assembly_suites_have_their_own_episodes_and_preset():
    assert checks.check_results(v2_results(lambda t: 25, suite="assemblies", robot="floating_panda_gripper")) == []
    bevelled = v2_results(lambda t: 25, suite="beams", robot="floating_panda_gripper", preset="paper")
    assert checks.check_results(bevelled) == []
    wrong = v2_results(lambda t: 50, suite="beams", robot="floating_panda_gripper", preset="hard", episodes=100)
    errors = checks.check_results(wrong)
    assert "protocol.episodes 100 is not the protocol's 50 per step (suite beams)" in errors
    assert "protocol.preset 'hard' is not one of: plan, paper (suite beams)" in errors


def test_check_prints_one_line_per_reason_naming_the_file_and_exits_1(tmp_path, capsys):
    doc = v2_results(MIXED)
    doc["protocol"].update(horizon=400, reset_mode="random")
    path = write(tmp_path, "late", doc)
    assert board.main(["--check", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith(f"{path}: ") for line in err)
    assert "horizon 400 is beyond the env limit" in err[0] and "reset_mode 'random'" in err[1]
    assert board.main(["--check", str(write(tmp_path, "fine", v2_results(MIXED)))]) == 0
    assert "valid, verifiable (scripted policy motion_tracking)" in capsys.readouterr().out


def test_a_build_with_a_rejected_file_exits_1_naming_it_and_writes_nothing(tmp_path, capsys):
    subs = tmp_path / "submissions"
    write(subs, "good", v2_results(MIXED))
    bad = v2_results(MIXED)
    bad["protocol"]["until_success"] = True
    write(subs, "bad", bad)
    (subs / "broken.json").write_text("{")
    out, site = tmp_path / "LEADERBOARD.md", tmp_path / "site"
    args = ["--submissions", str(subs), "--verified", str(tmp_path / "verified"), "--out", str(out)]
    assert board.main([*args, "--site", str(site)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert any(e.startswith("bad.json: protocol.until_success is True") for e in err)
    assert any(e.startswith("broken.json: not JSON") for e in err)
    assert not any(e.startswith("good.json") for e in err)
    assert not out.exists() and not site.exists()


def entry_of(file: str, doc: dict) -> submissions.Entry:
    errors, trusted = checks.check_submission(doc)
    assert errors == [], errors
    return submissions.Entry(file, doc, trusted, "0" * 64)


def test_entries_are_ranked_only_within_their_protocol(tmp_path):
    subs = tmp_path / "submissions"
    write(subs, "strong", v2_results([90] * 8, name="strong"))
    write(subs, "weak", v2_results([40] * 8, name="weak"))
    write(subs, "tie", v2_results([40] * 8, name="tie", seed=1))
    write(subs, "hard", v2_results([95] * 8, name="hard board", preset="hard"))  # best mean, other protocol
    write(subs, "hidden", v2_results([99] * 8, name="hidden", noise_mode="hidden"))
    write(subs, "observed", v2_results([97] * 8, name="observed", noise_mode="observation"))
    write(subs, "xarm", v2_results([10] * 8, name="on xarm", robot="xarm7"))
    write(subs, "steps", v2_results(lambda t: 20, name="steps", suite="assemblies", robot="floating_panda_gripper"))
    write(subs, "old", v1_results([100] * 8))
    entries, errors = submissions.load_submissions(subs, tmp_path / "verified")
    assert errors == []
    shown = tables.tables(entries)
    assert [(t.kind, t.key) for t in shown] == [
        ("ranked", ("fmb", "panda", "paper", "in_hand")),
        ("ranked", ("fmb", "panda", "paper", "hidden")),
        ("ranked", ("fmb", "panda", "hard", "in_hand")),
        ("ranked", ("fmb", "xarm7", "paper", "in_hand")),
        ("ranked", ("assemblies", "floating_panda_gripper", "plan", "in_hand")),
        ("unranked", ("fmb", "panda", "paper", "observation")),
        ("legacy", ("fmb",)),
    ]
    main = shown[0]
    assert [(r.rank, r.entry.name) for r in main.rows] == [("1", "strong"), ("2", "tie"), ("2", "weak")]
    assert [(r.rank, r.entry.name) for r in shown[2].rows] == [("1", "hard board")]
    assert shown[4].columns == ["beams", "stool", "plumber_block", "gamepad", "toy_car", "drone"]
    assert [(r.rank, r.entry.name) for r in shown[5].rows] == [("–", "observed")]
    legacy = shown[-1]
    assert legacy.legacy and [(r.rank, r.entry.status) for r in legacy.rows] == [("–", "legacy")]
    text = tables.render_markdown(shown)
    assert "## fmb · panda · preset paper · noise in_hand" in text
    assert "## fmb · panda · preset paper · noise observation (unranked)" in text
    assert "## fmb (legacy, unranked: no protocol fields)" in text
    assert "| 1 | strong | not re-run | 0.90 |" in text
    assert "| – | observed | not re-run | 0.97 |" in text
    assert "| – | old (panda, 100 episodes per task, 4 mm noise) | legacy | 1.00 |" in text


def test_the_observation_reading_is_unranked_and_headed_by_the_blind_push_score():
    floating = {"robot": "floating_panda_gripper", "noise_mode": "observation"}
    learned = entry_of("a.json", v2_results([98] * 8, name="learned", **floating))
    (table,) = tables.tables([learned])
    assert table.kind == tables.UNRANKED and not table.ranked and table.rows[0].rank == "–"
    reason = tables.OBSERVATION_REASON
    assert reason.startswith("a blind push that reads no observation passes this reading: it does not measure")
    assert table.ranking_line == f"Unranked. Blind push: 0.975 mean success (measured over 40 episodes); {reason}"
    push = entry_of("push.json", v2_results([90] * 8, name="push", policy="blind_push", **floating))
    table = tables.tables([learned, push])[0]
    assert "Blind push: 0.900 mean success (entry push)" in table.ranking_line
    on_panda = entry_of("p.json", v2_results([50] * 8, noise_mode="observation"))
    assert "Blind push: not measured for this protocol" in tables.tables([on_panda])[0].ranking_line
    text = tables.render_markdown(tables.tables([learned, push]))
    assert f"Unranked. Blind push: 0.900 mean success (entry push); {reason}." in text


def test_floors_are_shown_in_a_ranked_table_below_the_ranked_rows_and_never_ranked():
    floors = [
        entry_of("push.json", v2_results([95] * 8, name="push", policy="blind_push")),
        entry_of("random.json", v2_results([0] * 8, name="random", policy="random")),
    ]
    learned = entry_of("mine.json", v2_results([30] * 8, name="mine", policy="motion_tracking"))
    (table,) = tables.tables([*floors, learned])
    assert [(r.rank, r.entry.name) for r in table.rows] == [("1", "mine"), ("floor", "push"), ("floor", "random")]
    assert all(checks.check_submission(e.doc)[1].level == checks.UNVERIFIED for e in floors)  # scripted: re-runnable
    text = tables.render_markdown([table])
    assert "| floor | push (floor: a scripted controller no benchmark should let pass) | not re-run | 0.95 |" in text


def test_self_reported_entries_are_listed_apart_and_never_ranked():
    inflated = entry_of("big.json", v2_results([100] * 8, name="big claim", policy="my_policy_v9"))
    honest = entry_of("mt.json", v2_results([10] * 8, name="motion tracking"))
    ranked, apart = tables.tables([inflated, honest])
    assert ranked.kind == tables.RANKED and [(r.rank, r.entry.name) for r in ranked.rows] == [("1", "motion tracking")]
    assert apart.kind == tables.SELF_REPORTED_TABLE and [(r.rank, r.entry.name) for r in apart.rows] == [
        ("–", "big claim")
    ]
    assert apart.title == "fmb · panda · preset paper · noise in_hand · self-reported (not ranked)"
    text = tables.render_markdown([ranked, apart])
    assert text.index("| 1 | motion tracking |") < text.index("| – | big claim (policy 'my_policy_v9' cannot be re-run")


def test_a_shorter_horizon_is_on_protocol_and_shown_in_the_row():
    doc = v2_results(MIXED)
    doc["protocol"]["horizon"] = 60
    assert checks.check_results(doc) == []
    entry = submissions.Entry("short.json", doc, checks.check_submission(doc)[1], "0" * 64)
    assert "horizon 60 of 100" in tables.tables([entry])[0].rows[0].note


def test_schema_1_files_are_checked_and_listed_as_legacy_unranked():
    doc = v1_results([10, 12, 14, 16, 18, 20, 0, 2], episodes=20, noise=0.0)
    errors, trusted = checks.check_submission(doc)
    assert errors == [] and trusted.level == checks.LEGACY
    assert trusted.reason == "legacy, unranked: no protocol fields"
    doc["tasks"]["oval"]["successes"] = 3
    assert any(e.startswith("task oval: success_rate") for e in checks.check_results(doc))


def test_every_committed_submission_is_valid_and_the_committed_board_is_current():
    entries, errors = submissions.load_submissions(
        ROOT / "leaderboard" / "submissions", ROOT / "leaderboard" / "verified"
    )
    assert errors == []
    assert entries, "the baselines' results should be on the board"
    assert (ROOT / "leaderboard" / "LEADERBOARD.md").read_text() == tables.render_markdown(tables.tables(entries))


def test_names_cannot_break_the_markdown_table():
    doc = v2_results(MIXED, name="a | b\nc")
    entry = submissions.Entry("x.json", doc, checks.check_submission(doc)[1], "0" * 64)
    line = next(x for x in tables.render_markdown(tables.tables([entry])).splitlines() if x.startswith("| 1 |"))
    assert "a \\| b c" in line and line.count(" | ") == 12  # 13 cells: nothing split


def test_one_assembly_is_ranked_per_step_and_the_assemblies_suite_per_assembly():
    beams = v2_results(lambda t: 40, suite="beams", robot="floating_panda_gripper")
    entry = submissions.Entry("b.json", beams, checks.check_submission(beams)[1], "0" * 64)
    assert tables.tables([entry])[0].columns == list(suites()["beams"])
    everything = v2_results(
        lambda t: 10 if t.startswith("drone") else 40, suite="assemblies", robot="floating_panda_gripper"
    )
    cols = checks.columns(everything)
    assert cols["drone"][0] == pytest.approx(0.2) and cols["beams"][0] == pytest.approx(0.8)
    assert cols["drone"][1:] == pytest.approx(everything["assemblies"]["drone"]["ci95"])


def test_the_protocol_constants_are_the_packages():
    import gymnasium as gym

    import mani_assembly.envs  # noqa: F401
    from mani_assembly.envs.insertion.env import InsertionEnv

    assert {e: gym.spec(e).max_episode_steps for e in ENV_HORIZON_LIMITS} == ENV_HORIZON_LIMITS
    assert set(ROBOTS) == set(InsertionEnv.SUPPORTED_ROBOTS)


def test_assembly_summaries_pool_the_steps_and_multiply_their_rates():
    tasks = {
        "beams/0": {"success_rate": 0.5, "successes": 5, "episodes": 10},
        "beams/1": {"success_rate": 1.0, "successes": 10, "episodes": 10},
        "drone/0": {"success_rate": 0.2, "successes": 2, "episodes": 10},
    }
    out = assembly_summaries(tasks)
    assert out["beams"]["mean_step_success"] == pytest.approx(0.75)
    assert out["beams"]["pooled_success"] == pytest.approx(0.75)
    assert out["beams"]["product_of_steps"] == pytest.approx(0.5)
    assert out["beams"]["ci95"] == pytest.approx(list(wilson_interval(15, 20)))
    assert out["drone"]["steps"] == 1
