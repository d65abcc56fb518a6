"""Reading a plan: find it (a shipped name, a folder or a ``plan.json``), validate every field and type it.

A malformed file raises :class:`~mani_assembly.plans.model.PlanFormatError` naming the file and the field, e.g.
``plan.json: steps[2].insertion_path: expected (N, 7) numbers, got shape (5, 6)``; :class:`FieldReader` is the field
access that makes every such message, for the workcell reader too.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.paths import tasks_dir
from mani_assembly.plans.model import (
    ARM_ROLES,
    PLAN_SCHEMA_VERSION,
    SEGMENT_KINDS,
    UNITS,
    Plan,
    PlanFixture,
    PlanFormatError,
    PlanObstacles,
    PlanPart,
    PlanSegment,
    PlanStep,
)


class FieldReader:
    """Field access that names the file and the field on every error."""

    def __init__(self, source: str | Path):
        self.source = str(source)

    def fail(self, where: str, what: str) -> PlanFormatError:
        return PlanFormatError(f"{self.source}: {where}: {what}")

    def get(self, doc: Any, key: str, where: str, default: Any = ...) -> Any:
        if not isinstance(doc, Mapping):
            raise self.fail(where, f"expected an object, got {type(doc).__name__}")
        if key not in doc:
            if default is not ...:
                return default
            raise self.fail(join_field(where, key), "missing")
        return doc[key]

    def str_(self, doc: Any, key: str, where: str, default: Any = ...) -> str:
        v = self.get(doc, key, where, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, str) or not v:
            raise self.fail(join_field(where, key), f"expected a non-empty string, got {v!r}")
        return v

    def num(self, doc: Any, key: str, where: str, default: Any = ..., positive: bool = False) -> float:
        v = self.get(doc, key, where, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise self.fail(join_field(where, key), f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.fail(join_field(where, key), f"expected a number > 0, got {v!r}")
        return float(v)

    def int_(self, doc: Any, key: str, where: str) -> int:
        v = self.get(doc, key, where)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(join_field(where, key), f"expected an integer, got {v!r}")
        return v

    def list_(self, doc: Any, key: str, where: str, default: Any = ...) -> list:
        v = self.get(doc, key, where, default)
        if not isinstance(v, list):
            raise self.fail(join_field(where, key), f"expected a list, got {type(v).__name__}")
        return v

    def array(self, value: Any, shape: tuple[int | None, ...], where: str) -> np.ndarray:
        """``value`` as a float array of ``shape`` (``None``: any length >= 1), finite."""
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(where, f"expected {want} numbers, got a ragged or non-numeric value") from None
        if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape, strict=True)):
            raise self.fail(where, f"expected {want} numbers, got shape {a.shape}")
        if any(s is None and n == 0 for s, n in zip(shape, a.shape, strict=True)):
            raise self.fail(where, f"expected {want} numbers, got an empty list")
        if not np.all(np.isfinite(a)):
            raise self.fail(where, "expected finite numbers, got NaN or infinity")
        return a

    def field_array(self, doc: Any, key: str, where: str, shape: tuple[int | None, ...]) -> np.ndarray:
        return self.array(self.get(doc, key, where), shape, join_field(where, key))

    def pose(self, doc: Any, key: str, where: str) -> np.ndarray:
        p = self.field_array(doc, key, where, (7,))
        if np.linalg.norm(p[3:]) < 1e-6:
            raise self.fail(join_field(where, key), "the quaternion [qw, qx, qy, qz] has zero length")
        return p

    def transform(self, doc: Any, key: str, where: str) -> np.ndarray:
        m = self.field_array(doc, key, where, (4, 4))
        rot = m[:3, :3]
        if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise self.fail(join_field(where, key), "expected a rigid 4x4 (orthonormal rotation, last row 0 0 0 1)")
        return m

    def name(self, doc: Any, key: str, where: str, names: Iterable[str]) -> str:
        v = self.str_(doc, key, where)
        names = list(names)
        if v not in names:
            raise self.fail(join_field(where, key), f"{v!r} is not one of the parts: {', '.join(names)}")
        return v


def join_field(where: str, key: str) -> str:
    return key if not where else f"{where}.{key}"


def _path(root: Path, ref: str) -> Path:
    return (root / ref).resolve()


def shipped_plans() -> list[str]:
    """The names of the shipped plans (``tasks/<name>/plan.json``), sorted."""
    root = tasks_dir()
    return sorted(d.name for d in root.iterdir() if (d / "plan.json").is_file()) if root.is_dir() else []


def resolve_plan_path(name_or_path: str | Path) -> Path:
    """A shipped assembly name, a plan folder or a plan.json path -> the plan.json path."""
    p = Path(name_or_path)
    candidates = [p, p / "plan.json", tasks_dir() / str(name_or_path) / "plan.json"]
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError(f"no plan at {name_or_path!r}; shipped plans: {', '.join(shipped_plans()) or 'none'}")


def _segment(r: FieldReader, s: Any, where: str, names: list[str]) -> PlanSegment:
    arm = r.str_(s, "arm", where)
    if arm not in ARM_ROLES:
        raise r.fail(join_field(where, "arm"), f"{arm!r} is not one of: {', '.join(ARM_ROLES)}")
    kind = r.str_(s, "kind", where)
    if kind not in SEGMENT_KINDS:
        raise r.fail(join_field(where, "kind"), f"{kind!r} is not one of: {', '.join(SEGMENT_KINDS)}")
    carrying = r.get(s, "carrying", where)
    if carrying is not None and carrying not in names:
        raise r.fail(
            join_field(where, "carrying"), f"{carrying!r} is neither null nor one of the parts: {', '.join(names)}"
        )
    obstacles = None
    o = r.get(s, "obstacles", where, None)
    if o is not None:
        ow = join_field(where, "obstacles")
        for key in ("assembled", "in_fixtures"):
            bad = [n for n in r.list_(o, key, ow) if n not in names]
            if bad:
                raise r.fail(join_field(ow, key), f"{bad} are not parts ({', '.join(names)})")
        obstacles = PlanObstacles(
            tuple(o["assembled"]),
            tuple(o["in_fixtures"]),
            r.field_array(o, "other_arm_q", ow, (7,)),
            r.num(o, "other_arm_finger_opening_m", ow),
        )
    return PlanSegment(
        arm, kind, r.field_array(s, "q", where, (None, 7)), r.num(s, "finger_opening_m", where), carrying, obstacles
    )


def _parts(r: FieldReader, doc: Mapping, root: Path) -> tuple[PlanPart, ...]:
    """``parts[]``: at least two, each typed, the names unique."""
    parts_doc = r.list_(doc, "parts", "")
    if len(parts_doc) < 2:
        raise r.fail("parts", f"expected at least 2 parts, got {len(parts_doc)}")
    parts = []
    for i, p in enumerate(parts_doc):
        w = f"parts[{i}]"
        parts.append(
            PlanPart(
                r.str_(p, "name", w),
                _path(root, r.str_(p, "mesh", w)),
                r.pose(p, "assembled_pose", w),
                r.num(p, "mass_kg", w, positive=True),
                r.num(p, "mesh_scale", w, 1.0, positive=True),
                r.str_(p, "collision_source", w, ""),
                r.num(p, "volume_m3", w, 0.0),
            )
        )
    names = [p.name for p in parts]
    if len(set(names)) != len(names):
        raise r.fail("parts", f"part names repeat: {names}")
    return tuple(parts)


def _step(r: FieldReader, s: Any, k: int, names: list[str], seen: list[str]) -> PlanStep:
    """``steps[k]``, typed and checked against the parts placed before it (``seen``)."""
    w = f"steps[{k}]"
    index = r.int_(s, "index", w)
    if index != k:
        raise r.fail(join_field(w, "index"), f"{index}, expected {k} (steps are listed in order)")
    moving = r.name(s, "moving", w, names)
    held = r.name(s, "held", w, names)
    assembled = r.list_(s, "assembled", w)
    if sorted(assembled) != sorted(seen):
        raise r.fail(join_field(w, "assembled"), f"{assembled}, expected the parts placed before it: {sorted(seen)}")
    if moving in seen:
        raise r.fail(join_field(w, "moving"), f"{moving!r} is already assembled")
    if held not in seen:
        raise r.fail(join_field(w, "held"), f"{held!r} is not in the subassembly {sorted(seen)}")
    direction = r.field_array(s, "insertion_direction", w, (3,))
    if abs(np.linalg.norm(direction) - 1.0) > 1e-6:
        length = np.linalg.norm(direction)
        raise r.fail(join_field(w, "insertion_direction"), f"expected a unit vector, got length {length}")
    path_ = r.field_array(s, "insertion_path", w, (None, 7))
    travel = float(np.linalg.norm(path_[0, :3] - path_[-1, :3]))
    gm, gh = r.get(s, "grasp_moving", w), r.get(s, "grasp_held", w)
    segments = tuple(_segment(r, g, f"{w}.segments[{j}]", names) for j, g in enumerate(r.list_(s, "segments", w)))
    inserts = [g for g in segments if g.kind == "insert"]
    if len(inserts) != 1:
        raise r.fail(join_field(w, "segments"), f"expected exactly one 'insert' segment, got {len(inserts)}")
    if len(inserts[0].q) != len(path_):
        raise r.fail(
            join_field(w, "segments"),
            f"the insert segment has {len(inserts[0].q)} configurations, insertion_path {len(path_)} poses",
        )
    stability = r.get(s, "stability", w, {})
    if not isinstance(stability, Mapping):
        raise r.fail(join_field(w, "stability"), f"expected an object, got {type(stability).__name__}")
    return PlanStep(
        index=index,
        moving=moving,
        held=held,
        assembled=tuple(assembled),
        insertion_direction=direction,
        insertion_path=path_,
        grasp_moving=r.transform(gm, "tcp_in_part", join_field(w, "grasp_moving")),
        grasp_held=r.transform(gh, "tcp_in_part", join_field(w, "grasp_held")),
        q_hold=r.field_array(gh, "q", join_field(w, "grasp_held"), (7,)),
        segments=segments,
        insertion_length_m=r.num(s, "insertion_length_m", w, travel),
        width_moving_m=r.num(gm, "width_m", join_field(w, "grasp_moving"), 0.0),
        width_held_m=r.num(gh, "width_m", join_field(w, "grasp_held"), 0.0),
        stability=dict(stability),
    )


def _fixtures(r: FieldReader, doc: Mapping, root: Path, names: list[str]) -> tuple[PlanFixture, ...]:
    """``fixtures[]``: none, or one per part."""
    fixtures = []
    for i, f in enumerate(r.list_(doc, "fixtures", "")):
        w = f"fixtures[{i}]"
        fixtures.append(
            PlanFixture(
                r.name(f, "part", w, names),
                _path(root, r.str_(f, "stl", w)),
                r.pose(f, "pose", w),
                r.pose(f, "part_pose", w),
                r.num(f, "pocket_depth_m", w, 0.0),
                r.field_array(f, "size_m", w, (3,)) if "size_m" in f else np.zeros(3),
                r.num(f, "drop_settle_m", w, 0.0),
                bool(r.get(f, "lift_clear", w, False)),
            )
        )
    if fixtures and sorted(f.part for f in fixtures) != sorted(names):
        raise r.fail("fixtures", f"cover {sorted(f.part for f in fixtures)}, expected one per part {sorted(names)}")
    return tuple(fixtures)


def parse_plan(doc: Any, path: str | Path) -> Plan:
    """Validate a plan document (as read from ``path``) and type it; raises :class:`PlanFormatError` naming the
    field. Checks shapes and types of every field, names against the parts, and the sequence's consistency."""
    path = Path(path)
    r = FieldReader(path)
    if not isinstance(doc, Mapping):
        raise r.fail("(top level)", f"expected a JSON object, got {type(doc).__name__}")
    version = r.get(doc, "schema_version", "")
    if version != PLAN_SCHEMA_VERSION:
        raise r.fail("schema_version", f"{version!r}, expected {PLAN_SCHEMA_VERSION} (re-plan with this version)")
    if r.get(doc, "units", "") != UNITS:
        raise r.fail("units", f"{doc.get('units')!r}, expected {UNITS!r} (plans are written in metres)")
    root = path.parent
    parts = _parts(r, doc, root)
    names = [p.name for p in parts]
    first = r.get(doc, "first_part", "")
    first_part = r.name(first, "part", "first_part", names)
    first_grasp = r.transform(r.get(first, "grasp", "first_part"), "tcp_in_part", "first_part.grasp")
    steps, seen = [], [first_part]
    for k, s in enumerate(r.list_(doc, "steps", "")):
        steps.append(_step(r, s, k, names, seen))
        seen.append(steps[-1].moving)
    if sorted(seen) != sorted(names):
        raise r.fail("steps", f"the sequence {seen} does not place every part exactly once ({sorted(names)})")
    fixtures = _fixtures(r, doc, root, names)
    setup = tuple(_segment(r, g, f"setup[{j}]", names) for j, g in enumerate(r.list_(doc, "setup", "")))
    collision = r.str_(doc, "collision", "", None)
    planning = r.str_(doc, "planning_collision", "", None)
    clearance = r.num(doc, "clearance_m", "", None)
    transit_clearance = r.num(doc, "transit_clearance_m", "", None)
    seed = r.get(doc, "seed", "", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise r.fail("seed", f"expected an integer, got {seed!r}")
    return Plan(
        name=r.str_(doc, "assembly", ""),
        path=path,
        parts=parts,
        steps=tuple(steps),
        first_part=first_part,
        first_grasp=first_grasp,
        fixtures=fixtures,
        setup=setup,
        workcell=_path(root, r.str_(doc, "workcell", "")),
        raw=dict(doc),
        assembly_frame=r.transform(doc, "assembly_frame", "") if "assembly_frame" in doc else np.eye(4),
        collision=_path(root, collision) if collision else None,
        fixture_collision=(root / "fixtures" / "collision.json").resolve(),
        planning_collision=_path(root, planning) if planning else None,
        seed=seed,
        orientation=r.str_(doc, "assembly_orientation", "", "as_modelled"),
        clearance_m=clearance,
        transit_clearance_m=transit_clearance,
    )


def load_plan(name_or_path: str | Path) -> Plan:
    """Read, validate and type a plan (a shipped name, a plan folder or a plan.json path).

    Raises :class:`PlanFormatError` (a ``ValueError``) naming the file and the field on a malformed plan, and
    ``FileNotFoundError`` listing the shipped plans when there is none.
    """
    path = resolve_plan_path(name_or_path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path}: not valid JSON ({exc})") from exc
    return parse_plan(doc, path)


def validate_plan(doc: Mapping[str, Any], source: str | Path = "<plan>") -> Plan:
    """Validate a plan document without reading a file; returns it typed (paths relative to ``source``'s folder)."""
    return parse_plan(doc, source)
