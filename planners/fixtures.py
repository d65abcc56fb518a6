"""Grasp-oriented fixtures (paper section 3.3): a block with a convex-walled pocket that holds a part so that its
planned grasp faces straight up and it lifts straight out.

Per part: turn it so the grasp's approach axis points down (the gripper comes from above and lifts straight up);
make the pocket as deep as the part's centre of mass sits above its lowest point (so the centre of mass is at the
opening), but shallow enough that the fingers stay above the block; project the turned part along the lift
direction to a 2D polygon (manifold3d), offset it by a clearance and cut-extrude it from a block. Verified by a
SAPIEN drop test (the part settles in its pocket) and an FCL sweep (it lifts straight out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from manifold3d import CrossSection, JoinType, Manifold, Mesh, OpType

from mani_assembly.geometry.collide import Body, fcl_convex, group_manager, hulls_body, pieces_body, sweep_clear
from mani_assembly.geometry.decompose import convex_decomposition_2d, extrude_convex_2d
from planners.grasps import Grasp
from planners.stability import simulate_held

FIXTURE_CLEARANCE_M = 0.001
WALL_M = 0.008
FLOOR_M = 0.005
FINGER_BELOW_TCP_M = 0.0095
FINGER_GAP_M = 0.003
MIN_DEPTH_M = 0.003
WALL_HELD_MIN_DEPTH_M = 0.02
"""A part whose centre of mass is not over its own base (a disc on its edge) is accepted only in a pocket at least
this deep, where the walls hold it upright; the drop test then decides."""
MAX_DROP_SETTLE_M = 0.004
MAX_DROP_TURN_DEG = 2.5
"""Half of what ``Assembly-v1`` allows a waiting part (5 deg, then ``part_dropped``): a round leg picked across two
facets of its 32-gon lay 5.6 deg off its square block's face, settled 2.3 mm (under the 4 mm limit) by rolling onto
it, and failed the zero-error rollout at its first step (the stool exported with zero clearance)."""
STEP_M = 0.004
"""A stepped pocket's floor (:func:`build_fixture` with ``stepped``): squares this wide, each raised to the clearance
under the part's lowest point over it."""
STEP_GAP_M = 0.0003
"""A step of a stepped floor ends this far under the part's lowest point over its square widened by this much: the
part lifts straight out, and it settles by about this much onto the steps' edges (with the pocket's clearance of
:data:`FIXTURE_CLEARANCE_M` under a slab turned 45 degrees it settled 3.3-5.9 mm, over the 4 mm limit)."""
STEP_MERGE_M = 0.00025
"""Squares of one column of a stepped floor whose heights differ by at most this make one step (the lowest)."""
MIN_STEP_M = 0.0005
"""A square of a stepped floor lower than this above the flat floor is left flat."""
PICK_TCP_ROTATION = np.diag([1.0, -1.0, -1.0])
"""TCP orientation at every pick (world): approach straight down, fingers closing along world y."""


class FixtureError(ValueError):
    pass


class DropTestError(FixtureError):
    """The part moves or turns too far in its fixture's drop test: a stepped floor may hold it (:func:`build_fixture`
    with ``stepped``)."""


@dataclass
class Fixture:
    part: str
    part_in_fixture: np.ndarray  # 4x4: part (CAD frame) -> fixture frame
    depth: float  # pocket depth, m
    size: np.ndarray  # block footprint (x, y) and height, m
    mesh: trimesh.Trimesh  # fixture frame, m
    pieces: list[np.ndarray]  # fixture frame, m
    drop_settle_m: float = 0.0
    lift_clear: bool = False
    tcp_in_fixture: np.ndarray | None = None  # 4x4: the planned pick's TCP in the fixture frame
    finger_opening_m: float = 0.04  # each finger's opening as the hand comes down for that pick
    part_top_m: float = 0.0  # highest point of the part standing in its fixture (fixture frame z)


def fixture_orientation(grasp: Grasp) -> np.ndarray:
    """Rotation taking the part's CAD frame to the fixture frame so the grasp's TCP points straight down."""
    return PICK_TCP_ROTATION @ grasp.pose[:3, :3].T


