"""Vehicle footprint, static convex obstacles and the collision test (semantics §10).

The footprint is a rectangle in the body frame of the reference point (the kinematic bicycle's rear axle):
``x`` from ``-rear`` to ``front`` along the heading, ``y`` from ``-width/2`` to ``width/2``. An obstacle is a convex
polygon; a non-convex one is given as a union of convex parts. Footprint and part collide when no separating axis
exists (separating-axis theorem: for two convex polygons the candidate axes are the edge normals of both);
touching (a gap of exactly 0) is a collision. A bounding-circle test skips parts that are far away.

Between two steps the body moves along the straight interpolation of ``(x, y, psi)``; the kernel tests ``m``
poses on it, ``m = ceil(d / SUBSTEP)`` with ``d`` the largest corner displacement of the step, so that no body
point moves more than about ``SUBSTEP`` between two tested poses: a wall thicker than ``SUBSTEP`` cannot be passed
between two tests (semantics §10).

The ``*_kernel`` style functions below use scalars, arrays and ``math`` only: :mod:`tshc.engine.codegen` copies
their source into the generated numba kernel, the plain-Python reference calls them as they are.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: largest movement of any body point between two tested poses (m); walls thicker than this cannot be tunnelled
SUBSTEP = 0.05


# ------------------------------------------------------------------------------------------- kernel functions
def body_corners(x, y, psi, front, rear, hw, out):
    """The footprint's corners at pose ``(x, y, psi)``, counter-clockwise, into ``out`` [4, 2]."""
    s, c = math.sin(psi), math.cos(psi)
    out[0, 0] = x + c * front - s * (-hw)
    out[0, 1] = y + s * front + c * (-hw)
    out[1, 0] = x + c * front - s * hw
    out[1, 1] = y + s * front + c * hw
    out[2, 0] = x + c * (-rear) - s * hw
    out[2, 1] = y + s * (-rear) + c * hw
    out[3, 0] = x + c * (-rear) - s * (-hw)
    out[3, 1] = y + s * (-rear) + c * (-hw)


def sat_overlap(a, na, b, nb):
    """Whether convex polygons ``a`` [na, 2] and ``b`` [nb, 2] (either orientation) overlap or touch: no edge
    normal of either separates them with a positive gap."""
    for which in range(2):
        p, n_p = (a, na) if which == 0 else (b, nb)
        for i in range(n_p):
            i2 = i + 1 if i + 1 < n_p else 0
            ax = -(p[i2, 1] - p[i, 1])
            ay = p[i2, 0] - p[i, 0]
            amin = math.inf
            amax = -math.inf
            for q in range(na):
                d = a[q, 0] * ax + a[q, 1] * ay
                amin = min(amin, d)
                amax = max(amax, d)
            bmin = math.inf
            bmax = -math.inf
            for q in range(nb):
                d = b[q, 0] * ax + b[q, 1] * ay
                bmin = min(bmin, d)
                bmax = max(bmax, d)
            if amax < bmin or bmax < amin:
                return False
    return True


def pose_hits(x, y, psi, k, ov, on, oc, npo, body, corners):
    """Whether the footprint at pose ``(x, y, psi)`` touches any convex part of task ``k``'s obstacles.

    ``ov`` [T, P, K, 2] vertices, ``on`` [T, P] vertex counts, ``oc`` [T, P, 3] bounding circles (cx, cy, r),
    ``npo`` [T] parts per task, ``body`` = (front, rear, half width, ...), ``corners`` [4, 2] scratch."""
    front, rear, hw = body[0], body[1], body[2]
    cxo = 0.5 * (front - rear)
    rb = math.sqrt((0.5 * (front + rear)) ** 2 + hw * hw)
    bx = x + math.cos(psi) * cxo
    by = y + math.sin(psi) * cxo
    body_corners(x, y, psi, front, rear, hw, corners)
    for q in range(npo[k]):
        dx = bx - oc[k, q, 0]
        dy = by - oc[k, q, 1]
        rr = rb + oc[k, q, 2]
        if dx * dx + dy * dy > rr * rr:
            continue
        if sat_overlap(corners, 4, ov[k, q], on[k, q]):
            return True
    return False


