"""The leaderboard builder: it accepts ``mani-assembly evaluate`` results, rejects inconsistent ones, ranks by mean."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from mani_assembly.cad.fmb import PEG_NAMES
from mani_assembly.evaluation.evaluate import RESULTS_SCHEMA_VERSION
from mani_assembly.evaluation.stats import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("leaderboard_build", ROOT / "leaderboard" / "build.py")
board = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(board)


def results(successes: list[int], episodes: int = 100, noise: float = 1.0) -> dict:
    tasks = {
        peg: {
            "success_rate": k / episodes,
            "episodes": episodes,
            "successes": k,
            "ci95": list(wilson_interval(k, episodes)),
        }
        for peg, k in zip(PEG_NAMES, successes, strict=True)
    }
    return {
        "schema_version": RESULTS_SCHEMA_VERSION,
        "suite": "fmb",
        "policy": "motion_tracking",
        "robot": "panda",
        "pose_noise": {"position_m": 0.004 * noise, "rotation_deg": 4.0 * noise},
        "mean_success": sum(t["success_rate"] for t in tasks.values()) / len(tasks),
        "tasks": tasks,
    }


def test_a_consistent_results_document_is_valid():
    assert board.check_results(results([50, 60, 70, 80, 90, 100, 0, 10])) == []


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (lambda d: d["tasks"].pop("arch"), "tasks missing from suite 'fmb': arch"),
        (lambda d: d["tasks"]["oval"].update(successes=99), "task oval: success_rate"),
        (lambda d: d["tasks"]["round"].update(ci95=[0.0, 1.0]), "task round: ci95"),
        (lambda d: d.update(mean_success=0.99), "mean_success 0.99"),
        (lambda d: d.update(schema_version=0), "schema_version is 0"),
        (lambda d: d["tasks"]["hexagon"].update(successes=101, success_rate=1.01), "task hexagon: episodes/successes"),
    ],
)
def test_an_inconsistent_document_is_rejected_naming_the_field(tamper, message):
    doc = results([50, 60, 70, 80, 90, 100, 0, 10])
    tamper(doc)
    errors = board.check_results(doc)
    assert any(message in e for e in errors), errors


def test_ranking_is_by_mean_and_partial_protocols_are_unranked(tmp_path):
    strong, weak = results([90] * 8), results([40] * 8)
    short = results([20] * 8, episodes=20)  # a higher mean than `weak`, but too few episodes to rank
    noiseless = results([100] * 8, noise=0.0)
    for name, doc in [("weak", weak), ("strong", strong), ("short", short), ("noiseless", noiseless)]:
        (tmp_path / f"{name}.json").write_text(json.dumps(doc))
    (tmp_path / "broken.json").write_text("{")
    docs, errors = board.load_submissions(tmp_path)
    assert errors == [e for e in errors if e.startswith("broken.json: not JSON")] and len(errors) == 1
    table = board.render(docs).splitlines()
    ranked = [line for line in table if line.startswith("| 1 |") or line.startswith("| 2 |")]
    assert ranked[0].startswith("| 1 | strong |") and ranked[1].startswith("| 2 | weak |")
    assert any("short (20 episodes, 4 mm noise; unranked)" in line for line in table)
    assert any("noiseless (100 episodes, 0 mm noise; unranked)" in line for line in table)


def test_every_committed_submission_is_valid():
    docs, errors = board.load_submissions(ROOT / "leaderboard" / "submissions")
    assert errors == []
    assert docs, "the baselines' results should be on the board"


def assembly_results(rate_of, episodes: int = 50) -> dict:
    from mani_assembly.evaluation.evaluate import assembly_summaries, suites

    tasks = {}
    for t in suites()["assemblies"]:
        k = rate_of(t)
        tasks[t] = {
            "success_rate": k / episodes,
            "episodes": episodes,
            "successes": k,
            "ci95": list(wilson_interval(k, episodes)),
        }
    return {
        "schema_version": RESULTS_SCHEMA_VERSION,
        "suite": "assemblies",
        "policy": "motion_tracking",
        "robot": "floating_panda_gripper",
        "pose_noise": {"position_m": 0.004, "rotation_deg": 4.0},
        "mean_success": sum(t["success_rate"] for t in tasks.values()) / len(tasks),
        "tasks": tasks,
        "assemblies": assembly_summaries(tasks),
    }


def test_the_assembly_suite_is_checked_ranked_and_rendered_per_assembly():
    strong = assembly_results(lambda t: 45)
    weak = assembly_results(lambda t: 10 if t.startswith("drone") else 40)
    assert board.check_results(strong) == [] and board.check_results(weak) == []
    del weak["tasks"]["drone/3"]
    assert any("tasks missing from suite 'assemblies': drone/3" in e for e in board.check_results(weak))
    weak = assembly_results(lambda t: 10 if t.startswith("drone") else 40)
    text = board.render([("strong", strong), ("weak", weak)])
    section = text[text.index("## assemblies") :]
    assert "| beams | stool | plumber_block | gamepad | toy_car | drone |" in section.replace(
        "| # | entry | robot ", ""
    )
    assert section.index("strong") < section.index("weak")
    assert "| 2 | weak | floating_panda_gripper | 0.80 | 0.80 | 0.80 | 0.80 | 0.80 | 0.20 |" in section


def test_assembly_summaries_pool_the_steps_and_multiply_their_rates():
    from mani_assembly.evaluation.evaluate import assembly_summaries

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
