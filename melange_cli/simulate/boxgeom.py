"""Contact geometry of oriented boxes (numba): the true-cube contact mode, ``shape = "box"``.

Two boxes touch when no axis separates them.  The separating-axis test over the 15 candidate axes
(3 face normals of each box and the 9 cross products of their edges; Gottschalk et al. 1996,
Ericson 2005 §4.4.1) is exact for boxes; the axis of least penetration gives the contact normal
and the overlap (m).  The contact point is

- face contact: the incident box's vertices below the reference face, each clipped to the face's
  rectangle, averaged with their Hertz forces (depth^1.5) as weights, half the overlap below the
  face; every vertex is a Hertz contact of its own (:func:`hertz_overlap`), and the points'
  dashpots resist rocking and twisting about the contact point (:func:`patch_damping`).  A face
  pressed flat on a face therefore pushes at the centre of its footprint, and a tilted one at its
  deeper side, which gives a flat face its resistance to rocking; a cube on a slope tips over at
  45 degrees;
- edge contact: the midpoint of the closest points of the two edges.

Boxes are given by centre ``c (3)``, axes as the columns of ``R (3, 3)`` (world frame) and half
extents ``e (3)`` (m).  Planes are handled by :func:`box_plane`, with the same depth weighting.
"""

from __future__ import annotations

import math
from pathlib import Path

from numba import njit

from .. import jitcache

_CACHE = jitcache.begin("boxgeom", Path(__file__))

# each vertex (or edge crossing) in contact is a Hertz contact of radius VERTEX_SHARE^2 R: a face flat
# on a face (4 vertices) then has the stiffness of one contact of radius R, a corner a quarter of it
VERTEX_SHARE = 0.25

# an edge axis wins only clearly: it must beat the best face axis by this factor (a common bias
# in box-box collision codes: near-ties between face and edge axes otherwise flicker)
EDGE_BIAS = 0.95


@njit(cache=True, inline="always")
def quat_matrix(q, R):
    """Fill ``R`` with the rotation matrix of the unit quaternion q = (w, x, y, z); the columns are
    the body axes in the world frame."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True, inline="always")
def hertz_overlap(s15, s25):
    """The overlap (m) one Hertz contact of radius R needs to push as hard as the contact's points
    together, each of radius VERTEX_SHARE^2 R: ``(VERTEX_SHARE * sum d^1.5)^(2/3)``; and the factor
    that turns ``8/15 E* sqrt(R)`` into their elastic energy (m^2.5), ``VERTEX_SHARE * sum d^2.5``.

    The points' normal forces, applied at their force-weighted centre, are then exactly the
    gradient of their summed elastic energy: plane contacts conserve energy.
    """
    return (VERTEX_SHARE * s15) ** (2.0 / 3.0), VERTEX_SHARE * s25


@njit(cache=True, inline="always")
def patch_damping(wx, wy, wz, nx, ny, nz, l2, cn, ct):
    """Torque (N m) of the dashpots of a contact's points against the relative angular velocity
    ``w`` (rad/s) of the body: rocking (w normal to n) with the normal dashpot ``cn`` (N s/m) over the
    points' second moment about each in-plane axis, ``l2 / 2``, and twisting (w along n) with the
    tangential dashpot ``ct`` over the polar moment ``l2`` (m^2).  A single point (l2 = 0) has none."""
    wn = wx * nx + wy * ny + wz * nz
    cr = 0.5 * cn * l2
    tw = ct * l2 * wn
    return (
        -cr * (wx - wn * nx) - tw * nx,
        -cr * (wy - wn * ny) - tw * ny,
        -cr * (wz - wn * nz) - tw * nz,
    )


@njit(cache=True, inline="always")
def _vertex(c, R, e, v):
    """Vertex ``v`` (0-7; bits = signs along the three axes) of box (c, R, e), world frame (m)."""
    s0 = e[0] if (v & 1) else -e[0]
    s1 = e[1] if (v & 2) else -e[1]
    s2 = e[2] if (v & 4) else -e[2]
    return (
        c[0] + s0 * R[0, 0] + s1 * R[0, 1] + s2 * R[0, 2],
        c[1] + s0 * R[1, 0] + s1 * R[1, 1] + s2 * R[1, 2],
        c[2] + s0 * R[2, 0] + s1 * R[2, 1] + s2 * R[2, 2],
    )


@njit(cache=True, inline="always")
def _face_point(cr, Rr, er, k, sgn, ci, Ri, ei, delta):
    """Contact point of a face contact: reference box (cr, Rr, er), its face ``k`` on side ``sgn``;
    incident box (ci, Ri, ei).  The point lies half the overlap inside the reference face, midway
    to the incident box's deepest vertex."""
    nx = sgn * Rr[0, k]
    ny = sgn * Rr[1, k]
    nz = sgn * Rr[2, k]
    m1 = (k + 1) % 3
    m2 = (k + 2) % 3
    wsum = e25 = t1 = t2 = q2 = 0.0
    for v in range(8):
        vx, vy, vz = _vertex(ci, Ri, ei, v)
        ux = vx - cr[0]  # relative to the reference centre
        uy = vy - cr[1]
        uz = vz - cr[2]
        d = er[k] - (ux * nx + uy * ny + uz * nz)  # depth below the reference face
        if d > 0.0:
            # its position on the face, clipped to the face's rectangle
            a1 = ux * Rr[0, m1] + uy * Rr[1, m1] + uz * Rr[2, m1]
            a2 = ux * Rr[0, m2] + uy * Rr[1, m2] + uz * Rr[2, m2]
            w = d * math.sqrt(d)  # the vertex's Hertz force, ~ d^1.5
            wsum += w
            e25 += w * d
            a1 = min(max(a1, -er[m1]), er[m1])
            a2 = min(max(a2, -er[m2]), er[m2])
            t1 += w * a1
            t2 += w * a2
            q2 += w * (a1 * a1 + a2 * a2)
    l2 = 0.0
    if wsum > 0.0:
        t1 /= wsum
        t2 /= wsum
        l2 = max(q2 / wsum - t1 * t1 - t2 * t2, 0.0)
    px = cr[0] + nx * er[k] + t1 * Rr[0, m1] + t2 * Rr[0, m2]
    py = cr[1] + ny * er[k] + t1 * Rr[1, m1] + t2 * Rr[1, m2]
    pz = cr[2] + nz * er[k] + t1 * Rr[2, m1] + t2 * Rr[2, m2]
    h = 0.5 * delta
    return px - h * nx, py - h * ny, pz - h * nz, wsum, e25, l2


