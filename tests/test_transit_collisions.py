"""Assembly-v1's transits report their collisions: a plan edited to drive the inserting arm into the holding arm, or to
end a transfer inside the held sub-assembly, fails with ``collision_in_transit`` naming both bodies and the force; the
contact rules themselves, on labelled bodies."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import mani_assembly.envs  # noqa: F401
from mani_assembly.envs.assembly.contact_rules import (
    COLLISION_FORCE_N,
    Body,
    PairContact,
    TransitState,
    worst_unexpected,
)
from mani_assembly.paths import assets_dir, tasks_dir
from planners.workcell import load_workcell

ZERO_NOISE = dict(pose_noise_pos=0.0, pose_noise_rot_deg=0.0)


def _edited_beams(tmp_path: Path, edit) -> Path:
    """A copy of the shipped beams plan whose step-0 inserter transfer is ``edit(waypoints, arms, plan_doc)``."""
    shipped = tasks_dir() / "beams"
    folder = tmp_path / "tasks" / "beams_edited"  # beside a workcell and assets where the plan's relative paths look
    shutil.copytree(shipped, folder)
    shutil.copy(tasks_dir() / "workcell.json", folder.parent / "workcell.json")
    (tmp_path / "assets").symlink_to(assets_dir())
    doc = json.loads((shipped / "plan.json").read_text())
    segment = next(s for s in doc["steps"][0]["segments"] if s["arm"] == "inserter" and s["kind"] == "transfer")
    segment["q"] = [
        list(map(float, q)) for q in edit(np.asarray(segment["q"]), load_workcell(folder.parent / "workcell.json"), doc)
    ]
    (folder / "plan.json").write_text(json.dumps(doc, indent=1))
    return folder


def _ik(arm, target: np.ndarray, seeds: list[np.ndarray]) -> np.ndarray:
    q = arm.ik(target, seeds)
    assert q is not None, "the edited waypoint has no IK solution"
    return q


def _into_the_holding_arm(q: np.ndarray, workcell, doc) -> np.ndarray:
    """After the transfer's high waypoint, one more with the inserter's tool at the holding arm's link 6 (its wrist,
    5 cm above the held beam's grasp), then on to the transfer's end."""
    holder = workcell.arms["holder"].set_config(np.asarray(doc["setup"][-1]["q"][-1]))
    names = [o.name for o in holder.geom.geometryObjects]
    target = workcell.arms["inserter"].fk(q[1])
    target[:3, 3] = holder.geom_data.oMg[names.index("panda_link6_0")].translation
    return np.stack([*q[:-1], _ik(workcell.arms["inserter"], target, [q[1], q[-1]]), q[-1]])


def _into_the_held_beam(q: np.ndarray, workcell, doc) -> np.ndarray:
    """The transfer's last waypoint 30 mm further along the insertion and 25 mm along the base beam: the carried post
    ends inside the beam beside its hole."""
    target = workcell.arms["inserter"].fk(q[-1])
    target[:3, 3] += 0.030 * np.asarray(doc["steps"][0]["insertion_direction"]) + [-0.025, 0.0, 0.0]
    return np.concatenate([q[:-1], [_ik(workcell.arms["inserter"], target, [q[-1]])]])


def _run_to_failure(folder: Path, transit_contacts: str = "fail") -> dict:
    """The edited plan's first transfer, on to the insertion or a failure."""
    env = gym.make("Assembly-v1", plan=str(folder), transit_contacts=transit_contacts, **ZERO_NOISE)
    base = env.unwrapped
    env.reset(seed=0)
    for _ in range(2000):
        env.step(torch.zeros((1, 6)))
        if base.failure is not None or base.inserting:
            break
    report = base.report()
    env.close()
    return report


@pytest.mark.parametrize(
    ("edit", "names"),
    [
        (_into_the_holding_arm, r"inserter .* against holder |holder .* against inserter "),
        (_into_the_held_beam, "base_beam"),
    ],
    ids=["arm-into-arm", "transfer-into-held-beam"],
)
def test_a_transit_into_something_fails_naming_both_bodies_and_the_force(tmp_path, edit, names):
    report = _run_to_failure(_edited_beams(tmp_path, edit))
    failure = report["failure"]
    assert failure is not None, "the edited plan ran into the insertion without a failure"
    assert failure["reason"] == "collision_in_transit" and failure["step"] == 0, failure
    assert re.search(names, failure["detail"]), failure["detail"]
    force = float(re.search(r", (\d+) N ", failure["detail"]).group(1))
    assert force > COLLISION_FORCE_N, failure["detail"]
    assert report["steps"][0]["reason"] == "collision_in_transit"


def test_recorded_transit_contacts_name_the_bodies_and_the_run_goes_on(tmp_path):
    report = _run_to_failure(_edited_beams(tmp_path, _into_the_holding_arm), transit_contacts="record")
    assert report["failure"] is None or report["failure"]["reason"] != "collision_in_transit", report["failure"]
    arms = [c for c in report["transit_collisions"] if {b.split()[0] for b in c["bodies"]} == {"inserter", "holder"}]
    assert arms and all(c["step"] == 0 and c["segment"] == "inserter transfer" for c in arms), report
    assert max(c["force_n"] for c in arms) > COLLISION_FORCE_N
    with pytest.raises(ValueError, match="transit_contacts 'warn' is not one of: record, fail"):
        gym.make("Assembly-v1", assembly="beams", transit_contacts="warn")


def test_the_rules_expect_what_a_plan_does_and_nothing_else():
    inserter_finger, holder_link = Body("arm", "panda_leftfinger", 0, True), Body("arm", "panda_link5", 1)
    post, beam, pin = Body("part", "post"), Body("part", "beam"), Body("part", "pin")
    state = TransitState(frozenset({"beam"}), (frozenset({"post"}), frozenset({"beam"})), frozenset({"pin"}))

    def worst(*pairs):
        return worst_unexpected([PairContact(a, b, f) for a, b, f in pairs], state)

    assert worst((inserter_finger, post, 50.0), (Body("part", "pin"), Body("fixture", "pin"), 50.0)) is None
    assert worst((Body("arm", "panda_link3", 0), Body("arm", "panda_link4", 0), 80.0)) is None  # its own links
    assert worst((inserter_finger, holder_link, COLLISION_FORCE_N - 1)) is None  # a brush under the limit
    hit = worst((post, beam, 30.0), (inserter_finger, holder_link, 40.0), (inserter_finger, pin, 20.0))
    assert (hit.a, hit.b, hit.force_n) == (inserter_finger, holder_link, 40.0)  # the strongest of three collisions
    assert worst((post, Body("fixture", "post"), 20.0)).force_n == 20.0  # carried back into its own fixture
    assert worst((Body("arm", "panda_link2", 1), beam, 20.0)) is not None  # a non-hand link on the held part
    assert worst((pin, Body("table", "table"), 20.0)) is None and worst((post, Body("table", "table"), 20.0))
    assert worst((Body("fixture", "a"), Body("table", "table"), 500.0)) is None
