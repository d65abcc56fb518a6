"""The plan folder: one planned assembly (:class:`PlannedAssembly`) written as ``plan.json`` (through
:mod:`mani_assembly.plans`, which refuses a malformed plan), the printable fixtures and their pieces, and the part
pieces made here."""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mani_assembly.geometry import save_pieces
from mani_assembly.geometry.collide import translation
from mani_assembly.plans import fixture_entry, part_entry, plan_document, relpath, step_entry, write_plan
from planners.fixtures import Fixture
from planners.parts import DENSITY_KG_M3, PartGeom
from planners.problem import Step
from planners.stability import use_pcm
from planners.workcell import Workcell


@dataclass
class PlannedAssembly:
    """Everything a plan folder is written from."""

    out: Path  # the plan folder
    name: str
    folder: Path  # the part meshes
    parts: list[PartGeom]
    assembly_frame: np.ndarray  # 4x4: the assembled CAD frame in the world, in the orientation that planned
    steps: list[Step]
    root: str  # the first part, picked and held by the holding arm
    root_grasp: np.ndarray  # its grasp, TCP in the part's CAD frame
    fixtures: dict[str, Fixture]
    fixture_poses: dict[str, np.ndarray]  # fixture frame -> world
    setup: list[dict]  # the holding arm's segments before the first step
    per_step: list[list[dict]]  # each step's segments
    summary: dict
    seed: int
    workcell: Workcell
    mesh_scale: float = 1.0  # metres per mesh unit
    optional: dict = field(default_factory=dict)  # clearance_m, poses_file, units_in


def _pieces_meta(parts: list[PartGeom], optional: dict | None) -> dict:
    """``meta`` of the collision.json written beside a plan: where the pieces came from, the clearance they keep and
    whether the physics should run with PCM (on only when every part is CoACD's, as in the planner's stability check:
    with exact many-piece bodies in the scene PCM ejects pins from their holes). ``source`` starts with "exact"
    whenever PCM is off, which is what AssemblyStep-v1 reads today."""
    pcm = use_pcm([p.pieces_source for p in parts])
    coacd = sorted(p.name for p in parts if "coacd" in p.pieces_source)
    exact = sorted(p.name for p in parts if "coacd" not in p.pieces_source)
    clearance = (optional or {}).get("clearance_m")
    how = f" (clearance {clearance * 1e3:g} mm)" if clearance else ""
    if pcm:
        source = f"coacd{how}"
    elif coacd:
        source = f"exact pieces for {', '.join(exact)}; CoACD for {', '.join(coacd)}{how}"
    else:
        source = f"exact ({', '.join(sorted({p.pieces_source for p in parts}))})"
    return {"source": source, "clearance_m": clearance, "pcm": pcm}


def write_plan_folder(result: PlannedAssembly) -> None:
    """Write ``result`` as a plan folder (``plan.json``, ``fixtures/``, and ``collision.json`` and ``parts/`` where
    the pieces or the meshes were made here) into a temporary folder beside ``result.out``, then rename it into
    place, so a failure leaves nothing half-written."""
    out = result.out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o755)
    try:
        (tmp / "fixtures").mkdir()
        collision_ref = _write_part_pieces(result, tmp, out)
        for f in result.fixtures.values():
            f.mesh.export(tmp / "fixtures" / f"{f.part}.stl")
        fixture_pieces = {f.part: f.pieces for f in result.fixtures.values()}
        save_pieces(tmp / "fixtures" / "collision.json", fixture_pieces, {"clearance_m": 0.001})
        meshes = _write_part_meshes(result, tmp, out)
        write_plan(tmp / "plan.json", _plan_document(result, out, collision_ref, meshes))
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _write_part_pieces(r: PlannedAssembly, tmp: Path, out: Path) -> str:
    """The parts' collision pieces: written beside the plan (``collision.json``) when any were made or moved here,
    else the supplied ``collision.json`` (beside the meshes, or one folder up) is referenced. Returns the reference."""
    own = [p for p in r.parts if "coacd" in p.pieces_source or "clearance" in p.pieces_source or p.posed]
    if own:
        save_pieces(tmp / "collision.json", {p.name: p.pieces for p in r.parts}, _pieces_meta(r.parts, r.optional))
        return "collision.json"
    beside = r.folder / "collision.json"
    return relpath(beside if beside.is_file() else r.folder.parent / "collision.json", out)


def _write_part_meshes(r: PlannedAssembly, tmp: Path, out: Path) -> dict[str, tuple[str, float]]:
    """Each part's visual mesh reference and scale: part-local meshes placed by a poses file are written out
    assembled, in metres (``parts/``); the others are referenced where they are."""
    refs = {}
    for p in r.parts:
        if p.posed:
            (tmp / "parts").mkdir(exist_ok=True)
            p.mesh.export(tmp / "parts" / f"{p.name}.stl")
            refs[p.name] = (f"parts/{p.name}.stl", 1.0)
        else:
            refs[p.name] = (relpath(p.mesh_file, out), r.mesh_scale)
    return refs


def _plan_document(r: PlannedAssembly, out: Path, collision_ref: str, meshes: dict[str, tuple[str, float]]) -> dict:
    """The plan file's document (``docs/plan_schema.md``), paths relative to ``out``."""
    T = r.assembly_frame
    steps = []
    for k, (s, segments) in enumerate(zip(r.steps, r.per_step, strict=True)):
        path = [translation(s.direction * (-s.length * (1 - t))) @ T for t in np.linspace(0, 1, len(s.q_insert))]
        grasp_moving, grasp_held = np.linalg.inv(T) @ s.grasp_m_pose, np.linalg.inv(T) @ s.grasp_h_pose
        steps.append(
            step_entry(
                k,
                s.part,
                s.held,
                s.into,
                s.direction,
                s.length,
                path,
                grasp_moving,
                s.grasp_m.width,
                grasp_held,
                s.grasp_h.width,
                s.q_hold,
                s.stability,
                segments,
            )
        )
    parts = [
        part_entry(p.name, *meshes[p.name], p.pieces_source, T, float(p.mesh.volume), DENSITY_KG_M3) for p in r.parts
    ]
    poses = r.fixture_poses
    fixtures = [
        fixture_entry(
            f.part, poses[f.part], poses[f.part] @ f.part_in_fixture, f.depth, f.size, f.drop_settle_m, f.lift_clear
        )
        for f in r.fixtures.values()
    ]
    return plan_document(
        assembly=r.name,
        seed=r.seed,
        workcell=relpath(r.workcell.source, out),
        parts_folder=relpath(r.folder, out),
        collision=collision_ref,
        orientation=r.summary["orientation"],
        assembly_frame=T,
        parts=parts,
        first_part=r.root,
        first_grasp=r.root_grasp,
        fixtures=fixtures,
        setup=r.setup,
        steps=steps,
        summary=r.summary,
        **(r.optional or {}),
    )


def _move_into_place(tmp: Path, out: Path) -> None:
    """Rename the finished folder ``tmp`` to ``out``; over an existing plan folder, replace what a plan writes
    (``plan.json``, ``collision.json``, ``fixtures/``, and ``parts/`` when written) and keep anything else."""
    if not out.exists():
        tmp.rename(out)
        return
    shutil.rmtree(out / "fixtures", ignore_errors=True)
    if (tmp / "parts").is_dir():
        shutil.rmtree(out / "parts", ignore_errors=True)
    for f in ("plan.json", "collision.json"):
        (out / f).unlink(missing_ok=True)
    out.mkdir(exist_ok=True)
    for item in tmp.iterdir():
        item.rename(out / item.name)
    tmp.rmdir()