def fixture_depth(mesh: trimesh.Trimesh, grasp: Grasp) -> float | None:
    """Pocket depth for this grasp (centre of mass at the opening, fingers above the block); None if too shallow."""
    rot = fixture_orientation(grasp)
    z = np.asarray(mesh.vertices) @ rot[2]
    z_low = float(z.min())
    com = float(rot[2] @ mesh.center_mass) - z_low
    tcp = float(rot[2] @ grasp.pose[:3, 3]) - z_low
    depth = min(com, tcp - FINGER_BELOW_TCP_M - FINGER_GAP_M)
    return depth if depth >= MIN_DEPTH_M else None


def stands_on_base(mesh: trimesh.Trimesh, grasp: Grasp, tolerance: float = 0.001) -> bool:
    """Quick test before the drop test: in the fixture orientation, is the centre of mass over the part's support
    polygon (its points within ``tolerance`` of the lowest)? A part that would tip only rests against the walls."""
    from scipy.spatial import ConvexHull, QhullError

    rot = fixture_orientation(grasp)
    verts = np.asarray(mesh.vertices) @ rot.T
    base = verts[verts[:, 2] < verts[:, 2].min() + tolerance][:, :2]
    com = (rot @ mesh.center_mass)[:2]
    if len(base) < 3:
        return False
    try:
        hull = ConvexHull(base)
    except QhullError:
        return False
    return bool(np.all(hull.equations[:, :2] @ com + hull.equations[:, 2] <= -1e-4))


def build_fixture(
    part: str,
    mesh: trimesh.Trimesh,
    pieces: list[np.ndarray],
    grasp: Grasp,
    hulls: list | None = None,
    outlines: dict | None = None,
    stepped: bool = False,
) -> Fixture:
    """Design and verify the fixture for one part and its planned (inserting or first holding) grasp.

    ``hulls``: the part's shrunk collision hulls (:func:`mani_assembly.geometry.collide.shrunk_hulls`), if already
    computed. ``outlines``: a cache (one per part) of the pocket's outline and its convex decomposition by the
    fixture's orientation: grasps that differ only in where along the approach the hand holds (so only in the
    pocket's depth) share it, and the fixture is the same as built without the cache. ``stepped``: the pocket's floor
    stepped up under the part (:func:`_floor_steps`), for a part that fails the flat floor's drop test
    (:class:`DropTestError`): a part turned so that it stands on an edge (a slab gripped at 45 degrees) slides along a
    flat floor under its own overhang and tips over (the zero-clearance gamepad's top shell: 23-26 degrees, 35-52 mm
    in 0.1 s, in every pocket its 45-degree grasps got); on steps that follow its underside it stays."""
    depth = fixture_depth(mesh, grasp)
    if depth is None:
        raise FixtureError(f"{part}: the planned grasp is too close to the part's bottom for a fixture pocket")
    if not stands_on_base(mesh, grasp) and depth < WALL_HELD_MIN_DEPTH_M:
        raise FixtureError(
            f"{part}: turned for this grasp, the part's centre of mass is not over its base and the pocket "
            f"({depth * 1e3:.1f} mm) is too shallow for its walls to hold it upright"
        )
    rot = fixture_orientation(grasp)
    key = rot.tobytes()
    if outlines is None or key not in outlines:
        outline = _pocket_outline(mesh, rot)
        if outlines is not None:
            outlines[key] = outline
    else:
        outline = outlines[key]
    steps = _floor_steps(mesh, outline[0], outline[2], FLOOR_M * 1000.0, (FLOOR_M + depth) * 1000.0) if stepped else []
    if stepped and not steps:
        raise FixtureError(f"{part}: no square of the pocket's floor rises under the part (a stepped floor is flat)")
    return _designed(part, depth, outline, grasp, pieces, hulls, steps)


