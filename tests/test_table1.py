"""baselines/table1.py: rows grouped by variant and protocol, the mean and spread over training seeds, the paired
bootstrap interval of each row, the blind-push floor beside every row of its protocol, and the paper's means on the
paper's protocol only."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from _results import protocol_block

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines"))
import table1  # noqa: E402

from mani_assembly.evaluation.stats import paired_bootstrap_mean, wilson_interval  # noqa: E402

PEGS = ("rectangle", "round", "hexagon")


def _doc(policy: str, rates: tuple[float, ...], noise_mode="in_hand", preset="paper", robot="panda", **extra):
    episodes = 20
    tasks = {}
    for peg, rate in zip(PEGS, rates):
        wins = round(rate * episodes)
        outcomes = [1] * wins + [0] * (episodes - wins)
        tasks[peg] = {
            "success_rate": wins / episodes,
            "episodes": episodes,
            "successes": wins,
            "ci95": list(wilson_interval(wins, episodes)),
            "outcomes": outcomes,
        }
    doc = {
        "schema_version": 2,
        "suite": "fmb",
        "policy": policy,
        "robot": robot,
        "protocol": protocol_block(robot, preset, noise_mode, episodes),
        "mean_success": sum(t["success_rate"] for t in tasks.values()) / len(tasks),
        "tasks": tasks,
    }
    doc.update(extra)
    return doc


def _write(tmp_path: Path, docs: dict[str, dict]) -> list[str]:
    paths = []
    for name, doc in docs.items():
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(doc))
        paths.append(str(path))
    return paths


def test_seeds_of_one_variant_are_one_row_with_their_spread(tmp_path, capsys):
    docs = {
        "mt": _doc("motion_tracking", (0.5, 0.6, 0.7)),
        "mt_observation": _doc("motion_tracking", (0.3, 0.3, 0.3), noise_mode="observation"),
        "push": _doc("blind_push", (0.1, 0.2, 0.0)),
        "s1": _doc("ppo:ckpt/equiv_guided_seed1.pt", (0.9, 0.8, 1.0)),
        "s2": _doc("ppo:ckpt/equiv_guided_seed2.pt", (0.7, 0.8, 0.9)),
        "s3": _doc("ppo:ckpt/other_name.pt", (0.6, 0.6, 0.6), training_seed=3),  # seed from the results
        "hyb": _doc("hybrid:ckpt/equiv_guided_seed1.pt", (1.0, 1.0, 0.95)),
    }
    docs["s3"]["policy"] = "ppo:ckpt/equiv_guided.pt"
    out = tmp_path / "table"
    table1.main([*_write(tmp_path, docs), "--out", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [(r["variant"], r["noise_mode"], r["n_files"]) for r in rows] == [
        ("motion_tracking", "in_hand", 1),
        ("motion_tracking", "observation", 1),
        ("blind_push", "in_hand", 1),
        ("equiv_guided", "in_hand", 3),
        ("hybrid:equiv_guided", "in_hand", 1),
    ]
    seeds = rows[3]
    assert seeds["training_seeds"] == [1, 2, 3]
    means = [docs[k]["mean_success"] for k in ("s1", "s2", "s3")]
    assert seeds["mean_success"] == pytest.approx(np.mean(means))
    assert seeds["seed_spread"]["std"] == pytest.approx(np.std(means, ddof=1))
    assert seeds["tasks"]["rectangle"] == {"mean": pytest.approx(0.7333333), "min": 0.6, "max": 0.9}
    # the row's interval: episodes resampled jointly over every seed's and task's outcomes
    stacked = [docs[k]["tasks"][p]["outcomes"] for k in ("s1", "s2", "s3") for p in PEGS]
    assert seeds["ci95_paired_bootstrap"] == list(paired_bootstrap_mean(stacked)[1:])
    # these rows are on the Panda arm: the paper's Table 1 has no numbers for it (next test)
    assert [r["paper_mean"] for r in rows] == [None] * 5
    markdown = out.with_suffix(".md").read_text()
    lines = markdown.splitlines()
    assert lines[2].startswith("| motion_tracking (panda, 20 ep.) | paper | in_hand | 0.50 [")  # Wilson cells
    assert lines[2].endswith("| 0.10 |  |")  # the floor of its protocol beside it
    assert lines[3].startswith("| motion_tracking (panda, 20 ep.) | paper | observation (unranked) | 0.30 [")
    assert lines[3].endswith("| not run |  |")  # no blind push was run under that reading
    assert lines[4].startswith("| blind_push (floor) (panda, 20 ep.) | paper | in_hand | 0.10 [")
    assert "| equiv_guided (panda, 20 ep., seeds 1, 2, 3) | paper | in_hand | 0.73 (0.60-0.90) |" in markdown
    assert "| hybrid:equiv_guided (panda, 20 ep., seed 1) | paper | in_hand |" in markdown  # a lone seed is named
    assert f"{np.mean(means):.2f} ± {np.std(means, ddof=1):.2f} (0.60-0.90, 3 seeds)" in markdown
    assert "clearance and chamfer are unknown" in markdown and "wrote" in capsys.readouterr().out


def test_the_papers_mean_stands_only_beside_its_own_protocol(tmp_path):
    """The physical (in_hand) error on the floating gripper we train on, and a variant the paper has: not the
    observation reading, not an arm (transfer is not Table 1), not the hybrid, not a floor."""
    floating = "floating_panda_gripper"
    docs = {
        "mt": _doc("motion_tracking", (0.5, 0.6, 0.7), robot=floating),
        "mt_observation": _doc("motion_tracking", (0.3, 0.3, 0.3), noise_mode="observation", robot=floating),
        "push": _doc("blind_push", (0.1, 0.2, 0.0), robot=floating),
        "eg": _doc("ppo:ckpt/equiv_guided_seed2.pt", (0.9, 0.8, 1.0), robot=floating),
        "eg_xarm7": _doc("ppo:ckpt/equiv_guided_seed2.pt", (0.9, 0.8, 1.0), robot="xarm7"),
        "hyb": _doc("hybrid:ckpt/equiv_guided_seed2.pt", (1.0, 1.0, 0.95), robot=floating),
    }
    out = tmp_path / "table"
    table1.main([*_write(tmp_path, docs), "--out", str(out)])
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [(r["variant"], r["robot"], r["paper_mean"]) for r in rows] == [
        ("motion_tracking", floating, 0.64),
        ("motion_tracking", floating, None),
        ("blind_push", floating, None),
        ("equiv_guided", floating, 0.89),
        ("equiv_guided", "xarm7", None),
        ("hybrid:equiv_guided", floating, None),
    ]


def test_schema_1_results_are_read_as_the_hard_in_hand_protocol(tmp_path):
    old = _doc("ppo:ckpt/equiv.pt", (0.5, 0.5, 0.5))
    old.update(schema_version=1, protocol="one peg per task, seeds 0..episodes-1, full horizon")
    for task in old["tasks"].values():
        del task["outcomes"]
    out = tmp_path / "old"
    table1.main([*_write(tmp_path, {"old": old}), "--out", str(out)])
    (row,) = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert (row["preset"], row["noise_mode"], row["ci95_paired_bootstrap"], row["paper_mean"]) == (
        "hard",
        "in_hand",
        None,
        None,
    )


def test_seeds_evaluated_differently_or_without_seeds_are_refused(tmp_path):
    a = _doc("ppo:ckpt/equiv_seed1.pt", (0.5, 0.5, 0.5))
    b = _doc("ppo:ckpt/equiv_seed2.pt", (0.5, 0.5, 0.5))
    b["protocol"]["seed_start"] = 100
    with pytest.raises(SystemExit, match="differs in seed_start"):
        table1.main([*_write(tmp_path, {"a": a, "b": b}), "--out", str(tmp_path / "t")])
    c, d = _doc("ppo:x/equiv.pt", (0.5, 0.5, 0.5)), _doc("ppo:y/equiv.pt", (0.4, 0.5, 0.5))
    with pytest.raises(SystemExit, match="without distinct training seeds"):
        table1.main([*_write(tmp_path, {"c": c, "d": d}), "--out", str(tmp_path / "t")])