def car_gap(x, y, c, s, front, rear, hw, poly, nb, enough):
    """The largest gap (m) between the footprint at pose ``(x, y)``, heading ``(cos, sin) = (c, s)``, and the convex
    polygon ``poly`` [nb, 2] along a unit edge normal of either (separating-axis theorem): > 0 when they are apart,
    and then a lower bound on their distance; <= 0 when they overlap or touch. The search stops at the first axis
    with a gap above ``enough``.

    The footprint is projected analytically (its centre +- the half extents), so an axis costs the polygon's
    vertices only."""
    hl = 0.5 * (front + rear)
    co = 0.5 * (front - rear)
    cx = x + c * co
    cy = y + s * co
    best = -math.inf
    # the footprint's own axes: the heading (half extent hl) and its normal (half extent hw), unit vectors
    for which in range(2):
        ux, uy, ext = (c, s, hl) if which == 0 else (-s, c, hw)
        cc = cx * ux + cy * uy
        pmin = math.inf
        pmax = -math.inf
        for q in range(nb):
            d = poly[q, 0] * ux + poly[q, 1] * uy
            pmin = min(pmin, d)
            pmax = max(pmax, d)
        best = max(best, max(pmin - (cc + ext), (cc - ext) - pmax))
        if best > enough:
            return best
    for i in range(nb):
        i2 = i + 1 if i + 1 < nb else 0
        ax = -(poly[i2, 1] - poly[i, 1])
        ay = poly[i2, 0] - poly[i, 0]
        cc = cx * ax + cy * ay
        ext = hl * abs(c * ax + s * ay) + hw * abs(c * ay - s * ax)
        pmin = math.inf
        pmax = -math.inf
        for q in range(nb):
            d = poly[q, 0] * ax + poly[q, 1] * ay
            pmin = min(pmin, d)
            pmax = max(pmax, d)
        gap = max(pmin - (cc + ext), (cc - ext) - pmax)
        if gap > 0.0:
            best = max(best, gap / math.sqrt(ax * ax + ay * ay))
            if best > enough:
                return best
    return best


def sweep_hits(x0, y0, p0, x1, y1, p1, k, ov, on, oc, npo, body, corners):
    """Whether the body touches an obstacle of task ``k`` on the step from pose 0 to pose 1 (module doc): the
    poses ``s = i/m``, i = 1..m, of the straight interpolation are tested (pose 0 was tested the step before).

    No body point moves farther than ``move / m`` from one tested pose to the next (``move = |dxy| + r_c |dpsi|``,
    ``r_c`` the farthest corner from the reference point). So where the footprint is a gap ``g`` (:func:`car_gap`)
    clear of a part, the next ``g m / move`` poses cannot touch it: they are skipped, and a part more than ``move``
    clear at pose 0 is skipped for the whole step. The result is that of testing every pose; the skips save the
    tests that cannot hit. ``corners`` is unused scratch, kept for the kernels' call signature."""
    if npo[k] == 0:
        return False
    front, rear, hw, dsub = body[0], body[1], body[2], body[3]
    s0, c0 = math.sin(p0), math.cos(p0)
    s1, c1 = math.sin(p1), math.cos(p1)
    d = 0.0
    for ci in range(4):
        lx = front if ci < 2 else -rear
        ly = hw if (ci == 0 or ci == 3) else -hw
        ex = (x1 + c1 * lx - s1 * ly) - (x0 + c0 * lx - s0 * ly)
        ey = (y1 + s1 * lx + c1 * ly) - (y0 + s0 * lx + c0 * ly)
        d = max(d, math.sqrt(ex * ex + ey * ey))
    # nothing within reach of the whole step: the body's circle moves at most d (+ the arc of its centre offset)
    cxo = 0.5 * (front - rear)
    rb = math.sqrt((0.5 * (front + rear)) ** 2 + hw * hw)
    bx = x0 + c0 * cxo
    by = y0 + s0 * cxo
    reach = rb + d + abs(cxo) * abs(p1 - p0)
    rc = math.sqrt(max(front, rear) ** 2 + hw * hw)
    # + 1 mm of slack, far above the float32 rounding of the poses
    move = math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2) + rc * abs(p1 - p0) + 1e-3
    m = max(1, int(math.ceil(d / dsub)))
    per = move / m  # the most any body point moves between two tested poses
    for q in range(npo[k]):
        dx = bx - oc[k, q, 0]
        dy = by - oc[k, q, 1]
        rr = reach + oc[k, q, 2]
        if dx * dx + dy * dy > rr * rr:
            continue
        poly, nb = ov[k, q], on[k, q]
        g = car_gap(x0, y0, c0, s0, front, rear, hw, poly, nb, move)
        i = max(1, int(math.ceil(g / per)))  # pose 0 is clear (tested the step before): g > 0
        while i <= m:
            s = i / m
            ps = p0 + s * (p1 - p0)
            g = car_gap(
                x0 + s * (x1 - x0), y0 + s * (y1 - y0), math.cos(ps), math.sin(ps), front, rear, hw, poly, nb, move
            )
            if g <= 0.0:
                return True
            i += max(1, int(math.ceil(g / per)))
    return False


