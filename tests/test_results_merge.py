"""Merging re-run tasks into a suite's results document (``mani_assembly.evaluation.merge``): the update's tasks
replace the base's, the suite's numbers follow, and an update under another protocol is refused by name."""

from __future__ import annotations

import json

import pytest

from mani_assembly.evaluation.merge import main, merge_results


def _task(outcomes: list[int]) -> dict:
    n, wins = len(outcomes), sum(outcomes)
    return {"success_rate": wins / n, "episodes": n, "successes": wins, "outcomes": outcomes}


def _doc(tasks: dict, **changes) -> dict:
    protocol = {"robot": "panda", "preset": "plan", "episodes": 4, "seed_start": 0, "until_success": True}
    doc = {
        "suite": "assemblies",
        "policy": "motion_tracking",
        "robot": "panda",
        "checkpoint_sha256": None,
        "protocol": protocol,
        "pose_noise": {"position_m": 0.004, "rotation_deg": 4.0},
        "tasks": tasks,
        "mean_success": sum(t["success_rate"] for t in tasks.values()) / len(tasks),
        "assemblies": {},
        "command": "base",
    }
    return doc | changes


def test_the_update_replaces_its_tasks_and_the_suite_numbers_follow():
    base = _doc({"beams/0": _task([1, 1, 0, 0]), "gamepad/0": _task([0, 0, 0, 0]), "gamepad/1": _task([1, 0, 0, 0])})
    update = _doc({"gamepad/0": _task([1, 1, 1, 1])}, suite="gamepad", command="again", created="today")
    merged = merge_results(base, update)
    assert merged["tasks"]["gamepad/0"]["successes"] == 4 and merged["tasks"]["beams/0"] == base["tasks"]["beams/0"]
    assert merged["mean_success"] == pytest.approx((0.5 + 1.0 + 0.25) / 3)
    assert merged["assemblies"]["gamepad"]["mean_step_success"] == pytest.approx(0.625)
    assert merged["assemblies"]["beams"]["product_of_steps"] == pytest.approx(0.5)
    assert merged["merged"] == [{"tasks": ["gamepad/0"], "command": "again", "created": "today"}]
    assert merged["suite"] == "assemblies" and merged["command"] == "base"
    assert base["tasks"]["gamepad/0"]["successes"] == 0  # the inputs are left as they were


def test_another_protocol_or_unknown_tasks_are_refused(tmp_path):
    base = _doc({"gamepad/0": _task([0, 1])})
    with pytest.raises(ValueError, match="protocol"):
        merge_results(base, _doc({"gamepad/0": _task([1, 1])}, protocol={**base["protocol"], "preset": "paper"}))
    with pytest.raises(ValueError, match="policy"):
        merge_results(base, _doc({"gamepad/0": _task([1, 1])}, policy="random"))
    with pytest.raises(ValueError, match=r"tasks the base does not: \['stool/0'\]"):
        merge_results(base, _doc({"stool/0": _task([1, 1])}))
    (tmp_path / "base.json").write_text(json.dumps(base))
    (tmp_path / "bad.json").write_text(json.dumps(_doc({"gamepad/0": _task([1])}, robot="xarm7")))
    with pytest.raises(SystemExit):
        main([str(tmp_path / "base.json"), str(tmp_path / "bad.json"), "--out", str(tmp_path / "out.json")])
    (tmp_path / "good.json").write_text(json.dumps(_doc({"gamepad/0": _task([1, 1])})))
    assert main([str(tmp_path / "base.json"), str(tmp_path / "good.json"), "--out", str(tmp_path / "out.json")]) == 0
    assert json.loads((tmp_path / "out.json").read_text())["mean_success"] == 1.0
