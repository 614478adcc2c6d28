"""Geometry kernels of the buzz-wire world: quaternions, the wire curve, ring-wire distance.

Frames: everything is in the ``base`` frame (x along the wire from start to end, y the depth
axis away from the operator, z up), metres. Quaternions are ``(x, y, z, w)``. The loop (ring)
is a torus: a circle of radius ``R`` (its centre line) swept by a tube of radius ``a``; its
normal is the tool z axis. The wire is a tube of radius ``r_w`` around a curve, represented by
dense samples (``sample_spacing_m``, default 1 mm) with their arc length.

The hot kernels are numba-compiled (``cache=True``) and work on an arc-length window of wire
samples around the loop, so a query costs O(window) instead of O(wire).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from studytool.types import FloatArray


@njit(cache=True)
def circle_point_distance(
    cx: float, cy: float, cz: float, nx: float, ny: float, nz: float, radius: float,
    px: float, py: float, pz: float,
) -> float:  # fmt: skip
    """Closed-form distance (m) from point p to the circle (centre c, unit normal n, radius R).

    With v = p - c, h = v.n (height above the circle's plane) and rho = |v - h n| (radial
    distance in the plane), the nearest circle point is at radius R in the direction of the
    in-plane part of v, so the distance is sqrt((rho - R)^2 + h^2).
    """
    vx = px - cx
    vy = py - cy
    vz = pz - cz
    h = vx * nx + vy * ny + vz * nz
    wx = vx - h * nx
    wy = vy - h * ny
    wz = vz - h * nz
    rho = math.sqrt(wx * wx + wy * wy + wz * wz)
    return math.sqrt((rho - radius) ** 2 + h * h)


@njit(cache=True)
def ring_wire_query(
    center: FloatArray,
    quat: FloatArray,
    radius: float,
    samples: FloatArray,
    lo: int,
    hi: int,
) -> tuple[float, int, int, float]:
    """Scan wire samples ``lo..hi-1`` once.

    The circle's normal is the tool z axis of ``quat`` (x, y, z, w).
    Returns ``(d_min, i_contact, i_near, d_near)``: the smallest circle-to-sample distance
    (m, before subtracting tube and wire radii) and its sample index, and the sample nearest
    to the loop centre (progress) with its distance (m).
    """
    cx, cy, cz = center[0], center[1], center[2]
    qx, qy, qz, qw = quat[0], quat[1], quat[2], quat[3]
    nx = 2.0 * (qx * qz + qw * qy)
    ny = 2.0 * (qy * qz - qw * qx)
    nz = 1.0 - 2.0 * (qx * qx + qy * qy)
    d_min = 1e9
    i_contact = lo
    d2_near = 1e18
    i_near = lo
    for i in range(lo, hi):
        px = samples[i, 0]
        py = samples[i, 1]
        pz = samples[i, 2]
        d = circle_point_distance(cx, cy, cz, nx, ny, nz, radius, px, py, pz)
        if d < d_min:
            d_min = d
            i_contact = i
        d2 = (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2
        if d2 < d2_near:
            d2_near = d2
            i_near = i
    return d_min, i_contact, i_near, math.sqrt(d2_near)


@njit(cache=True)
def contact_kernel(
    centre: FloatArray,
    quat: FloatArray,
    radius: float,
    radii: float,
    stiffness: float,
    samples: FloatArray,
    lo: int,
    hi: int,
) -> tuple[float, float, int, int, float, float, float, float]:
    """One contact query of the loop (centre, quat) against wire samples ``lo..hi-1``.

    ``radii`` = tube radius + wire radius (m), ``stiffness`` the penalty (N/m). Returns
    ``(clearance, force, i_near, i_contact, d_near, nx, ny, nz)``: clearance (m, negative =
    penetration), force = stiffness * penetration (N), the sample nearest the loop centre and
    its distance, the closest sample, and in contact the unit push-off direction (from the
    wire sample to the nearest point of the loop's centre-line circle), else zeros.
    """
    d_min, ic, i_near, d_near = ring_wire_query(centre, quat, radius, samples, lo, hi)
    clearance = d_min - radii
    force = stiffness * max(-clearance, 0.0)
    nx = ny = nz = 0.0
    if clearance <= 0.0:
        qx, qy, qz, qw = quat[0], quat[1], quat[2], quat[3]
        ax = 2.0 * (qx * qz + qw * qy)
        ay = 2.0 * (qy * qz - qw * qx)
        az = 1.0 - 2.0 * (qx * qx + qy * qy)
        vx = samples[ic, 0] - centre[0]
        vy = samples[ic, 1] - centre[1]
        vz = samples[ic, 2] - centre[2]
        h = vx * ax + vy * ay + vz * az
        wx = vx - h * ax
        wy = vy - h * ay
        wz = vz - h * az
        rho = math.sqrt(wx * wx + wy * wy + wz * wz)
        s = radius / rho if rho > 1e-12 else 0.0
        dx = centre[0] + wx * s - samples[ic, 0]
        dy = centre[1] + wy * s - samples[ic, 1]
        dz = centre[2] + wz * s - samples[ic, 2]
        nq = math.sqrt(dx * dx + dy * dy + dz * dz)
        if nq > 1e-12:
            nx, ny, nz = dx / nq, dy / nq, dz / nq
    return clearance, force, i_near, ic, d_near, nx, ny, nz


# -- quaternions (x, y, z, w) ------------------------------------------------------------------
def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product a * b of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_from_rotvec(rv: FloatArray) -> FloatArray:
    """Unit quaternion of the rotation vector ``rv`` (axis * angle, rad)."""
    angle = math.sqrt(float(rv[0] ** 2 + rv[1] ** 2 + rv[2] ** 2))
    if angle < 1e-12:
        q = np.array([0.5 * rv[0], 0.5 * rv[1], 0.5 * rv[2], 1.0])
        norm = math.sqrt(float(q @ q))
        return np.array([q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm])
    s = math.sin(0.5 * angle) / angle
    return np.array([rv[0] * s, rv[1] * s, rv[2] * s, math.cos(0.5 * angle)])


def quat_integrate(q: FloatArray, omega: FloatArray, dt: float) -> FloatArray:
    """Rotate q by the base-frame angular velocity ``omega`` (rad/s) for ``dt`` s."""
    out = quat_mul(quat_from_rotvec(omega * dt), q)
    return out / math.sqrt(float(out @ out))


def quat_z_axis(q: FloatArray) -> FloatArray:
    """The tool z axis (loop normal) of orientation q, in the base frame."""
    x, y, z, w = q
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])


def quat_aligning_z(direction: FloatArray) -> FloatArray:
    """The shortest-arc quaternion that turns the base z axis onto unit ``direction``."""
    d = direction / np.linalg.norm(direction)
    c = float(d[2])
    if c < -1.0 + 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.array([-d[1], d[0], 0.0])  # z x d
    q: FloatArray = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    q /= math.sqrt(float(q @ q))
    return q
