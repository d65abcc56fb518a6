"""The one owner of the plan format (``tasks/<assembly>/plan.json``) and the workcell format (``tasks/workcell.json``).

It reads, validates and writes both; the schema is documented field by field in ``docs/plan_schema.md``. The planner
writes through :func:`write_plan`, ``mani-assembly plan check`` and the environments read through :func:`load_plan`
and :func:`load_workcell_spec`. A malformed file raises :class:`PlanFormatError` (a ``ValueError``) naming the file
and the field, e.g. ``plan.json: steps[2].insertion_path: expected (N, 7) numbers, got shape (5, 6)``.

Numpy only: no torch, SAPIEN, ManiSkill, trimesh or FCL, so anything may import it cheaply.

Conventions: metres and radians; poses ``[x, y, z, qw, qx, qy, qz]`` (world frame, qw >= 0, SAPIEN's order); 4x4
matrices row-major; file paths relative to the plan's folder (absolute ones are accepted on reading).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mani_assembly.paths import tasks_dir

PLAN_SCHEMA_VERSION = 1
"""Version of ``plan.json``, written by :func:`write_plan` and required by :func:`load_plan`. Optional fields added
later (marked "optional" in docs/plan_schema.md) do not change it; a change that breaks readers does."""
WORKCELL_SCHEMA_VERSION = 1
ARM_ROLES = ("inserter", "holder")
SEGMENT_KINDS = ("to_pick", "approach", "lift", "transfer", "insert", "release", "regrasp")
UNITS = "m"


class PlanFormatError(ValueError):
    """A plan or workcell file does not follow the schema; the message names the file and the field."""


# --- poses ---------------------------------------------------------------------------------------------------------
def pose_to_matrix(pose: Sequence[float] | np.ndarray) -> np.ndarray:
    """``[x, y, z, qw, qx, qy, qz]`` (SAPIEN convention) -> 4x4; the quaternion is normalised."""
    x, y, z, w, qx, qy, qz = (float(v) for v in pose)
    n = np.sqrt(w * w + qx * qx + qy * qy + qz * qz)
    w, qx, qy, qz = w / n, qx / n, qy / n, qz / n
    rot = np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * w), 2 * (qx * qz + qy * w)],
            [2 * (qx * qy + qz * w), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * w)],
            [2 * (qx * qz - qy * w), 2 * (qy * qz + qx * w), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, [x, y, z]
    return m


def matrix_to_pose(m: np.ndarray) -> list[float]:
    """4x4 -> ``[x, y, z, qw, qx, qy, qz]`` with qw >= 0, rounded to 1e-9."""
    r = np.asarray(m)[:3, :3]
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0] * 4
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return [round(float(v), 9) + 0.0 for v in [*np.asarray(m)[:3, 3], *q]]


def rounded(a: Any, digits: int = 9) -> list:
    """An array as nested lists rounded to ``digits`` (no ``-0.0``): how every array is written."""
    return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()


# --- validation helpers ----------------------------------------------------------------------------------------------
class _Reader:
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
            raise self.fail(_join(where, key), "missing")
        return doc[key]

    def str_(self, doc: Any, key: str, where: str, default: Any = ...) -> str:
        v = self.get(doc, key, where, default)
        if v is default and default is not ...:
            return v
        if not isinstance(v, str) or not v:
            raise self.fail(_join(where, key), f"expected a non-empty string, got {v!r}")
        return v

    def num(self, doc: Any, key: str, where: str, default: Any = ..., positive: bool = False) -> float:
        v = self.get(doc, key, where, default)
        if v is default and default is not ...:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise self.fail(_join(where, key), f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.fail(_join(where, key), f"expected a number > 0, got {v!r}")
        return float(v)

    def int_(self, doc: Any, key: str, where: str) -> int:
        v = self.get(doc, key, where)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(_join(where, key), f"expected an integer, got {v!r}")
        return v

    def list_(self, doc: Any, key: str, where: str, default: Any = ...) -> list:
        v = self.get(doc, key, where, default)
        if not isinstance(v, list):
            raise self.fail(_join(where, key), f"expected a list, got {type(v).__name__}")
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
        return self.array(self.get(doc, key, where), shape, _join(where, key))

    def pose(self, doc: Any, key: str, where: str) -> np.ndarray:
        p = self.field_array(doc, key, where, (7,))
        if np.linalg.norm(p[3:]) < 1e-6:
            raise self.fail(_join(where, key), "the quaternion [qw, qx, qy, qz] has zero length")
        return p

    def transform(self, doc: Any, key: str, where: str) -> np.ndarray:
        m = self.field_array(doc, key, where, (4, 4))
        rot = m[:3, :3]
        if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
            raise self.fail(_join(where, key), "expected a rigid 4x4 (orthonormal rotation, last row 0 0 0 1)")
        return m

    def name(self, doc: Any, key: str, where: str, names: Iterable[str]) -> str:
        v = self.str_(doc, key, where)
        names = list(names)
        if v not in names:
            raise self.fail(_join(where, key), f"{v!r} is not one of the parts: {', '.join(names)}")
        return v


def _join(where: str, key: str) -> str:
    return key if not where else f"{where}.{key}"


def _path(root: Path, ref: str) -> Path:
    return (root / ref).resolve()


# --- typed plan ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanPart:
    name: str
    mesh: Path  # absolute path of the part mesh (assembled pose = mesh frame; multiply by mesh_scale for metres)
    assembled_pose: np.ndarray  # (7,) world pose of the mesh frame when assembled
    mass_kg: float
    mesh_scale: float = 1.0  # the mesh file's units in metres (1.0 for the shipped assets, 0.001 for mm CAD)
    collision_source: str = ""  # where its convex collision pieces came from (a file name, "coacd", ...)
    volume_m3: float = 0.0


@dataclass(frozen=True)
class PlanObstacles:
    """The scene a segment was planned (and is checked) against."""

    assembled: tuple[str, ...]  # parts at the assembly area
    in_fixtures: tuple[str, ...]  # parts still waiting in their fixtures
    other_arm_q: np.ndarray  # (7,) the other arm, fixed during the segment
    other_arm_finger_opening_m: float


@dataclass(frozen=True)
class PlanSegment:
    arm: str  # "inserter" or "holder"
    kind: str  # to_pick, approach, lift, transfer, insert, release, regrasp
    q: np.ndarray  # (N, 7) joint path
    finger_opening_m: float
    carrying: str | None
    obstacles: PlanObstacles | None = None


@dataclass(frozen=True)
class PlanStep:
    index: int
    moving: str
    held: str
    assembled: tuple[str, ...]  # parts already in place
    insertion_direction: np.ndarray  # (3,) unit, world
    insertion_path: np.ndarray  # (N, 7) world poses of the moving part's mesh frame, pre-insertion -> inserted
    grasp_moving: np.ndarray  # (4, 4) inserter TCP in the moving part's mesh frame
    grasp_held: np.ndarray  # (4, 4) holder TCP in the held part's mesh frame
    q_hold: np.ndarray  # (7,) holder joints during the insertion
    segments: tuple[PlanSegment, ...]
    insertion_length_m: float = 0.0  # pre-insertion pose -> assembled pose, along insertion_direction
    width_moving_m: float = 0.0  # distance between the inserting grasp's contacts
    width_held_m: float = 0.0
    stability: dict = field(default_factory=dict)  # the planner's SAPIEN check of the held subassembly


@dataclass(frozen=True)
class PlanFixture:
    part: str
    stl: Path
    pose: np.ndarray  # (7,) fixture frame in the world
    part_pose: np.ndarray  # (7,) the part's mesh frame in the world, resting in the fixture
    pocket_depth_m: float = 0.0
    size_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # block x, y, height
    drop_settle_m: float = 0.0
    lift_clear: bool = False


@dataclass(frozen=True)
class Plan:
    name: str
    path: Path
    parts: tuple[PlanPart, ...]
    steps: tuple[PlanStep, ...]
    first_part: str
    first_grasp: np.ndarray
    fixtures: tuple[PlanFixture, ...]
    setup: tuple[PlanSegment, ...]
    workcell: Path
    raw: dict[str, Any]
    assembly_frame: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4) CAD frame -> world, assembled
    collision: Path | None = None  # convex collision pieces per part (CAD frame, metres) for the physics
    fixture_collision: Path | None = None  # convex pieces per fixture (fixture frame)
    planning_collision: Path | None = None  # optional: the pieces the planner's physics checks used, if not those
    seed: int = 0
    orientation: str = "as_modelled"
    clearance_m: float | None = None  # optional: the per-side gap the physics pieces keep at mating pairs

    @property
    def sequence(self) -> list[str]:
        return [self.first_part] + [s.moving for s in self.steps]

    def part(self, name: str) -> PlanPart:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"{self.path}: no part {name!r} (parts: {', '.join(p.name for p in self.parts)})")

    def fixture(self, part: str) -> PlanFixture:
        for f in self.fixtures:
            if f.part == part:
                return f
        raise KeyError(f"{self.path}: no fixture for {part!r}")


def resolve_plan_path(name_or_path: str | Path) -> Path:
    """A shipped assembly name, a plan folder or a plan.json path -> the plan.json path."""
    p = Path(name_or_path)
    candidates = [p, p / "plan.json", tasks_dir() / str(name_or_path) / "plan.json"]
    for c in candidates:
        if c.is_file():
            return c
    shipped = (
        sorted(d.name for d in tasks_dir().iterdir() if (d / "plan.json").is_file()) if tasks_dir().is_dir() else []
    )
    raise FileNotFoundError(f"no plan at {name_or_path!r}; shipped plans: {', '.join(shipped) or 'none'}")


def _segment(r: _Reader, s: Any, where: str, names: list[str]) -> PlanSegment:
    arm = r.str_(s, "arm", where)
    if arm not in ARM_ROLES:
        raise r.fail(_join(where, "arm"), f"{arm!r} is not one of: {', '.join(ARM_ROLES)}")
    kind = r.str_(s, "kind", where)
    if kind not in SEGMENT_KINDS:
        raise r.fail(_join(where, "kind"), f"{kind!r} is not one of: {', '.join(SEGMENT_KINDS)}")
    carrying = r.get(s, "carrying", where)
    if carrying is not None and carrying not in names:
        raise r.fail(_join(where, "carrying"), f"{carrying!r} is neither null nor one of the parts: {', '.join(names)}")
    obstacles = None
    o = r.get(s, "obstacles", where, None)
    if o is not None:
        ow = _join(where, "obstacles")
        for key in ("assembled", "in_fixtures"):
            bad = [n for n in r.list_(o, key, ow) if n not in names]
            if bad:
                raise r.fail(_join(ow, key), f"{bad} are not parts ({', '.join(names)})")
        obstacles = PlanObstacles(
            tuple(o["assembled"]),
            tuple(o["in_fixtures"]),
            r.field_array(o, "other_arm_q", ow, (7,)),
            r.num(o, "other_arm_finger_opening_m", ow),
        )
    return PlanSegment(
        arm, kind, r.field_array(s, "q", where, (None, 7)), r.num(s, "finger_opening_m", where), carrying, obstacles
    )


def parse_plan(doc: Any, path: str | Path) -> Plan:
    """Validate a plan document (as read from ``path``) and type it; raises :class:`PlanFormatError` naming the
    field. Checks shapes and types of every field, names against the parts, and the sequence's consistency."""
    path = Path(path)
    r = _Reader(path)
    if not isinstance(doc, Mapping):
        raise r.fail("(top level)", f"expected a JSON object, got {type(doc).__name__}")
    version = r.get(doc, "schema_version", "")
    if version != PLAN_SCHEMA_VERSION:
        raise r.fail("schema_version", f"{version!r}, expected {PLAN_SCHEMA_VERSION} (re-plan with this version)")
    if r.get(doc, "units", "") != UNITS:
        raise r.fail("units", f"{doc.get('units')!r}, expected {UNITS!r} (plans are written in metres)")
    root = path.parent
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
    first = r.get(doc, "first_part", "")
    first_part = r.name(first, "part", "first_part", names)
    first_grasp = r.transform(r.get(first, "grasp", "first_part"), "tcp_in_part", "first_part.grasp")
    steps = []
    seen = [first_part]
    for k, s in enumerate(r.list_(doc, "steps", "")):
        w = f"steps[{k}]"
        index = r.int_(s, "index", w)
        if index != k:
            raise r.fail(_join(w, "index"), f"{index}, expected {k} (steps are listed in order)")
        moving = r.name(s, "moving", w, names)
        held = r.name(s, "held", w, names)
        assembled = r.list_(s, "assembled", w)
        if sorted(assembled) != sorted(seen):
            raise r.fail(_join(w, "assembled"), f"{assembled}, expected the parts placed before it: {sorted(seen)}")
        if moving in seen:
            raise r.fail(_join(w, "moving"), f"{moving!r} is already assembled")
        if held not in seen:
            raise r.fail(_join(w, "held"), f"{held!r} is not in the subassembly {sorted(seen)}")
        direction = r.field_array(s, "insertion_direction", w, (3,))
        if abs(np.linalg.norm(direction) - 1.0) > 1e-6:
            length = np.linalg.norm(direction)
            raise r.fail(_join(w, "insertion_direction"), f"expected a unit vector, got length {length}")
        path_ = r.field_array(s, "insertion_path", w, (None, 7))
        travel = float(np.linalg.norm(path_[0, :3] - path_[-1, :3]))
        gm, gh = r.get(s, "grasp_moving", w), r.get(s, "grasp_held", w)
        segments = tuple(_segment(r, g, f"{w}.segments[{j}]", names) for j, g in enumerate(r.list_(s, "segments", w)))
        inserts = [g for g in segments if g.kind == "insert"]
        if len(inserts) != 1:
            raise r.fail(_join(w, "segments"), f"expected exactly one 'insert' segment, got {len(inserts)}")
        if len(inserts[0].q) != len(path_):
            raise r.fail(
                _join(w, "segments"),
                f"the insert segment has {len(inserts[0].q)} configurations, insertion_path {len(path_)} poses",
            )
        stability = r.get(s, "stability", w, {})
        if not isinstance(stability, Mapping):
            raise r.fail(_join(w, "stability"), f"expected an object, got {type(stability).__name__}")
        steps.append(
            PlanStep(
                index=index,
                moving=moving,
                held=held,
                assembled=tuple(assembled),
                insertion_direction=direction,
                insertion_path=path_,
                grasp_moving=r.transform(gm, "tcp_in_part", _join(w, "grasp_moving")),
                grasp_held=r.transform(gh, "tcp_in_part", _join(w, "grasp_held")),
                q_hold=r.field_array(gh, "q", _join(w, "grasp_held"), (7,)),
                segments=segments,
                insertion_length_m=r.num(s, "insertion_length_m", w, travel),
                width_moving_m=r.num(gm, "width_m", _join(w, "grasp_moving"), 0.0),
                width_held_m=r.num(gh, "width_m", _join(w, "grasp_held"), 0.0),
                stability=dict(stability),
            )
        )
        seen.append(moving)
    if sorted(seen) != sorted(names):
        raise r.fail("steps", f"the sequence {seen} does not place every part exactly once ({sorted(names)})")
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
    setup = tuple(_segment(r, g, f"setup[{j}]", names) for j, g in enumerate(r.list_(doc, "setup", "")))
    collision = r.str_(doc, "collision", "", None)
    planning = r.str_(doc, "planning_collision", "", None)
    clearance = r.num(doc, "clearance_m", "", None)
    seed = r.get(doc, "seed", "", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise r.fail("seed", f"expected an integer, got {seed!r}")
    return Plan(
        name=r.str_(doc, "assembly", ""),
        path=path,
        parts=tuple(parts),
        steps=tuple(steps),
        first_part=first_part,
        first_grasp=first_grasp,
        fixtures=tuple(fixtures),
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


# --- writing -------------------------------------------------------------------------------------------------------
def relpath(path: str | Path, start: str | Path) -> str:
    """``path`` relative to the folder ``start``, with forward slashes (how every path in a plan is written)."""
    return Path(os.path.relpath(Path(path).resolve(), Path(start).resolve())).as_posix()


def part_entry(
    name: str,
    mesh: str,
    mesh_scale: float,
    collision_source: str,
    assembled: np.ndarray,
    volume_m3: float,
    density_kg_m3: float,
) -> dict:
    """One ``parts[]`` entry; ``assembled`` is the 4x4 mesh frame -> world when assembled."""
    return {
        "name": name,
        "mesh": mesh,
        "mesh_scale": mesh_scale,
        "collision_source": collision_source,
        "assembled_pose": matrix_to_pose(assembled),
        "volume_m3": round(float(volume_m3), 12),
        "mass_kg": round(float(volume_m3) * density_kg_m3, 9),
    }


def fixture_entry(
    part: str,
    pose: np.ndarray,
    part_pose: np.ndarray,
    pocket_depth_m: float,
    size_m: np.ndarray,
    drop_settle_m: float,
    lift_clear: bool,
) -> dict:
    """One ``fixtures[]`` entry; ``pose`` and ``part_pose`` are 4x4 (world)."""
    return {
        "part": part,
        "stl": f"fixtures/{part}.stl",
        "pose": matrix_to_pose(pose),
        "part_pose": matrix_to_pose(part_pose),
        "pocket_depth_m": round(float(pocket_depth_m), 6),
        "size_m": rounded(size_m, 6),
        "drop_settle_m": round(float(drop_settle_m), 6),
        "lift_clear": bool(lift_clear),
    }


def segment_entry(
    arm: str,
    kind: str,
    path: Sequence[np.ndarray],
    opening: float,
    carrying: str | None,
    assembled: Iterable[str],
    waiting: Iterable[str],
    other_q: np.ndarray,
    other_opening: float,
) -> dict:
    """One joint-space segment (``setup[]`` or ``steps[].segments[]``) and the scene it was planned against."""
    return {
        "arm": arm,
        "kind": kind,
        "finger_opening_m": round(float(opening), 6),
        "carrying": carrying,
        "obstacles": {
            "assembled": sorted(assembled),
            "in_fixtures": sorted(waiting),
            "other_arm_q": rounded(other_q),
            "other_arm_finger_opening_m": round(float(other_opening), 6),
        },
        "q": [rounded(q) for q in path],
    }


def step_entry(
    index: int,
    moving: str,
    held: str,
    assembled: Iterable[str],
    direction: np.ndarray,
    length_m: float,
    path: Sequence[np.ndarray],
    grasp_moving: np.ndarray,
    width_moving_m: float,
    grasp_held: np.ndarray,
    width_held_m: float,
    q_hold: np.ndarray,
    stability: dict,
    segments: list[dict],
) -> dict:
    """One ``steps[]`` entry; ``path`` is the moving part's 4x4 poses (world), grasps are 4x4 TCP-in-part."""
    return {
        "index": index,
        "moving": moving,
        "held": held,
        "assembled": sorted(assembled),
        "insertion_direction": rounded(direction),
        "insertion_length_m": round(float(length_m), 6),
        "insertion_path": [matrix_to_pose(m) for m in path],
        "grasp_moving": {"arm": "inserter", "tcp_in_part": rounded(grasp_moving), "width_m": round(width_moving_m, 6)},
        "grasp_held": {
            "arm": "holder",
            "tcp_in_part": rounded(grasp_held),
            "width_m": round(width_held_m, 6),
            "q": rounded(q_hold),
        },
        "stability": stability,
        "segments": segments,
    }


def plan_document(
    assembly: str,
    seed: int,
    workcell: str,
    parts_folder: str,
    collision: str,
    orientation: str,
    assembly_frame: np.ndarray,
    parts: list[dict],
    first_part: str,
    first_grasp: np.ndarray,
    fixtures: list[dict],
    setup: list[dict],
    steps: list[dict],
    summary: dict,
    **optional: Any,
) -> dict:
    """The whole plan document (paths relative to the plan's folder); ``optional`` adds the optional top-level
    fields of docs/plan_schema.md (``planning_collision``, ``clearance_m``, ``poses_file``, ``units_in``)."""
    unknown = set(optional) - OPTIONAL_TOP_LEVEL
    if unknown:
        known = sorted(OPTIONAL_TOP_LEVEL)
        raise PlanFormatError(f"plan_document: unknown optional fields {sorted(unknown)} (known: {known})")
    doc = {
        "schema_version": PLAN_SCHEMA_VERSION,
        "units": UNITS,
        "assembly": assembly,
        "seed": seed,
        "workcell": workcell,
        "parts_folder": parts_folder,
        "collision": collision,
        "assembly_orientation": orientation,
        "assembly_frame": rounded(assembly_frame),
        "parts": parts,
        "first_part": {"part": first_part, "grasp": {"arm": "holder", "tcp_in_part": rounded(first_grasp)}},
        "fixtures": fixtures,
        "setup": setup,
        "steps": steps,
        "summary": summary,
    }
    doc.update({k: v for k, v in optional.items() if v is not None})
    return doc


OPTIONAL_TOP_LEVEL = {"planning_collision", "clearance_m", "poses_file", "units_in"}


def dumps_plan(doc: Mapping[str, Any]) -> str:
    """The plan as written to disk: sorted keys, one-space indent, trailing newline."""
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"


def write_plan(path: str | Path, doc: Mapping[str, Any]) -> Path:
    """Validate ``doc`` (as if it were read from ``path``) and write it; refuses to write a malformed plan."""
    path = Path(path)
    parse_plan(json.loads(json.dumps(doc)), path)  # what a reader will see, JSON round-trip included
    path.write_text(dumps_plan(doc))
    return path


# --- workcell ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmSpec:
    role: str
    robot: str
    urdf: str  # as written in the file (a path inside the mani-skill package)
    tcp_frame: str
    base_pose: np.ndarray  # (4, 4) world


@dataclass(frozen=True)
class WorkcellSpec:
    """``tasks/workcell.json`` typed: arms by role, the table, the assembly area and the pick area (world, metres)."""

    path: Path
    arms: dict[str, ArmSpec]
    table_center: np.ndarray  # (3,)
    table_size: np.ndarray  # (3,)
    assembly_pose: np.ndarray  # (4, 4)
    pick_center: np.ndarray  # (3,)
    pick_size: np.ndarray  # (2,)
    home_q: np.ndarray  # (7,)
    raw: dict[str, Any]


def load_workcell_spec(path: str | Path | None = None) -> WorkcellSpec:
    """Read and validate a workcell file (default ``tasks/workcell.json``); errors name the file and the field."""
    path = Path(path) if path else tasks_dir() / "workcell.json"
    r = _Reader(path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path}: not valid JSON ({exc})") from exc
    version = r.get(doc, "schema_version", "")
    if version != WORKCELL_SCHEMA_VERSION:
        raise r.fail("schema_version", f"{version!r}, expected {WORKCELL_SCHEMA_VERSION}")
    if r.get(doc, "units", "") != UNITS:
        raise r.fail("units", f"{doc.get('units')!r}, expected {UNITS!r}")
    arms_doc = r.get(doc, "arms", "")
    missing = [role for role in ARM_ROLES if not isinstance(arms_doc, Mapping) or role not in arms_doc]
    if missing:
        raise r.fail("arms", f"roles {missing} missing (need: {', '.join(ARM_ROLES)})")
    arms = {}
    for role in ARM_ROLES:
        a, w = arms_doc[role], f"arms.{role}"
        arms[role] = ArmSpec(
            role,
            r.str_(a, "robot", w, "panda"),
            r.str_(a, "urdf", w, ""),
            r.str_(a, "tcp_frame", w, "panda_hand_tcp"),
            pose_to_matrix(r.pose(a, "base_pose", w)),
        )
    table = r.get(doc, "table", "")
    pick = r.get(doc, "pick_area", "")
    size = r.field_array(table, "size", "table", (3,))
    if np.any(size <= 0):
        raise r.fail("table.size", f"expected positive extents, got {size.tolist()}")
    return WorkcellSpec(
        path=path,
        arms=arms,
        table_center=r.field_array(table, "center", "table", (3,)),
        table_size=size,
        assembly_pose=pose_to_matrix(r.pose(r.get(doc, "assembly_area", ""), "pose", "assembly_area")),
        pick_center=r.field_array(pick, "center", "pick_area", (3,)),
        pick_size=r.field_array(pick, "size", "pick_area", (2,)),
        home_q=r.field_array(doc, "home_q", "", (7,)),
        raw=doc,
    )


__all__ = [
    "ARM_ROLES",
    "PLAN_SCHEMA_VERSION",
    "SEGMENT_KINDS",
    "WORKCELL_SCHEMA_VERSION",
    "ArmSpec",
    "Plan",
    "PlanFixture",
    "PlanFormatError",
    "PlanObstacles",
    "PlanPart",
    "PlanSegment",
    "PlanStep",
    "WorkcellSpec",
    "dumps_plan",
    "fixture_entry",
    "load_plan",
    "load_workcell_spec",
    "matrix_to_pose",
    "parse_plan",
    "part_entry",
    "plan_document",
    "pose_to_matrix",
    "relpath",
    "resolve_plan_path",
    "rounded",
    "segment_entry",
    "step_entry",
    "validate_plan",
    "write_plan",
]
