"""The step loops of the warp, compiled with numba.

One pass per step over each zone's points, with an early exit for points outside the zone:
the arithmetic of the paper's Figure 6 loop, without numpy temporaries. The numpy
implementations in :mod:`app.deform.warp` are the tested references and the fallback when
numba is not installed; the two agree to rounding (tests compare them).
"""

from __future__ import annotations

import math

import numpy as np

from app.deform import falloff

try:
    import numba
except ImportError:  # pragma: no cover - numba is a pinned dependency
    numba = None  # type: ignore[assignment]


def _jit(fn):
    return numba.njit(cache=True, nogil=True)(fn) if numba is not None else fn


def _jit_inline(fn):
    """Helpers of the loops: inlined at compile time (no call or array-view overhead)."""
    return numba.njit(cache=True, nogil=True, inline="always")(fn) if numba is not None else fn


# The falloff formula of :mod:`app.deform.falloff`, compiled into the loops.
_weight_of_t = _jit_inline(falloff.weight_of_t)


@_jit_inline
def _zone_weight(m, kind, dx, dy, dz):
    """Falloff weight of the offset ``(dx, dy, dz)`` from a zone centre (0 outside)."""
    q0 = m[0, 0] * dx + m[0, 1] * dy + m[0, 2] * dz
    q1 = m[1, 0] * dx + m[1, 1] * dy + m[1, 2] * dz
    q2 = m[2, 0] * dx + m[2, 1] * dy + m[2, 2] * dz
    s2 = q0 * q0 + q1 * q1 + q2 * q2
    if s2 >= 1.0:
        return 0.0
    return _weight_of_t(kind, 1.0 - math.sqrt(s2))


@_jit_inline
def _weight_at(metric, falloff, c, z, p):
    """Falloff weight of zone ``z`` (centre ``c[z]`` now) at the point ``p`` (0 outside)."""
    return _zone_weight(metric[z], falloff[z], p[0] - c[z, 0], p[1] - c[z, 1], p[2] - c[z, 2])


@_jit_inline
def _rotated(rx, ry, rz, ax, ay, az, phi):
    """``r`` rotated by ``phi`` about the unit axis ``a`` (Rodrigues)."""
    co = math.cos(phi)
    si = math.sin(phi)
    dot = rx * ax + ry * ay + rz * az
    return (
        rx * co + (ay * rz - az * ry) * si + ax * dot * (1.0 - co),
        ry * co + (az * rx - ax * rz) * si + ay * dot * (1.0 - co),
        rz * co + (ax * ry - ay * rx) * si + az * dot * (1.0 - co),
    )


@_jit_inline
def _add_motion(disp, i, p, z, w, is_arc, pivot, axis, dv_z, dth_z):
    """Add zone ``z``'s displacement of the point ``p`` (3,), weight ``w``, to ``disp[i]``."""
    if is_arc[z]:
        rx, ry, rz = p[0] - pivot[z, 0], p[1] - pivot[z, 1], p[2] - pivot[z, 2]
        nx, ny, nz = _rotated(rx, ry, rz, axis[z, 0], axis[z, 1], axis[z, 2], dth_z * w)
        disp[i, 0] += nx - rx
        disp[i, 1] += ny - ry
        disp[i, 2] += nz - rz
    else:
        disp[i, 0] += w * dv_z[0]
        disp[i, 1] += w * dv_z[1]
        disp[i, 2] += w * dv_z[2]


@_jit_inline
def _advance(c, is_arc, pivot, axis, dv, dth):
    """Every zone centre takes one step: along its line, or along its arc."""
    for z in range(c.shape[0]):
        if is_arc[z]:
            nx, ny, nz = _rotated(
                c[z, 0] - pivot[z, 0],
                c[z, 1] - pivot[z, 1],
                c[z, 2] - pivot[z, 2],
                axis[z, 0],
                axis[z, 1],
                axis[z, 2],
                dth[z],
            )
            c[z, 0] = pivot[z, 0] + nx
            c[z, 1] = pivot[z, 1] + ny
            c[z, 2] = pivot[z, 2] + nz
        else:
            c[z, 0] += dv[z, 0]
            c[z, 1] += dv[z, 1]
            c[z, 2] += dv[z, 2]