def point_segment_dist(px, py, ax, ay, bx, by):
    """Euclidean distance from point p to segment ab."""
    ux, uy = bx - ax, by - ay
    ll = ux * ux + uy * uy
    t = 0.0 if ll == 0.0 else ((px - ax) * ux + (py - ay) * uy) / ll
    t = min(1.0, max(0.0, t))
    dx, dy = px - (ax + t * ux), py - (ay + t * uy)
    return math.sqrt(dx * dx + dy * dy)


def polygon_distance(a, na, b, nb):
    """Distance between convex polygons (0 when they overlap or touch): for disjoint convex polygons the nearest
    points lie on a vertex of one and an edge of the other."""
    if sat_overlap(a, na, b, nb):
        return 0.0
    best = math.inf
    for which in range(2):
        p, n_p, e, n_e = (a, na, b, nb) if which == 0 else (b, nb, a, na)
        for i in range(n_p):
            for j in range(n_e):
                j2 = j + 1 if j + 1 < n_e else 0
                best = min(best, point_segment_dist(p[i, 0], p[i, 1], e[j, 0], e[j, 1], e[j2, 0], e[j2, 1]))
    return best


def pose_clearance(x, y, psi, k, ov, on, npo, body, corners):
    """Smallest distance from the footprint at this pose to any obstacle part of task ``k`` (inf without any)."""
    body_corners(x, y, psi, body[0], body[1], body[2], corners)
    best = math.inf
    for q in range(npo[k]):
        best = min(best, polygon_distance(corners, 4, ov[k, q], on[k, q]))
    return best


#: the functions the generated kernel inlines, in dependency order
KERNEL_FUNCTIONS = (body_corners, sat_overlap, pose_hits, car_gap, sweep_hits)