def _designed(
    part: str,
    depth: float,
    outline: tuple,
    grasp: Grasp,
    pieces: list[np.ndarray],
    hulls: list | None,
    steps: tuple | list,
) -> Fixture:
    """The fixture of :func:`build_fixture` from its pocket's outline (:func:`_pocket_outline`) and ``depth``, with
    the floor ``steps`` (:func:`_floor_steps`: convex polygons, mm, and the height each rises to) if any; verified
    (:func:`verify_fixture`)."""
    place, block, hole, (x0, y0, x1, y1), (floor_cells, wall_cells), height = outline
    wall = WALL_M * 1000.0
    top = (FLOOR_M + depth) * 1000.0
    floor = FLOOR_M * 1000.0
    pieces_mm = [extrude_convex_2d(c, 0.0, floor) for c in floor_cells]
    pieces_mm += [extrude_convex_2d(c, floor, top) for c in wall_cells]
    pieces_mm += [extrude_convex_2d(c, floor, z) for c, z in steps]
    fixture_pieces = [p * 1e-3 for p in pieces_mm]
    solid = Manifold.extrude(block, top) - Manifold.extrude(hole, top - floor + 1.0).translate([0, 0, floor])
    if len(steps):
        risers = [Manifold.extrude(CrossSection([c]), z - floor).translate([0, 0, floor]) for c, z in steps]
        solid = Manifold.batch_boolean([solid, *risers], OpType.Add)
    out = solid.scale([1e-3] * 3).to_mesh()
    fmesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=False)
    size = np.array([(x1 - x0 + 2 * wall) * 1e-3, (y1 - y0 + 2 * wall) * 1e-3, top * 1e-3])
    fixture = Fixture(
        part,
        place,
        depth,
        size,
        fmesh,
        fixture_pieces,
        tcp_in_fixture=place @ grasp.pose,
        finger_opening_m=grasp.finger_opening(),
        part_top_m=height,
    )
    verify_fixture(fixture, pieces, hulls)
    return fixture


def _floor_steps(
    mesh: trimesh.Trimesh, place: np.ndarray, hole: CrossSection, floor: float, top: float
) -> list[tuple[np.ndarray, float]]:
    """A stepped floor for the pocket ``hole`` (mm, the fixture frame) under the part placed by ``place``: the
    pocket's convex cells cut into :data:`STEP_M` squares, each (a convex polygon) with the height it rises to,
    :data:`STEP_GAP_M` under the part's lowest point over the square widened by that gap (so the part lifts straight
    out and does not touch it as placed), at most the pocket's ``top``; squares less than :data:`MIN_STEP_M` above
    the ``floor`` stay flat."""
    verts = (np.asarray(mesh.vertices) @ place[:3, :3].T + place[:3, 3]) * 1000.0
    turned = Manifold(Mesh(np.asarray(verts, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32)))
    gap, size = STEP_GAP_M * 1000.0, STEP_M * 1000.0
    above = float(verts[:, 2].max()) + 1.0
    x0, y0, x1, y1 = hole.bounds()
    steps = []
    for cell in convex_decomposition_2d(hole, tries=4):
        region = CrossSection([cell])
        lo, hi = cell.min(axis=0), cell.max(axis=0)
        rows = range(int(np.floor((lo[1] - y0) / size)), int(np.ceil((hi[1] - y0) / size)))
        for ix in range(int(np.floor((lo[0] - x0) / size)), int(np.ceil((hi[0] - x0) / size))):
            column = []  # (row, height) of each square of this column that rises
            for iy in rows:
                square = CrossSection.square([size, size]).translate([x0 + ix * size, y0 + iy * size])
                piece = region ^ square
                if piece.area() < 1e-3 * size * size:
                    continue
                under = turned ^ Manifold.extrude(piece.offset(gap, JoinType.Square), above)
                if under.is_empty():
                    continue
                z = min(float(np.asarray(under.bounding_box())[2]) - gap, top)
                if z - floor >= MIN_STEP_M * 1000.0:
                    column.append((iy, z))
            # neighbouring squares of a column within STEP_MERGE_M of each other make one step (their lowest)
            runs: list[list[tuple[int, float]]] = []
            for iy, z in column:
                run = runs[-1] if runs else None
                if (
                    run
                    and run[-1][0] == iy - 1
                    and max(max(h for _, h in run), z) - min(min(h for _, h in run), z) <= (STEP_MERGE_M * 1000.0)
                ):
                    run.append((iy, z))
                else:
                    runs.append([(iy, z)])
            for run in runs:
                strip = CrossSection.square([size, size * len(run)]).translate([x0 + ix * size, y0 + run[0][0] * size])
                for polygon in (region ^ strip).to_polygons():
                    steps.append((np.asarray(polygon, dtype=np.float64), min(h for _, h in run)))
    return steps