def _steps(
    y,
    entry_loc,
    zone_start,
    entry_w,
    centres,
    metric,
    falloff,
    is_arc,
    dv,
    pivot,
    axis,
    dth,
    steps,
    path_len,
):
    """Advance ``y`` (A, 3) through ``steps`` steps in place; add each point's travelled
    distance to ``path_len`` (A,). Zone ``z`` moves the points ``entry_loc[zone_start[z]:
    zone_start[z + 1]]`` with restriction weights ``entry_w``."""
    c = centres.copy()
    disp = np.zeros((y.shape[0], 3))
    for _ in range(steps):
        disp[:, :] = 0.0
        for z in range(c.shape[0]):
            for e in range(zone_start[z], zone_start[z + 1]):
                i = entry_loc[e]
                w = _weight_at(metric, falloff, c, z, y[i]) * entry_w[e]
                if w > 0.0:
                    _add_motion(disp, i, y[i], z, w, is_arc, pivot, axis, dv[z], dth[z])
        for i in range(y.shape[0]):
            a, b, d = disp[i, 0], disp[i, 1], disp[i, 2]
            if a != 0.0 or b != 0.0 or d != 0.0:
                y[i, 0] += a
                y[i, 1] += b
                y[i, 2] += d
                path_len[i] += math.sqrt(a * a + b * b + d * d)
        _advance(c, is_arc, pivot, axis, dv, dth)


def _dense_steps(y, centres, metric, falloff, is_arc, pivot, axis, dv, dth, weights, steps):
    """The warp of every point by every zone over a batch of motions, in place: ``y``
    (B, P, 3), ``dv`` (B, Z, 3) and ``dth`` (B, Z) per step, ``weights`` (Z, P)."""
    n_pts = y.shape[1]
    disp = np.zeros((n_pts, 3))
    for b in range(y.shape[0]):
        c = centres.copy()
        yb = y[b]
        for _ in range(steps):
            disp[:, :] = 0.0
            for z in range(c.shape[0]):
                for i in range(n_pts):
                    w = _weight_at(metric, falloff, c, z, yb[i]) * weights[z, i]
                    if w > 0.0:
                        _add_motion(disp, i, yb[i], z, w, is_arc, pivot, axis, dv[b, z], dth[b, z])
            for i in range(n_pts):
                yb[i, 0] += disp[i, 0]
                yb[i, 1] += disp[i, 1]
                yb[i, 2] += disp[i, 2]
            _advance(c, is_arc, pivot, axis, dv[b], dth[b])


if numba is not None:
    compiled_steps = _jit(_steps)
    compiled_dense_steps = _jit(_dense_steps)
else:  # pragma: no cover
    compiled_steps = compiled_dense_steps = None


def _near_polyline(sorted_pts, order, starts, stops, poly, reach):
    """Indices ``order[j]`` of the points ``sorted_pts[j]``, ``j`` in the ranges
    ``[starts[r], stops[r])``, closer than ``reach`` to the polyline ``poly`` (k, 3)."""
    total = 0
    for r in range(starts.shape[0]):
        total += stops[r] - starts[r]
    out = np.empty(total, dtype=np.int64)
    n = 0
    r2 = reach * reach
    k = poly.shape[0]
    for r in range(starts.shape[0]):
        for j in range(starts[r], stops[r]):
            px, py, pz = sorted_pts[j, 0], sorted_pts[j, 1], sorted_pts[j, 2]
            best = np.inf
            for s in range(max(k - 1, 1)):
                ax, ay, az = poly[s, 0], poly[s, 1], poly[s, 2]
                if k > 1:
                    vx, vy, vz = poly[s + 1, 0] - ax, poly[s + 1, 1] - ay, poly[s + 1, 2] - az
                else:
                    vx = vy = vz = 0.0
                vv = vx * vx + vy * vy + vz * vz
                t = 0.0
                if vv > 0.0:
                    t = ((px - ax) * vx + (py - ay) * vy + (pz - az) * vz) / vv
                    t = min(max(t, 0.0), 1.0)
                dx, dy, dz = px - ax - t * vx, py - ay - t * vy, pz - az - t * vz
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best:
                    best = d2
            if best < r2:
                out[n] = order[j]
                n += 1
    return out[:n]


near_polyline = _jit(_near_polyline)