# ------------------------------------------------------------------------------------------- Python side
@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: a union of convex polygons (each a tuple of (x, y) vertices, counter-clockwise)."""

    parts: tuple[tuple[tuple[float, float], ...], ...]
    name: str = ""

    def to_dict(self) -> dict:
        d: dict = {"parts": [[[x, y] for x, y in p] + [[p[0][0], p[0][1]]] for p in self.parts]}
        if self.name:
            d["name"] = self.name
        return d


def check_polygon(pts, where: str) -> tuple[tuple[float, float], ...]:
    """A closed ring ``[[x, y], ..., [x0, y0]]`` -> its distinct vertices counter-clockwise; refuses rings that are
    not closed, have fewer than 3 distinct points, are not finite, have zero area or are not convex."""
    try:
        ring = [(float(p[0]), float(p[1])) for p in pts]
        if any(len(p) != 2 for p in pts):
            raise TypeError
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"{where}: must be a list of [x, y] points (m)") from None
    if not all(math.isfinite(v) for p in ring for v in p):
        raise ValueError(f"{where}: points must be finite numbers")
    if len(ring) < 2 or ring[0] != ring[-1]:
        raise ValueError(f"{where}: the polygon is not closed; repeat the first point {list(ring[:1])} at the end")
    v = ring[:-1]
    if len(v) < 3:
        raise ValueError(f"{where}: a polygon needs at least 3 distinct points, got {len(v)}")
    n = len(v)
    area2 = sum(v[i][0] * v[(i + 1) % n][1] - v[(i + 1) % n][0] * v[i][1] for i in range(n))
    if abs(area2) <= 1e-12:
        raise ValueError(f"{where}: the polygon has zero area")
    if area2 < 0:
        v = v[::-1]
    for i in range(n):
        (ax, ay), (bx, by), (cx, cy) = v[i], v[(i + 1) % n], v[(i + 2) % n]
        cross = (bx - ax) * (cy - by) - (by - ay) * (cx - bx)
        if cross <= 0:
            raise ValueError(
                f"{where}: the polygon is not convex (or has a repeated or collinear point) at vertex {(bx, by)}; "
                "give a non-convex obstacle as a union of convex parts"
            )
    return tuple(v)


def obstacle_from(d, where: str) -> Obstacle:
    """An :class:`Obstacle` from its file form: ``{"name": ..., "parts": [ring, ...]}`` or ``{"polygon": ring}``
    (a ring: closed list of [x, y] points)."""
    if isinstance(d, Obstacle):
        return d
    if not isinstance(d, dict):
        raise ValueError(f"{where}: must be an object with 'polygon' (a closed ring) or 'parts' (a list of rings)")
    unknown = set(d) - {"name", "polygon", "parts"}
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: name, polygon, parts")
    name = str(d.get("name", ""))
    label = f"{where} ({name})" if name else where
    if ("polygon" in d) == ("parts" in d):
        raise ValueError(f"{label}: give exactly one of 'polygon' or 'parts'")
    rings = [d["polygon"]] if "polygon" in d else d["parts"]
    if not isinstance(rings, list) or not rings:
        raise ValueError(f"{label}.parts: must be a non-empty list of closed rings")
    key = "polygon" if "polygon" in d else "parts"
    parts = tuple(
        check_polygon(r, f"{label}.{key}" if key == "polygon" else f"{label}.parts[{i}]") for i, r in enumerate(rings)
    )
    return Obstacle(parts=parts, name=name)


def box(x0: float, x1: float, y0: float, y1: float, name: str = "") -> Obstacle:
    """An axis-aligned rectangle obstacle."""
    return Obstacle(parts=(((x0, y0), (x1, y0), (x1, y1), (x0, y1)),), name=name)


def wall(x0: float, x1: float, y0: float, y1: float, name: str = "", piece: float = 2.0) -> Obstacle:
    """An axis-aligned rectangle as a union of pieces at most ``piece`` m long along its longer side: the same
    region as :func:`box`, but each piece has a small bounding circle, so the collision pre-check skips the pieces
    out of the body's reach. That pays in scenes much larger than the car; in the parking scenes every piece's own
    circle test costs more than the separating-axis tests it saves (benchmarks/bench_obstacles.py)."""
    if not piece > 0:
        raise ValueError(f"piece: {piece} must be > 0 m")
    along_x = (x1 - x0) >= (y1 - y0)
    lo, hi = (x0, x1) if along_x else (y0, y1)
    n = max(1, math.ceil((hi - lo) / piece - 1e-9))
    cuts = [lo + (hi - lo) * i / n for i in range(n + 1)]
    parts = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        ax0, ax1, ay0, ay1 = (a, b, y0, y1) if along_x else (x0, x1, a, b)
        parts.append(((ax0, ay0), (ax1, ay0), (ax1, ay1), (ax0, ay1)))
    return Obstacle(parts=tuple(parts), name=name)


def rotated_box(cx: float, cy: float, length: float, width: float, psi: float, name: str = "") -> Obstacle:
    """A rectangle of ``length`` x ``width`` centred at (cx, cy), its length along heading ``psi``."""
    s, c = math.sin(psi), math.cos(psi)
    pts = []
    for lx, ly in ((0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5)):
        ax, ay = lx * length, ly * width
        pts.append((cx + c * ax - s * ay, cy + s * ax + c * ay))
    return Obstacle(parts=(tuple(pts),), name=name)


def pack_obstacles(per_task: Sequence[Sequence[Obstacle]]) -> tuple[np.ndarray, ...]:
    """Kernel arrays ``(ov [T, P, K, 2], on [T, P], oc [T, P, 3], npo [T])`` of every task's convex parts
    (P, K at least 1, so that the arrays are never empty)."""
    parts = [[p for ob in obs for p in ob.parts] for obs in per_task]
    T = len(parts)
    P = max(1, max((len(p) for p in parts), default=0))
    K = max(3, max((len(v) for p in parts for v in p), default=0))
    ov = np.zeros((T, P, K, 2))
    on = np.zeros((T, P), dtype=np.int64)
    oc = np.zeros((T, P, 3))
    npo = np.array([len(p) for p in parts], dtype=np.int64)
    for k, ps in enumerate(parts):
        for q, v in enumerate(ps):
            a = np.array(v, dtype=np.float64)
            ov[k, q, : len(v)] = a
            on[k, q] = len(v)
            c = a.mean(axis=0)
            oc[k, q] = (c[0], c[1], float(np.sqrt(((a - c) ** 2).sum(axis=1)).max()))
    return ov, on, oc, npo


def body_array(params) -> np.ndarray:
    """``(front, rear, half width, SUBSTEP)`` of a parameter record with ``body_front/body_rear/body_width``."""
    return np.array([params.body_front, params.body_rear, 0.5 * params.body_width, SUBSTEP], dtype=np.float64)


def touching(params, obstacles: Sequence[Obstacle], x: float, y: float, psi: float) -> int | None:
    """The index of the first obstacle the footprint of ``params`` touches at the pose, ``None`` when clear
    (:func:`pose_hits`, outside the kernel: start-pose checks)."""
    body, corners = body_array(params), np.zeros((4, 2))
    for i, ob in enumerate(obstacles):
        ov, on, oc, npo = pack_obstacles([[ob]])
        if pose_hits(x, y, psi, 0, ov, on, oc, npo, body, corners):
            return i
    return None


def footprint_polygon(x: float, y: float, psi: float, params) -> np.ndarray:
    """The footprint's four corners [4, 2] at a pose (for plots and checks)."""
    out = np.zeros((4, 2))
    body_corners(x, y, psi, params.body_front, params.body_rear, 0.5 * params.body_width, out)
    return out