def _pocket_outline(mesh: trimesh.Trimesh, rot: np.ndarray) -> tuple:
    """What a fixture's design takes from the part turned by ``rot`` alone (not from the pocket's depth): the part's
    placement in the fixture frame, the block and the pocket's outline (mm, manifold3d CrossSections), the outline's
    bounds, the exact convex cells of the floor and of the walls (:func:`convex_decomposition_2d`, 4 randomised
    orders each), and the part's standing height (m) above the fixture frame's origin."""
    verts = np.asarray(mesh.vertices) @ rot.T
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    offset = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, FLOOR_M - lo[2]])
    place = np.eye(4)
    place[:3, :3], place[:3, 3] = rot, offset
    turned = Manifold(
        Mesh(np.asarray((verts + offset) * 1000.0, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32))
    )
    # 32 segments per circle, passed positionally: manifold3d 3 names it circular_segments, manifold3d 4 quality
    hole = turned.project().offset(FIXTURE_CLEARANCE_M * 1000.0, JoinType.Round, 2.0, 32)
    hole = hole.simplify(0.01)
    (x0, y0, x1, y1) = hole.bounds()
    wall = WALL_M * 1000.0
    block = CrossSection.square([x1 - x0 + 2 * wall, y1 - y0 + 2 * wall]).translate([x0 - wall, y0 - wall])
    cells = (convex_decomposition_2d(block, tries=4), convex_decomposition_2d(block - hole, tries=4))
    return place, block, hole, (x0, y0, x1, y1), cells, float(hi[2] - lo[2] + FLOOR_M)


def verify_fixture(fixture: Fixture, part_pieces: list[np.ndarray], hulls: list | None = None) -> None:
    """Drop test (SAPIEN) and straight-up lift (FCL) of the part in its fixture; raises FixtureError on failure."""
    placed = [p @ fixture.part_in_fixture[:3, :3].T + fixture.part_in_fixture[:3, 3] for p in part_pieces]
    result = simulate_held({"fixture": fixture.pieces, "part": placed}, "fixture", seconds=0.5)
    fixture.drop_settle_m = result.displacement_m["part"]
    if fixture.drop_settle_m > MAX_DROP_SETTLE_M or result.late_motion_m["part"] > 0.0005:
        raise DropTestError(
            f"{fixture.part}: part moves {fixture.drop_settle_m * 1e3:.1f} mm in its fixture (drop test, limit "
            f"{MAX_DROP_SETTLE_M * 1e3:.1f} mm)"
        )
    if result.turned_deg["part"] > MAX_DROP_TURN_DEG:
        raise DropTestError(
            f"{fixture.part}: part turns {result.turned_deg['part']:.1f} deg in its fixture (drop test, limit "
            f"{MAX_DROP_TURN_DEG:g} deg)"
        )
    height = float(np.concatenate(placed)[:, 2].max() - np.concatenate(placed)[:, 2].min())
    block = Body([fcl_convex(p) for p in fixture.pieces])  # exact; the part's pieces carry the touch tolerance
    moving = pieces_body(placed) if hulls is None else hulls_body(hulls, fixture.part_in_fixture)
    ok, where, _ = sweep_clear(moving, group_manager([block]), np.eye(4), np.array([0, 0, 1.0]), height + 0.005, 0.0002)
    fixture.lift_clear = ok
    if not ok:
        raise FixtureError(
            f"{fixture.part}: the part cannot lift straight out of its fixture (blocked at {where:.4f} m)"
        )


HAND_MARGIN_M = 0.005
"""Clearance (xy) kept between a descending hand's footprint and another fixture's block."""
LAYOUT_STEP_M = 0.005


