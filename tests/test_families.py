"""The six assembly families: the defaults are the shipped assemblies, seeded draws vary what the family says they
vary, pass the CAD gate, and bad parameters are clear errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mani_assembly.cad.assemblies import (
    ASSEMBLY_NAMES,
    family_params,
    get_assembly,
    sample_params,
    verify_assembly,
)
from mani_assembly.cad.assemblies._common import CLEARANCE_MM


@pytest.mark.parametrize("name", ASSEMBLY_NAMES)
def test_default_parameters_are_the_shipped_assembly(name):
    shipped, default = get_assembly(name), get_assembly(name, family_params(name))
    assert [p.name for p in shipped.parts] == [p.name for p in default.parts]
    assert shipped.joints == default.joints and shipped.description == default.description
    for a, b in zip(shipped.parts, default.parts, strict=True):
        for pa, pb in zip(a.prisms, b.prisms, strict=True):
            assert (pa.axis, pa.lo, pa.hi) == (pb.axis, pb.lo, pb.hi)
            assert pa.region.area() == pytest.approx(pb.region.area(), rel=1e-12)


@pytest.mark.parametrize("name", ASSEMBLY_NAMES)
def test_seeded_draws_vary_and_pass_the_cad_gate(name):
    draws = [sample_params(name, np.random.default_rng([3, k])) for k in range(6)]
    assert draws[0] == sample_params(name, np.random.default_rng([3, 0]))  # seeded
    assert len({dataclasses.astuple(d) for d in draws}) == len(draws)
    assert all(CLEARANCE_MM <= d.clearance <= 1.6 * CLEARANCE_MM for d in draws)
    for k in (0,):  # the gate is ~3 s a variant: one of each family here, every release variant at build time
        spec = get_assembly(name, draws[k], f"{name}_t{k}")
        meshes, _, report = verify_assembly(spec)
        assert spec.name == f"{name}_t{k}" and set(meshes) == {p.name for p in spec.parts}
        assert min(j["gap_m"] for j in report["joints"]) >= 0.8 * CLEARANCE_MM * 1e-3


def test_counts_change_the_parts():
    counts = {
        ("beams", "posts", 3): 6,
        ("stool", "legs", 4): 6,
        ("plumber_block", "bolts", 4): 7,
        ("gamepad", "sticks", 1): 5,
        ("drone", "arms", ("east", "west")): 5,
    }
    for (name, key, value), parts in counts.items():
        spec = get_assembly(name, family_params(name, {key: value}))
        assert len(spec.parts) == parts, (name, key, value)
    car = get_assembly("toy_car", family_params("toy_car", {"cabin_pegs": 3}))
    assert next(j for j in car.joints if j.part == "cabin").section == (1, 2, 3)
    pin_in = get_assembly("beams", family_params("beams", {"pin_from": "+y"})).joints[-1]
    assert (pin_in.part, pin_in.insert_along) == ("pin", "-y")


def test_bad_parameters_are_clear_errors():
    with pytest.raises(ValueError, match=r"unknown parameters \['wheels'\]"):
        family_params("toy_car", {"wheels": 6})
    with pytest.raises(ValueError, match="the family has 2 or 3"):
        get_assembly("beams", family_params("beams", {"posts": 5}))
    with pytest.raises(ValueError, match="two to four arms"):
        get_assembly("drone", family_params("drone", {"arms": ["east"]}))
    with pytest.raises(ValueError, match="not one of"):
        family_params("chair")
