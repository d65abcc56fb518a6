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
    r = result
    out, name, folder, parts, steps, root = r.out.resolve(), r.name, r.folder, r.parts, r.steps, r.root
    fixtures, fixture_poses, summary, wc, mesh_scale, optional = (
        r.fixtures,
        r.fixture_poses,
        r.summary,
        r.workcell,
        r.mesh_scale,
        r.optional,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o755)
    try:
        (tmp / "fixtures").mkdir()
        own = [p for p in parts if "coacd" in p.pieces_source or "clearance" in p.pieces_source or p.posed]
        if own:  # pieces made (or moved) here: written beside the plan
            save_pieces(tmp / "collision.json", {p.name: p.pieces for p in parts}, _pieces_meta(parts, optional))
            collision_ref = "collision.json"
        else:
            collision_ref = (
                relpath(folder / ".." / "collision.json", out)
                if (folder / "collision.json").is_file() is False
                else relpath(folder / "collision.json", out)
            )
            if not (folder / "collision.json").is_file():
                collision_ref = relpath(folder.parent / "collision.json", out)
        for f in fixtures.values():
            f.mesh.export(tmp / "fixtures" / f"{f.part}.stl")
        mesh_refs, scales = {}, {}
        for p in parts:
            if p.posed:  # part-local meshes placed by a poses file: written out assembled, in metres
                (tmp / "parts").mkdir(exist_ok=True)
                p.mesh.export(tmp / "parts" / f"{p.name}.stl")
                mesh_refs[p.name], scales[p.name] = f"parts/{p.name}.stl", 1.0
            else:
                mesh_refs[p.name], scales[p.name] = relpath(p.mesh_file, out), mesh_scale
        save_pieces(
            tmp / "fixtures" / "collision.json", {f.part: f.pieces for f in fixtures.values()}, {"clearance_m": 0.001}
        )
        T = r.assembly_frame
        steps_doc = []
        for k, (s, segs) in enumerate(zip(steps, r.per_step, strict=True)):
            n = len(s.q_insert)
            path = [translation(s.direction * (-s.length * (1 - t))) @ T for t in np.linspace(0, 1, n)]
            steps_doc.append(
                step_entry(
                    k,
                    s.part,
                    s.held,
                    s.into,
                    s.direction,
                    s.length,
                    path,
                    np.linalg.inv(T) @ s.grasp_m_pose,
                    s.grasp_m.width,
                    np.linalg.inv(T) @ s.grasp_h_pose,
                    s.grasp_h.width,
                    s.q_hold,
                    s.stability,
                    segs,
                )
            )
        plan = plan_document(
            assembly=name,
            seed=r.seed,
            workcell=relpath(wc.source, out),
            parts_folder=relpath(folder, out),
            collision=collision_ref,
            orientation=summary["orientation"],
            assembly_frame=T,
            parts=[
                part_entry(
                    p.name,
                    mesh_refs[p.name],
                    scales[p.name],
                    p.pieces_source,
                    T,
                    float(p.mesh.volume),
                    DENSITY_KG_M3,
                )
                for p in parts
            ],
            first_part=root,
            first_grasp=r.root_grasp,
            fixtures=[
                fixture_entry(
                    f.part,
                    fixture_poses[f.part],
                    fixture_poses[f.part] @ f.part_in_fixture,
                    f.depth,
                    f.size,
                    f.drop_settle_m,
                    f.lift_clear,
                )
                for f in fixtures.values()
            ],
            setup=r.setup,
            steps=steps_doc,
            summary=summary,
            **(optional or {}),
        )
        write_plan(tmp / "plan.json", plan)
        if out.exists():
            shutil.rmtree(out / "fixtures", ignore_errors=True)
            if (tmp / "parts").is_dir():
                shutil.rmtree(out / "parts", ignore_errors=True)
            for f in ("plan.json", "collision.json"):
                (out / f).unlink(missing_ok=True)
            out.mkdir(exist_ok=True)
            for item in tmp.iterdir():
                item.rename(out / item.name)
            tmp.rmdir()
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