def hand_rect(fixture: Fixture) -> tuple[np.ndarray, float] | None:
    """The xy rectangle ``[x0, y0, x1, y1]`` (fixture frame) the hand covers as it comes straight down onto the
    planned pick, and the lowest point it reaches (z, fixture frame); None if the fixture has no planned pick."""
    if fixture.tcp_in_fixture is None:
        return None
    from planners.robot import gripper_points_in_tcp

    pts = gripper_points_in_tcp(round(float(fixture.finger_opening_m), 4))
    m = fixture.tcp_in_fixture
    pts = pts @ m[:3, :3].T + m[:3, 3]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return np.array([lo[0], lo[1], hi[0], hi[1]]), float(lo[2])


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _clash(a: tuple, b: tuple, gap: float) -> bool:
    """Two placed fixtures ``(block rect, hand rect or None, hand's lowest z, part top)`` conflict: their blocks come
    within ``gap``, or either's descending hand comes within :data:`HAND_MARGIN_M` of the other's block while
    reaching below the other's part top."""
    if _overlap(a[0] + np.array([-gap, -gap, gap, gap]), b[0]):
        return True
    margin = HAND_MARGIN_M * np.array([-1, -1, 1, 1])
    for (_, hand, low, _), (block, _, _, top) in ((a, b), (b, a)):
        if hand is not None and low < top and _overlap(hand + margin, block):
            return True
    return False


def layout(
    fixtures: list[Fixture],
    centre: np.ndarray,
    size: np.ndarray,
    gap: float = 0.01,
    keep_out: tuple[float, float, float, float] | None = None,
    variant: int = 0,
    hands: bool = True,
) -> list[np.ndarray]:
    """Place fixture footprints in the pick area, greedily, first fit on a 5 mm grid scanned in columns: from the
    area's +y edge towards -y (the first fixture is nearest the holding arm), columns stacked along +x.
    ``variant`` 1 places the fixtures after the first from the -y edge up; 2 stacks the columns from the far (+x)
    edge; 3 does both (the planner tries them in turn when a layout leaves a pick unreachable). ``hands=False``
    drops the hand-footprint rule below (a denser layout; the motion planner still checks every descent).

    A place is taken when the block keeps ``gap`` to every block already placed and stays off ``keep_out``
    ``(x0, y0, x1, y1)`` (world, m: the footprint of the assembly above the table, so that no pick happens beneath
    it), and when no descending hand (the planned pick's gripper, straight down) comes within
    :data:`HAND_MARGIN_M` of another fixture's block, where the hand reaches below that fixture's part top.
    Returns the fixture origins (4x4, world; the fixture frame's origin is its footprint centre)."""
    ax0, ay1 = centre[0] - size[0] / 2, centre[1] + size[1] / 2
    step = LAYOUT_STEP_M
    placed: list[tuple] = []  # (block rect, hand rect or None, hand's lowest z, part top)
    origins = []
    for k, f in enumerate(fixtures):
        down = k == 0 or variant in (0, 2)
        x_far = variant in (2, 3)
        w, d = float(f.size[0]), float(f.size[1])
        hand = hand_rect(f) if hands else None
        top = max(float(f.size[2]), f.part_top_m)
        found = None
        nx = int(np.floor((size[0] - w) / step + 1e-9))
        ny = int(np.floor((size[1] - d) / step + 1e-9))
        for i in range(nx + 1) if w <= size[0] + 1e-9 and d <= size[1] + 1e-9 else []:
            cx = ax0 + size[0] - w / 2 - i * step if x_far else ax0 + w / 2 + i * step
            for j in range(ny + 1):
                cy = ay1 - d / 2 - j * step if down else ay1 - size[1] + d / 2 + j * step
                block = np.array([cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2])
                if keep_out is not None and _overlap(block, keep_out):
                    continue
                h = None if hand is None else hand[0] + np.array([cx, cy, cx, cy])
                candidate = (block, h, None if hand is None else hand[1], top)
                if not any(_clash(candidate, other, gap) for other in placed):
                    found = (cx, cy, candidate)
                    break
            if found is not None:
                break
        if found is None:
            raise FixtureError(
                f"fixtures do not fit in the pick area {np.round(size, 3).tolist()} m"
                f"{' beside the assembly' if keep_out else ''} (at {f.part})"
            )
        cx, cy, candidate = found
        placed.append(candidate)
        m = np.eye(4)
        m[:3, 3] = [cx, cy, centre[2]]
        origins.append(m)
    return origins
