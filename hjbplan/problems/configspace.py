"""Higher-dimensional worlds: a 2-link planar arm's configuration space and a 3-D voxel building.

Two-link arm
------------
Joint angles ``q = (q1, q2)`` in radians: link 1 (length l1) leaves the base at angle q1, link 2
(length l2) leaves the elbow at angle q1 + q2 (relative joint). Forward kinematics:

    elbow = base + l1 (cos q1, sin q1),   tip = elbow + l2 (cos(q1 + q2), sin(q1 + q2)).

The configuration space is a torus: :func:`arm_world` grids ``[−π, π)²`` with ``n`` nodes per
axis (spacing ``2π/n`` radians) and **periodic axes**, following the library's convention
(world point ``(q1, q2)``; array ``[i_q2, i_q1]``: axis 0 is q2, axis 1 is q1). A node is an
obstacle when either link, a segment thickened by ``link_radius``, touches a workspace obstacle
(discs ``(cx, cy, r)`` and polygons ``(k, 2)``, metres). Self-collision is not modelled. Both
planners accept the periodic world unchanged; paths may wrap through ±π.

Building
--------
:func:`building_world` is a 3-D voxel grid ``[z, y, x]`` (metres, one voxel = ``spacing``) of a
small building: floor slabs every ``floor_height`` voxels, outer walls (the array edge), an
interior wall with a door on each floor, and a stairwell — an opening in every slab above a
staircase whose steps rise one voxel per ``run`` voxels along x — the only way between floors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..world import World

__all__ = [
    "TwoLinkArm",
    "arm_world",
    "arm_collision",
    "segment_distance",
    "Building",
    "building_world",
]


@dataclass(frozen=True)
class TwoLinkArm:
    """A planar arm with two revolute joints.

    Attributes
    ----------
    l1, l2 : float
        Link lengths in metres (> 0).
    base : (float, float)
        Base position (x, y) in metres.
    link_radius : float
        Half-thickness of the links in metres (≥ 0); obstacles are inflated by it.
    """

    l1: float = 1.0
    l2: float = 1.0
    base: tuple[float, float] = (0.0, 0.0)
    link_radius: float = 0.0

    def __post_init__(self) -> None:
        if not (self.l1 > 0 and self.l2 > 0 and np.isfinite(self.l1) and np.isfinite(self.l2)):
            raise ValueError(f"link lengths must be positive; got l1={self.l1!r}, l2={self.l2!r}")
        if not (np.isfinite(self.link_radius) and self.link_radius >= 0):
            raise ValueError(f"link_radius must be >= 0; got {self.link_radius!r}")
        object.__setattr__(self, "base", tuple(float(v) for v in self.base))

    def forward(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Elbow and tip positions ``(..., 2)`` for joint angles ``q (..., 2)`` = (q1, q2)."""
        q = np.asarray(q, dtype=float)
        b = np.asarray(self.base)
        q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
        elbow = b + self.l1 * np.stack([np.cos(q1), np.sin(q1)], axis=-1)
        tip = elbow + self.l2 * np.stack([np.cos(q12), np.sin(q12)], axis=-1)
        return elbow, tip

    def inverse(self, point: ArrayLike) -> NDArray[np.float64]:
        """Both joint solutions ``(2, 2)`` (elbow down, elbow up) that put the tip at ``point``.

        Raises ``ValueError`` if the point is out of reach.
        """
        p = np.asarray(point, dtype=float) - np.asarray(self.base)
        r2 = float(p @ p)
        c2 = (r2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if not -1 - 1e-12 <= c2 <= 1 + 1e-12:
            raise ValueError(
                f"point {tuple(float(v) for v in point)} is out of reach: its distance from the base "
                f"{np.sqrt(r2):g} m is outside [{abs(self.l1 - self.l2):g}, {self.l1 + self.l2:g}]"
            )
        c2 = float(np.clip(c2, -1.0, 1.0))
        out = []
        for s in (1.0, -1.0):
            q2 = s * np.arccos(c2)
            q1 = np.arctan2(p[1], p[0]) - np.arctan2(self.l2 * np.sin(q2), self.l1 + self.l2 * np.cos(q2))
            out.append([_wrap(q1), _wrap(q2)])
        return np.array(out)


def _wrap(a):
    return np.mod(np.asarray(a) + np.pi, 2 * np.pi) - np.pi


def _point_segment(p, a, b):
    ab = b - a
    L2 = np.einsum("...i,...i->...", ab, ab)
    t = np.clip(np.einsum("...i,...i->...", p - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def segment_distance(a0: ArrayLike, a1: ArrayLike, b0: ArrayLike, b1: ArrayLike) -> NDArray[np.float64]:
    """Distance between segments ``[a0, a1]`` and ``[b0, b1]`` (2-D, broadcasting ``(..., 2)``);
    0 where they intersect."""
    a0, a1, b0, b1 = (np.asarray(v, dtype=float) for v in (a0, a1, b0, b1))

    def cross(o, p, q):
        return ((p[..., 0] - o[..., 0]) * (q[..., 1] - o[..., 1])
                - (p[..., 1] - o[..., 1]) * (q[..., 0] - o[..., 0]))

    d1, d2 = cross(b0, b1, a0), cross(b0, b1, a1)
    d3, d4 = cross(a0, a1, b0), cross(a0, a1, b1)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    d = np.minimum.reduce([
        _point_segment(a0, b0, b1), _point_segment(a1, b0, b1),
        _point_segment(b0, a0, a1), _point_segment(b1, a0, a1),
    ])
    return np.where(crossing, 0.0, d)


def _inside_polygon(p, poly):
    """Even–odd rule, p (m, 2), poly (k, 2)."""
    x, y = p[:, 0], p[:, 1]
    inside = np.zeros(p.shape[0], bool)
    k = poly.shape[0]
    for i in range(k):
        (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % k]
        cond = (y0 > y) != (y1 > y)
        xs = x0 + (y - y0) * (x1 - x0) / np.where(y1 != y0, y1 - y0, 1.0)
        inside ^= cond & (x < xs)
    return inside


def _check_obstacles(discs, polygons):
    ds = np.asarray(discs if discs is not None else [], dtype=float).reshape(-1, 3)
    if ds.size and (not np.all(np.isfinite(ds)) or (ds[:, 2] <= 0).any()):
        raise ValueError("discs must be finite (cx, cy, r) triples with r > 0")
    polys = []
    for i, poly in enumerate(polygons or ()):
        pa = np.asarray(poly, dtype=float)
        if pa.ndim != 2 or pa.shape[1] != 2 or pa.shape[0] < 3 or not np.all(np.isfinite(pa)):
            raise ValueError(f"polygon {i} must be a finite (k, 2) array of vertices with k >= 3")
        polys.append(pa)
    return ds, polys


def arm_collision(
    arm: TwoLinkArm,
    q: ArrayLike,
    *,
    discs: ArrayLike | None = None,
    polygons: Sequence[ArrayLike] | None = None,
) -> NDArray[np.bool_]:
    """Whether the arm at configurations ``q (m, 2)`` touches a workspace obstacle, shape (m,)."""
    ds, polys = _check_obstacles(discs, polygons)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    elbow, tip = arm.forward(q)
    base = np.broadcast_to(np.asarray(arm.base), elbow.shape)
    hit = np.zeros(q.shape[0], bool)
    rad = arm.link_radius
    for cx, cy, r in ds:
        c = np.array([cx, cy])
        d = np.minimum(_point_segment(c, base, elbow), _point_segment(c, elbow, tip))
        hit |= d <= r + rad
    for poly in polys:
        k = poly.shape[0]
        for i in range(k):
            e0, e1 = poly[i], poly[(i + 1) % k]
            d = np.minimum(segment_distance(base, elbow, e0, e1), segment_distance(elbow, tip, e0, e1))
            hit |= d <= rad
        hit |= _inside_polygon(base, poly) | _inside_polygon(elbow, poly) | _inside_polygon(tip, poly)
    return hit


def arm_world(
    arm: TwoLinkArm,
    *,
    n: int = 64,
    discs: ArrayLike | None = None,
    polygons: Sequence[ArrayLike] | None = None,
    goal: ArrayLike | None = None,
    goal_tip: ArrayLike | None = None,
    goal_radius: float = 0.0,
) -> World:
    """The arm's configuration space as a periodic :class:`~hjbplan.world.World`.

    Parameters
    ----------
    arm : TwoLinkArm
    n : int
        Nodes per joint axis (spacing 2π/n radians), >= 8.
    discs : array (k, 3), optional
        Workspace discs ``(cx, cy, r)`` in metres.
    polygons : sequence of arrays (k_i, 2), optional
        Workspace polygons (vertices in order, metres).
    goal : array (g, 2), optional
        Goal configurations ``(q1, q2)`` in radians.
    goal_tip : (x, y), optional
        A tip target in metres; both inverse-kinematics solutions become goals.
    goal_radius : float
        Nodes within this many radians (max norm, wrapped) of a goal configuration are goals too.

    Returns
    -------
    World
        Shape ``(n, n)``, axis 0 = q2, axis 1 = q1, origin ``(−π, −π)``, ``periodic=(True, True)``.
        Goal nodes in collision are dropped; ``ValueError`` if no collision-free goal is left.
    """
    n = int(n)
    if n < 8:
        raise ValueError(f"n must be >= 8 nodes per joint; got {n}")
    if goal is None and goal_tip is None:
        raise ValueError("give goal=(q1, q2) configuration(s) or goal_tip=(x, y)")
    sp = 2 * np.pi / n
    ang = -np.pi + sp * np.arange(n)
    Q2, Q1 = np.meshgrid(ang, ang, indexing="ij")  # [i_q2, i_q1]
    q = np.stack([Q1.ravel(), Q2.ravel()], axis=1)
    obstacle = arm_collision(arm, q, discs=discs, polygons=polygons).reshape(n, n)
    targets = []
    if goal is not None:
        g = np.atleast_2d(np.asarray(goal, dtype=float))
        if g.shape[1] != 2 or not np.all(np.isfinite(g)):
            raise ValueError(f"goal must be finite (q1, q2) pairs; got shape {g.shape}")
        targets.append(g)
    if goal_tip is not None:
        targets.append(arm.inverse(goal_tip))
    targets = np.concatenate(targets)
    goal_mask = np.zeros((n, n), bool)
    r = max(float(goal_radius), 0.0)
    for q1, q2 in targets:
        d1 = np.abs(_wrap(Q1 - q1))
        d2 = np.abs(_wrap(Q2 - q2))
        near = np.maximum(d1, d2) <= r
        i2 = int(np.round((_wrap(q2) + np.pi) / sp)) % n
        i1 = int(np.round((_wrap(q1) + np.pi) / sp)) % n
        near[i2, i1] = True
        goal_mask |= near
    goal_mask &= ~obstacle
    if not goal_mask.any():
        raise ValueError("every goal configuration is in collision; move the goal or the obstacles")
    return World(obstacle, goal_mask, spacing=sp, origin=(-np.pi, -np.pi), periodic=(True, True))


@dataclass(frozen=True, eq=False)
class Building:
    """A voxel building (result of :func:`building_world`).

    Attributes
    ----------
    world : World
        3-D, array ``[z, y, x]``; obstacles: slabs, walls, stairs; goal: a room on the top floor.
    start : ndarray (3,)
        A free point ``(x, y, z)`` on the ground floor, metres.
    stairwell : (slice, slice)
        The stairwell's footprint ``(y slice, x slice)`` in node indices.
    floors : int
    floor_height : int
        Voxels per storey (slab included).
    """

    world: World
    start: NDArray[np.float64]
    stairwell: tuple[slice, slice]
    floors: int
    floor_height: int


def building_world(
    *,
    floors: int = 2,
    floor_height: int = 4,
    width: int = 16,
    depth: int = 10,
    spacing: float = 0.5,
) -> Building:
    """A small building of ``floors`` storeys with a stairwell (see the module docs).

    Parameters
    ----------
    floors : int
        Storeys (>= 2).
    floor_height : int
        Voxels per storey including the 1-voxel slab (>= 3).
    width, depth : int
        Voxels along x and y (width >= 12, depth >= 6).
    spacing : float
        Voxel size in metres.
    """
    floors, fh, nx, ny = int(floors), int(floor_height), int(width), int(depth)
    if floors < 2 or fh < 3 or nx < 12 or ny < 6:
        raise ValueError("need floors >= 2, floor_height >= 3, width >= 12 and depth >= 6 voxels")
    nz = floors * fh - 1
    ob = np.zeros((nz, ny, nx), bool)
    run = max(1, (nx // 2 - 2) // (fh - 1))  # voxels along x per step
    sx = slice(nx - 1 - run * fh, nx - 1)     # stairwell along the east wall
    sy = slice(0, 3)
    for k in range(1, floors):
        z = k * fh - 1
        ob[z] = True
        ob[z, sy, sx] = False  # the opening above the stairs
        # the staircase from floor k-1 to floor k rises eastwards under the opening
        base = (k - 1) * fh
        for j in range(fh - 1):
            x0 = sx.start + j * run
            ob[base: base + j + 1, sy, x0: x0 + run] = True
        ob[base: base + fh - 1, sy, sx.stop:] = True
    # an interior wall with a door on every floor (x = nx // 3), the stair side kept open
    for k in range(floors):
        z0, z1 = k * fh, k * fh + fh - 1
        ob[z0:z1, :, nx // 3] = True
        ob[z0:z1, ny // 2: ny // 2 + 2, nx // 3] = False
    goal = np.zeros_like(ob)
    top = (floors - 1) * fh
    goal[top: top + 2, ny - 3: ny - 1, 1:3] = True
    goal &= ~ob
    world = World(ob, goal, spacing=spacing)
    start = np.array([nx - 3, ny - 2, 0], dtype=float) * spacing
    return Building(world=world, start=start, stairwell=(sy, sx), floors=floors, floor_height=fh)
