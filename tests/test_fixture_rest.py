"""Every shipped fixture holds its part as the plan says: the pocket is open (FCL) and the part stays put in it
under the assembly env's contact settings (PhysX, 2 s); a plan without its fixture pieces says which file is missing."""

from __future__ import annotations

import dataclasses
import shutil

import pytest

from mani_assembly.geometry import load_pieces, save_pieces
from mani_assembly.plans import load_plan
from mani_assembly.plans.steps import fixture_collision_path
from mani_assembly.sim.fixtures import fixture_pocket_clear, fixture_rest_drift, load_fixture_pieces

ASSEMBLIES = ("beams", "stool", "plumber_block", "gamepad", "toy_car", "drone")
MAX_DRIFT_M = 0.001
FIXTURES = [(a, f.part) for a in ASSEMBLIES for f in load_plan(a).fixtures]


@pytest.mark.parametrize("assembly, part", FIXTURES, ids=[f"{a}-{p}" for a, p in FIXTURES])
def test_part_rests_in_open_pocket(assembly, part):
    plan = load_plan(assembly)
    check = fixture_pocket_clear(plan, part)
    assert check.clear, (
        f"{assembly}/{part}: rest distance {check.rest_distance_m * 1e3:.4f} mm, lift blocked at "
        f"{check.lift_m * 1e3:.2f} of {check.lift_length_m * 1e3:.2f} mm"
    )
    drift = fixture_rest_drift(plan, part, seconds=2.0)
    assert drift <= MAX_DRIFT_M, f"{assembly}/{part}: drifts {drift * 1e3:.3f} mm in 2 s (limit 1 mm)"


def test_checks_catch_a_misplaced_part():
    """The checks can fail: the part sunk 1 mm into its pocket's floor penetrates; raised 20 mm, it falls."""
    plan = load_plan("beams")
    fixture = plan.fixture("pin")

    def moved(dz: float):
        pose = fixture.part_pose.copy()
        pose[2] += dz
        others = tuple(dataclasses.replace(f, part_pose=pose) if f.part == "pin" else f for f in plan.fixtures)
        return dataclasses.replace(plan, fixtures=others)

    sunk = fixture_pocket_clear(moved(-0.001), "pin")
    assert not sunk.clear and sunk.rest_distance_m < -0.0005, sunk
    assert fixture_rest_drift(moved(0.02), "pin", seconds=0.2) > 0.01


def test_missing_fixture_pieces_name_the_file(tmp_path):
    src = load_plan("beams").path.parent
    shutil.copy(src / "plan.json", tmp_path / "plan.json")
    shutil.copytree(src / "fixtures", tmp_path / "fixtures", ignore=shutil.ignore_patterns("collision.json"))
    plan = load_plan(tmp_path)
    missing = (tmp_path / "fixtures" / "collision.json").resolve()
    for call in (fixture_collision_path, load_fixture_pieces):
        with pytest.raises(FileNotFoundError) as err:
            call(plan)
        assert str(missing) in str(err.value) and str(plan.path) in str(err.value)

    groups, meta = load_pieces(src / "fixtures" / "collision.json")
    save_pieces(missing, {k: v for k, v in groups.items() if k != "pin"}, meta)
    with pytest.raises(ValueError, match=r"no collision pieces for the fixture\(s\) of \['pin'\]"):
        load_fixture_pieces(plan)
