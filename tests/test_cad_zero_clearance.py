"""Bring-your-own CAD as CAD exports give it: the shipped assemblies exported with zero clearance, in part-local
frames with a poses file, in mm; planned with exact-mesh path checks and physics pieces that keep a clearance."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mani_assembly.plans import load_plan
from planners.check import check_plan
from planners.examples import export_zero_clearance
from planners.parts import load_parts
from planners.pipeline import plan_assembly


# plumber_block and toy_car: about 15 and 30 CPU s to plan this way (beams: about 80, its as-modelled orientation
# fails after 230 evaluations at zero clearance), to keep this CI test near a minute
@pytest.mark.parametrize("name", ["plumber_block", "toy_car"])
def test_zero_clearance_part_local_mm_export_plans_and_checks(tmp_path, name):
    folder = export_zero_clearance(name, tmp_path / "cad", seed=1, with_pieces=True)
    poses = json.loads((folder / "poses.json").read_text())["parts"]
    assert not np.allclose(np.asarray(next(iter(poses.values())))[:3, :3], np.eye(3))  # really part-local
    parts = load_parts(folder, "mm", clearance=0.0005)  # poses.json found beside the meshes
    assert all(p.posed and "clearance 0.5 mm" in p.pieces_source for p in parts)
    summary = plan_assembly(folder, tmp_path / "plan", units="mm", clearance=0.0005, progress=False, reference=False)
    plan = load_plan(tmp_path / "plan")
    assert plan.clearance_m == 0.0005 and plan.raw["poses_file"] == "../cad/poses.json"
    assert all(p.mesh.parent == tmp_path / "plan" / "parts" and p.mesh_scale == 1.0 for p in plan.parts)
    assert len(summary["sequence"]) == len(parts)
    check_plan(tmp_path / "plan", stability=False, fixtures=False)


@pytest.mark.slow
def test_touching_plumber_block_whole_rollout_completes(tmp_path):
    """The plumber block exported with touching faces and no pieces (exact pieces made by plane splits), planned in a
    fresh process as a user plans it (OMPL is seeded once per process), completes its whole zero-error rollout. It
    stalled at step 3 on every seed (issue 26): bolt_right, 0.09 mm off the base hole's axis, passed a sliver of the
    cap's hole rim 0.315 mm apart (the cap seated 0.2 mm off that axis), inside the 0.4 mm contact distance of the
    step tasks' 0.2 mm contact offset; PhysX gave its tip a face contact along the axis, and the tracker's contact mode
    walked it 6 mm aside (``sim/fixtures.py:STACKED_CONTACT_OFFSET_PER_CLEARANCE``). About 20 s."""
    import subprocess
    import sys

    from mani_assembly.evaluation.rollout import run_rollouts

    folder = export_zero_clearance("plumber_block", tmp_path / "cad", seed=1)
    cmd = [sys.executable, "-m", "mani_assembly.cli", "plan", str(folder), "--units", "mm", "--name", "plumber_block"]
    run = subprocess.run(
        [*cmd, "--out", str(tmp_path / "plan"), "--quiet", "--no-task-check"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert [s.moving for s in load_plan(tmp_path / "plan").steps] == ["shaft", "cap", "bolt_left", "bolt_right"]
    doc = run_rollouts(plan=str(tmp_path / "plan"), noise=0.0, episodes=1, progress=False)
    episode = doc["episodes"][0]
    assert episode["whole_success"], episode["failure"]
