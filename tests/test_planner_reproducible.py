"""A plan depends on its inputs and seed only: planned twice in fresh processes, once with a busy process competing for
the CPU, the files are the same byte for byte (up to the timings the summary records); the CPU-time limits are safety
nets that raise, never budgets that end a search with another answer."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mani_assembly.paths import assets_dir
from planners.examples import peg_and_block, write_case
from planners.motion import CpuDeadline, SafetyLimitError, rrt_connect, seed_ompl
from planners.parts import load_parts
from planners.problem import AssemblyProblem
from planners.reproduce import comparable, plan_differences
from planners.sequence import search_sequence
from planners.workcell import load_workcell

ASSEMBLY = "plumber_block"  # the smallest shipped assembly with RRT-connect paths (two 3-waypoint transfers)

RRT_AROUND_A_SLAB = """
import json, sys, time
import numpy as np
from planners.motion import rrt_connect, seed_ompl
from planners.workcell import load_workcell

if sys.argv[1] == "slow":  # every reading of the wall clock is 100 s after the last: a machine far slower than this
    now = [time.time()]

    def clock():
        now[0] += 100.0
        return now[0]

    time.time = clock
seed_ompl(0)
arm = load_workcell().arms["inserter"]
path = rrt_connect(
    arm, arm.lower + 0.1, arm.upper - 0.1, lambda q: bool(abs(q[0]) > 0.05 or q[1] > 1.0), np.random.default_rng(0)
)
print(json.dumps(None if path is None else [[float(x) for x in q] for q in path]))
"""


def _plan(out) -> None:
    """The plan alone: the task check (every step as a task, a whole rollout) is tests/test_task_check.py's and
    tests/test_real_cad.py's, and would double this test's time."""
    cmd = [sys.executable, "-m", "mani_assembly.cli", "plan", str(assets_dir() / ASSEMBLY / "parts")]
    cmd += ["--out", str(out), "--quiet", "--no-task-check"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)


def test_the_same_plan_on_a_quiet_and_on_a_loaded_machine(tmp_path):
    _plan(tmp_path / "quiet" / "plan")
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        _plan(tmp_path / "loaded" / "plan")
    finally:
        busy.kill()
        busy.wait()
    a, b = tmp_path / "quiet" / "plan", tmp_path / "loaded" / "plan"
    assert plan_differences(a, b) == []
    for f in sorted((a / "fixtures").iterdir()):  # the fixture files byte for byte
        assert f.read_bytes() == (b / "fixtures" / f.name).read_bytes(), f.name
    doc = json.loads((a / "plan.json").read_text())
    assert any(len(seg["q"]) > 2 for s in doc["steps"] for seg in s["segments"] if seg["kind"] == "transfer")
    # the comparison sees a changed joint path and a changed fixture
    shutil.copytree(b, tmp_path / "edited")
    doc["steps"][0]["segments"][0]["q"][0][0] += 1e-9
    (tmp_path / "edited" / "plan.json").write_text(json.dumps(doc))
    (tmp_path / "edited" / "fixtures" / f.name).write_bytes(f.read_bytes() + b" ")
    diffs = plan_differences(a, tmp_path / "edited")
    assert any("steps[0].segments[0].q" in d for d in diffs) and any(f.name in d for d in diffs)


def test_the_search_stops_with_an_error_when_its_cpu_safety_net_runs_out(tmp_path):
    parts = load_parts(write_case(tmp_path / "peg", peg_and_block()), "m")
    pb = AssemblyProblem(parts, load_workcell(), np.eye(3), seed=0)
    with pytest.raises(SafetyLimitError, match=r"sequence search ran past its 0 CPU s .* after 0 of 50 evaluations"):
        search_sequence(pb, budget=50, deadline=CpuDeadline.after(0.0))


def test_rrt_connect_stops_with_an_error_when_its_cpu_safety_net_runs_out():
    seed_ompl(0)
    arm = load_workcell().arms["inserter"]
    start, goal = arm.lower + 0.1, arm.upper - 0.1

    def valid(q) -> bool:  # a slab across joint 0 at 0 rad blocks the straight line, open where joint 1 > 1 rad
        return bool(abs(q[0]) > 0.05 or q[1] > 1.0)

    path = rrt_connect(arm, start, goal, valid, np.random.default_rng(0))
    assert path is not None and len(path) > 2  # it goes round the slab, well within the safety net

    with pytest.raises(SafetyLimitError, match=r"RRT-connect for inserter ran past its safety limit of 0 CPU s"):
        rrt_connect(arm, start, goal, valid, np.random.default_rng(0), cpu_limit=0.0)


def test_rrt_connect_gives_the_same_path_whatever_the_wall_clock_says():
    """In a fresh process each (OMPL's RNG is seeded once per process): the same path when every reading of the wall
    clock jumps by 100 s, where a wall-clock deadline would have stopped the search at once."""
    paths = [
        json.loads(
            subprocess.run(
                [sys.executable, "-c", RRT_AROUND_A_SLAB, how], check=True, capture_output=True, text=True, timeout=120
            ).stdout
        )
        for how in ("normal", "slow")
    ]
    assert paths[0] is not None and len(paths[0]) > 2
    assert paths[1] == paths[0]


def test_a_file_reference_compares_as_the_sha256_of_its_bytes(tmp_path):
    blob = (b"0123456789abcdef" * 70_000)[:1_048_579]  # one 1 MiB block and 3 bytes: hashed block by block
    (tmp_path / "pieces.json").write_bytes(blob)
    (tmp_path / "plan.json").write_text(json.dumps({"collision": "pieces.json", "summary": {"seconds": {}}}))
    doc = comparable(tmp_path / "plan.json")
    assert doc == {"collision": "sha256:" + hashlib.sha256(blob).hexdigest(), "summary": {}}