@njit(cache=True, inline="always")
def _support_edge(c, R, e, k, nx, ny, nz, sgn):
    """Centre of the edge parallel to axis ``k`` that lies furthest along ``sgn * n``."""
    px, py, pz = c[0], c[1], c[2]
    for m in range(3):
        if m == k:
            continue
        d = R[0, m] * nx + R[1, m] * ny + R[2, m] * nz
        s = e[m] if d * sgn > 0.0 else -e[m]
        px += s * R[0, m]
        py += s * R[1, m]
        pz += s * R[2, m]
    return px, py, pz


@njit(cache=True, inline="always")
def _segments_midpoint(p1x, p1y, p1z, d1x, d1y, d1z, h1, p2x, p2y, p2z, d2x, d2y, d2z, h2):
    """Midpoint of the closest points of segments p1 + s d1 (|s| <= h1) and p2 + t d2 (|t| <= h2);
    d1, d2 unit vectors (Ericson 2005, ClosestPtSegmentSegment, centred form)."""
    rx = p1x - p2x
    ry = p1y - p2y
    rz = p1z - p2z
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = d2x * rx + d2y * ry + d2z * rz
    den = 1.0 - b * b
    s = (b * f - c) / den if den > 1e-12 else 0.0
    s = min(max(s, -h1), h1)
    t = b * s + f
    if t < -h2 or t > h2:
        t = min(max(t, -h2), h2)
        s = min(max(b * t - c, -h1), h1)
    return (
        0.5 * (p1x + s * d1x + p2x + t * d2x),
        0.5 * (p1y + s * d1y + p2y + t * d2y),
        0.5 * (p1z + s * d1z + p2z + t * d2z),
    )


