"""Engagement measured on the exact solids: how far a part travels inside the other parts' holes on its way in.

Touching-face CAD (manifold3d booleans, mm -> m): blind holes, through holes, a pin through two parts, a slot, and
parts that only rest on a face, which engage nothing. A designed gap in a through hole must not change the answer:
measured on the physics pieces (each shrunk by 0.25 mm; engaged while they are less than 1 mm apart,
:func:`mani_assembly.geometry.joints.engaged_length`), a 1 mm gap per side reads 0.00 mm.
"""

from __future__ import annotations

import numpy as np
import pytest
from manifold3d import CrossSection, Manifold

from mani_assembly.geometry.engagement import engaged_length_exact

DOWN = np.array([0.0, 0.0, -1.0])


def _mesh(solid: Manifold) -> tuple[np.ndarray, np.ndarray]:
    m = solid.scale([1e-3] * 3).to_mesh64()
    return np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64)


def _box(x0, y0, z0, x1, y1, z1) -> Manifold:
    return Manifold.cube([x1 - x0, y1 - y0, z1 - z0]).translate([x0, y0, z0])


def _pin(r: float, z0: float, z1: float) -> Manifold:
    return Manifold.extrude(CrossSection.circle(r, 32), z1 - z0).translate([0.0, 0.0, z0])


def _engaged_mm(moving: Manifold, fixed: list[Manifold], length_mm: float, direction=DOWN) -> float:
    return 1e3 * engaged_length_exact(_mesh(moving), [_mesh(f) for f in fixed], direction, length_mm * 1e-3)


@pytest.mark.parametrize("hole_r", [4.0, 4.5, 5.0])  # touching, a 0.5 mm and a 1 mm gap per side
def test_a_pin_through_a_through_hole_engages_until_it_leaves_the_hole(hole_r):
    plate = _box(-20, -20, 0, 20, 20, 10) - _pin(hole_r, -5, 15)
    pin = _pin(4.0, -10, 20)  # goes down through the plate, 10 mm out below it
    assert _engaged_mm(pin, [plate], 40) == pytest.approx(20.0, abs=0.5)


def test_a_pin_in_a_blind_hole_engages_the_hole_depth():
    base = _box(-20, -20, 0, 20, 20, 20) - _pin(4.0, 8, 25)  # 12 mm deep
    assert _engaged_mm(_pin(4.0, 8, 40), [base], 40) == pytest.approx(12.0, abs=0.5)


def test_a_pin_through_two_parts_engages_through_both():
    lower = _box(-20, -20, 0, 20, 20, 10) - _pin(4.0, -5, 15)
    upper = _box(-20, -20, 15, 20, 20, 25) - _pin(4.0, 10, 30)
    pin = _pin(4.0, 2, 35)  # its foot in the lower part, 10 mm above the upper
    assert _engaged_mm(pin, [lower, upper], 40) == pytest.approx(23.0, abs=0.5)


def test_a_part_sliding_down_a_slot_engages_the_slot_depth():
    channel = _box(-30, -20, 0, 30, 20, 30) - _box(-40, -10, 20, 40, 10, 40)  # open at both ends along x
    slider = _box(-10, -10, 20, 10, 10, 35)
    assert _engaged_mm(slider, [channel], 30) == pytest.approx(10.0, abs=0.5)


def test_parts_resting_on_a_face_or_beside_a_wall_are_placements():
    table = _box(-30, -30, 0, 30, 30, 10)
    assert _engaged_mm(_box(-10, -10, 10, 10, 10, 20), [table], 30) == 0.0
    wall = table + _box(10, -30, 10, 30, 30, 40)  # a wall touching the block's +x side
    assert _engaged_mm(_box(-10, -10, 10, 10, 10, 20), [wall], 30) == 0.0
    assert _engaged_mm(_box(-10, -10, 10, 10, 10, 20), [], 30) == 0.0


def test_a_sideways_insertion_is_measured_along_its_own_direction():
    block = _box(10, -20, -20, 40, 20, 20) - _pin(4.0, -50, 50).rotate([0, 90, 0])  # a through bore along x
    pin = _pin(4.0, 0, 30).rotate([0, 90, 0])  # x in [0, 30], going in along +x: 20 mm of it in the bore
    assert _engaged_mm(pin, [block], 40, direction=np.array([1.0, 0.0, 0.0])) == pytest.approx(20.0, abs=0.5)


def test_a_gamepad_button_goes_down_into_its_collar():
    """The gamepad's buttons are insertions: each flange goes 3 mm down into the collar that locates it (they only
    rested on the plate before, and stood wherever the error left them)."""
    from mani_assembly.cad.assemblies import get_assembly
    from mani_assembly.cad.assemblies._common import part_manifold

    spec = get_assembly("gamepad")
    solids = {p.name: part_manifold(p) for p in spec.parts}
    engaged = _engaged_mm(solids["button_b"], [solids["bottom_shell"]], 25.0)
    assert engaged == pytest.approx(3.0, abs=0.3)


def test_every_step_of_the_six_shipped_plans_is_an_insertion():
    import json

    from mani_assembly.cad.assemblies import ASSEMBLY_NAMES
    from mani_assembly.paths import tasks_dir

    for name in ASSEMBLY_NAMES:
        steps = json.loads((tasks_dir() / name / "plan.json").read_text())["summary"]["steps"]
        assert [s["kind"] for s in steps] == ["insertion"] * len(steps), name
        assert min(s["engaged_mm"] for s in steps) >= 2.0, name


@pytest.mark.slow
def test_a_step_scene_takes_the_solids_engagement_where_the_pieces_see_too_little(tmp_path):
    """The gamepad drawn with 1 mm joints: its physics pieces stand more than 1 mm apart in the sticks' and buttons'
    holes (1.13 mm read there, against 7.70 and 2.81 on the solids), so the scene takes the planner's exact lengths,
    and a step's success depth is again short of its seat, not past it."""
    import subprocess
    import sys

    from mani_assembly.cad.assemblies import family_params, get_assembly, write_assembly_assets
    from mani_assembly.plans import load_plan
    from mani_assembly.plans.steps import planned_engagement, step_scene

    spec = get_assembly("gamepad", family_params("gamepad", {"clearance": 1.0}), "gamepad_wide")
    write_assembly_assets(spec, tmp_path / "cad", 0.001, lead_in=False, preview=False)
    cmd = [sys.executable, "-m", "mani_assembly.cli", "plan", str(tmp_path / "cad" / "parts"), "--name", "gamepad_wide"]
    run = subprocess.run([*cmd, "--out", str(tmp_path / "plan"), "--quiet", "--no-task-check"], capture_output=True)
    assert run.returncode == 0, run.stderr.decode()[-2000:]
    plan = load_plan(tmp_path / "plan")
    scenes = {s.moving: step_scene(str(plan.path), k).engaged_m for k, s in enumerate(plan.steps)}
    exact = {s.moving: planned_engagement(plan, k) for k, s in enumerate(plan.steps)}
    for part in ("stick_left", "stick_right", "button_a", "button_b"):
        assert scenes[part] == exact[part] and exact[part] >= 2.5e-3, part
    assert abs(scenes["top_shell"] - exact["top_shell"]) < 1e-3  # seen by the pieces: their own measure is kept
    assert scenes["top_shell"] != exact["top_shell"]