def states_clearance(poses, k, ov, on, npo, body, corners):
    """Smallest footprint-obstacle distance over the poses ``poses`` [n, 3] (x, y, psi) of task ``k``."""
    best = math.inf
    for i in range(poses.shape[0]):
        best = min(best, pose_clearance(poses[i, 0], poses[i, 1], poses[i, 2], k, ov, on, npo, body, corners))
    return best


_JIT: dict = {}


def jitted() -> dict:
    """numba-compiled versions of the functions above (one namespace, compiled on first use): name -> function."""
    if not _JIT:
        import inspect

        from numba import njit

        ns: dict = {"math": math, "njit": njit}
        fns = (*KERNEL_FUNCTIONS, point_segment_dist, polygon_distance, pose_clearance, states_clearance)
        src = "".join("\n@njit(cache=False, nogil=True)\n" + inspect.getsource(f) for f in fns)
        exec(compile(src, "<tshc.problem.geometry jitted>", "exec"), ns)
        _JIT.update({f.__name__: ns[f.__name__] for f in fns})
    return _JIT


def trajectory_clearance(states: np.ndarray, k: int, packed: tuple[np.ndarray, ...], body: np.ndarray) -> float:
    """Smallest footprint-obstacle distance over the poses ``states[:, 0:3]`` (x, y, psi) of task ``k`` (the
    certificate's per-task ``clearance``, semantics §10)."""
    ov, on, _, npo = packed
    poses = np.ascontiguousarray(np.asarray(states, dtype=np.float64)[:, 0:3])
    return float(jitted()["states_clearance"](poses, k, ov, on, npo, body, np.zeros((4, 2))))