def _box_box(ca, Ra, ea, cb, Rb, eb):
    """Contact of box a and box b.

    Returns ``(touch, nx, ny, nz, delta, px, py, pz, s15, s25, l2)``: whether they overlap, the unit
    normal from a towards b, the overlap (m, the least penetration over the 15 separating axes), the
    contact point (m), the sums of depth^1.5 and depth^2.5 over the contact's points (the vertices
    below the reference face, or the crossing of two edges; see :func:`hertz_overlap`), and the
    points' force-weighted mean squared distance from the contact point (m^2; 0 for one point).
    """
    tx = cb[0] - ca[0]
    ty = cb[1] - ca[1]
    tz = cb[2] - ca[2]
    # C[k, l] = a_k . b_l, T = t in a's frame
    C00 = Ra[0, 0] * Rb[0, 0] + Ra[1, 0] * Rb[1, 0] + Ra[2, 0] * Rb[2, 0]
    C01 = Ra[0, 0] * Rb[0, 1] + Ra[1, 0] * Rb[1, 1] + Ra[2, 0] * Rb[2, 1]
    C02 = Ra[0, 0] * Rb[0, 2] + Ra[1, 0] * Rb[1, 2] + Ra[2, 0] * Rb[2, 2]
    C10 = Ra[0, 1] * Rb[0, 0] + Ra[1, 1] * Rb[1, 0] + Ra[2, 1] * Rb[2, 0]
    C11 = Ra[0, 1] * Rb[0, 1] + Ra[1, 1] * Rb[1, 1] + Ra[2, 1] * Rb[2, 1]
    C12 = Ra[0, 1] * Rb[0, 2] + Ra[1, 1] * Rb[1, 2] + Ra[2, 1] * Rb[2, 2]
    C20 = Ra[0, 2] * Rb[0, 0] + Ra[1, 2] * Rb[1, 0] + Ra[2, 2] * Rb[2, 0]
    C21 = Ra[0, 2] * Rb[0, 1] + Ra[1, 2] * Rb[1, 1] + Ra[2, 2] * Rb[2, 1]
    C22 = Ra[0, 2] * Rb[0, 2] + Ra[1, 2] * Rb[1, 2] + Ra[2, 2] * Rb[2, 2]
    C = ((C00, C01, C02), (C10, C11, C12), (C20, C21, C22))
    eps = 1e-12
    A = (
        (abs(C00) + eps, abs(C01) + eps, abs(C02) + eps),
        (abs(C10) + eps, abs(C11) + eps, abs(C12) + eps),
        (abs(C20) + eps, abs(C21) + eps, abs(C22) + eps),
    )
    T = (
        tx * Ra[0, 0] + ty * Ra[1, 0] + tz * Ra[2, 0],
        tx * Ra[0, 1] + ty * Ra[1, 1] + tz * Ra[2, 1],
        tx * Ra[0, 2] + ty * Ra[1, 2] + tz * Ra[2, 2],
    )
    best = 1e300
    kind = -1  # 0 face of a, 1 face of b, 2 edge pair
    ax_k = 0
    ax_l = 0
    sgn = 1.0
    vol_a = ea[0] * ea[1] * ea[2]
    vol_b = eb[0] * eb[1] * eb[2]
    for k in range(3):
        rb = eb[0] * A[k][0] + eb[1] * A[k][1] + eb[2] * A[k][2]
        pen = ea[k] + rb - abs(T[k])
        if pen < 0.0:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if pen < best:
            best = pen
            kind = 0
            ax_k = k
            sgn = 1.0 if T[k] >= 0.0 else -1.0
    for m in range(3):
        ra = ea[0] * A[0][m] + ea[1] * A[1][m] + ea[2] * A[2][m]
        tb = T[0] * C[0][m] + T[1] * C[1][m] + T[2] * C[2][m]
        pen = ra + eb[m] - abs(tb)
        if pen < 0.0:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        # near-ties: the larger box gives the reference face (the smaller one's vertices lie on it)
        if pen < best * (1.0 - 1e-9) or (pen <= best * (1.0 + 1e-9) and vol_b > vol_a):
            best = pen
            kind = 1
            ax_k = m
            sgn = 1.0 if tb >= 0.0 else -1.0
    face_best = best
    for k in range(3):
        k1 = (k + 1) % 3
        k2 = (k + 2) % 3
        for m in range(3):
            n2 = 1.0 - C[k][m] * C[k][m]
            if n2 < 1e-6:  # (nearly) parallel edges: the face axes cover it
                continue
            m1 = (m + 1) % 3
            m2 = (m + 2) % 3
            ra = ea[k1] * A[k2][m] + ea[k2] * A[k1][m]
            rb = eb[m1] * A[k][m2] + eb[m2] * A[k][m1]
            s = T[k2] * C[k1][m] - T[k1] * C[k2][m]
            inv = 1.0 / math.sqrt(n2)
            pen = (ra + rb - abs(s)) * inv
            if pen < 0.0:
                return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            if pen < EDGE_BIAS * face_best and pen < best:
                best = pen
                kind = 2
                ax_k = k
                ax_l = m
                sgn = 1.0 if s >= 0.0 else -1.0
    delta = best
    if kind == 0:
        nx = sgn * Ra[0, ax_k]
        ny = sgn * Ra[1, ax_k]
        nz = sgn * Ra[2, ax_k]
        px, py, pz, s15, s25, l2 = _face_point(ca, Ra, ea, ax_k, sgn, cb, Rb, eb, delta)
    elif kind == 1:
        nx = sgn * Rb[0, ax_k]
        ny = sgn * Rb[1, ax_k]
        nz = sgn * Rb[2, ax_k]
        # b's reference face looks at a: its outward normal is -n
        px, py, pz, s15, s25, l2 = _face_point(cb, Rb, eb, ax_k, -sgn, ca, Ra, ea, delta)
    else:
        # n = a_k x b_l (world), oriented from a to b
        axx, axy, axz = Ra[0, ax_k], Ra[1, ax_k], Ra[2, ax_k]
        bxx, bxy, bxz = Rb[0, ax_l], Rb[1, ax_l], Rb[2, ax_l]
        nx = axy * bxz - axz * bxy
        ny = axz * bxx - axx * bxz
        nz = axx * bxy - axy * bxx
        inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        d = (nx * tx + ny * ty + nz * tz) * inv
        f = inv if d >= 0.0 else -inv
        nx *= f
        ny *= f
        nz *= f
        pax, pay, paz = _support_edge(ca, Ra, ea, ax_k, nx, ny, nz, 1.0)
        pbx, pby, pbz = _support_edge(cb, Rb, eb, ax_l, nx, ny, nz, -1.0)
        px, py, pz = _segments_midpoint(
            pax, pay, paz, axx, axy, axz, ea[ax_k], pbx, pby, pbz, bxx, bxy, bxz, eb[ax_l]
        )
        s15 = delta * math.sqrt(delta)  # edges crossing: one point, like a vertex
        s25 = s15 * delta
        l2 = 0.0
    return True, nx, ny, nz, delta, px, py, pz, s15, s25, l2


# the same function twice: called (bulges, inside the parallel body loop, where numba's parfor pass
# cannot take it inlined) and inlined into the serial loop over a chunk of pairs, where inlining
# spares the call's array views (measured 1.3-2x on the pair loop)
box_box = njit(cache=True)(_box_box)
box_box_inline = njit(cache=True, inline="always")(_box_box)


@njit(cache=True, inline="always")
def box_plane(c, R, e, nx, ny, nz, offset):
    """Contact of a box with the half-space ``x . n > offset`` (``n`` points into the wall).

    Returns ``(delta, px, py, pz, s15, s25, l2)``: the overlap (m, depth of the deepest vertex; <= 0
    = apart), the contact point (the vertices beyond the plane averaged with their Hertz forces,
    depth^1.5, as weights, on the plane and half the overlap into the wall), the sums of depth^1.5
    and depth^2.5 over those vertices, and their force-weighted mean squared distance from the
    point (m^2).
    """
    ext = e[0] * abs(R[0, 0] * nx + R[1, 0] * ny + R[2, 0] * nz)
    ext += e[1] * abs(R[0, 1] * nx + R[1, 1] * ny + R[2, 1] * nz)
    ext += e[2] * abs(R[0, 2] * nx + R[1, 2] * ny + R[2, 2] * nz)
    delta = c[0] * nx + c[1] * ny + c[2] * nz + ext - offset
    if delta <= 0.0:
        return delta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    wsum = e25 = r2 = ax = ay = az = 0.0
    for v in range(8):
        vx, vy, vz = _vertex(c, R, e, v)
        d = vx * nx + vy * ny + vz * nz - offset
        if d > 0.0:
            w = d * math.sqrt(d)
            wsum += w
            e25 += w * d
            ax += w * vx
            ay += w * vy
            az += w * vz
            r2 += w * (vx * vx + vy * vy + vz * vz)
    ax /= wsum
    ay /= wsum
    az /= wsum
    # in-plane spread of the points (the depth differences along n are negligible next to it)
    l2 = max(r2 / wsum - ax * ax - ay * ay - az * az, 0.0)
    back = ax * nx + ay * ny + az * nz - offset - 0.5 * delta  # onto the plane, then delta/2 in
    return delta, ax - back * nx, ay - back * ny, az - back * nz, wsum, e25, l2


jitcache.end(_CACHE)
