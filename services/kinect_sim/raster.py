"""A z-buffer rasterizer for a pinhole camera, compiled with numba: the fast path of the Kinect replica.

Why not ray casting: Open3D's ``RaycastingScene`` needs ~42 ms for 640x480 rays on one core of this
machine even for a single box, over the 33 ms a 30 Hz frame allows. Rasterizing a few thousand
triangles into a 640x480 z-buffer takes a few milliseconds, and gives the same answer: the depth at each
pixel centre is exact for planar triangles (1/z is affine in screen space), which is what a ray through
the pixel centre would hit.

Conventions: camera frame x right, y down, z forward; pixel (u, v) is the ray through
((u - cx) / fx, (v - cy) / fy, 1). Depth is the z coordinate (as a Kinect reports it), not the range.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NO_TRIANGLE = -1


@njit(cache=True, nogil=True, error_model="numpy")
def transform_vertices(
    vertices: np.ndarray, vertex_body: np.ndarray, body_to_camera: np.ndarray, out: np.ndarray
) -> None:
    """Move body-frame vertices (V, 3) into the camera frame with per-body 3x4 matrices (B, 3, 4)."""
    for index in range(vertices.shape[0]):
        matrix = body_to_camera[vertex_body[index]]
        x, y, z = vertices[index, 0], vertices[index, 1], vertices[index, 2]
        for row in range(3):
            out[index, row] = matrix[row, 0] * x + matrix[row, 1] * y + matrix[row, 2] * z + matrix[row, 3]


@njit(cache=True, nogil=True, error_model="numpy")
def _draw(
    x0: float,
    y0: float,
    z0: float,
    x1: float,
    y1: float,
    z1: float,
    x2: float,
    y2: float,
    z2: float,
    nx: float,
    ny: float,
    nz: float,
    triangle: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    depth: np.ndarray,
    cosine: np.ndarray,
    ids: np.ndarray,
) -> None:
    """Scan-convert one triangle whose vertices all lie in front of the near plane."""
    height, width = depth.shape
    u0, v0 = fx * x0 / z0 + cx, fy * y0 / z0 + cy
    u1, v1 = fx * x1 / z1 + cx, fy * y1 / z1 + cy
    u2, v2 = fx * x2 / z2 + cx, fy * y2 / z2 + cy
    area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
    if abs(area) < 1e-12:
        return  # seen edge-on: covers no pixel centre
    inverse_area = 1.0 / area
    iz0, iz1, iz2 = 1.0 / z0, 1.0 / z1, 1.0 / z2
    v_min = max(0, int(np.ceil(min(v0, v1, v2))))
    v_max = min(height - 1, int(np.floor(max(v0, v1, v2))))
    u_lo = max(0, int(np.ceil(min(u0, u1, u2))))
    u_hi = min(width - 1, int(np.floor(max(u0, u1, u2))))
    if v_min > v_max or u_lo > u_hi:
        return
    normal_length = np.sqrt(nx * nx + ny * ny + nz * nz)
    # Barycentric weight of vertex k as an affine function of (u, v): w_k = a_k u + b_k v + c_k.
    a0, b0 = (v1 - v2) * inverse_area, (u2 - u1) * inverse_area
    c0 = (u1 * v2 - u2 * v1) * inverse_area
    a1, b1 = (v2 - v0) * inverse_area, (u0 - u2) * inverse_area
    c1 = (u2 * v0 - u0 * v2) * inverse_area
    a2, b2 = (v0 - v1) * inverse_area, (u1 - u0) * inverse_area
    c2 = (u0 * v1 - u1 * v0) * inverse_area
    tolerance = -1e-9  # pixel centres on a shared edge belong to both triangles: no cracks
    for v in range(v_min, v_max + 1):
        # The span of u where all three weights are >= 0 on this row.
        left, right = float(u_lo), float(u_hi)
        for a, b, c in ((a0, b0, c0), (a1, b1, c1), (a2, b2, c2)):
            rest = b * v + c
            if a > 1e-15:
                left = max(left, (tolerance - rest) / a)
            elif a < -1e-15:
                right = min(right, (tolerance - rest) / a)
            elif rest < tolerance:
                right = -1.0
        start, stop = int(np.ceil(left)), int(np.floor(right))
        y_ray = (v - cy) / fy
        for u in range(max(start, u_lo), min(stop, u_hi) + 1):
            w0 = a0 * u + b0 * v + c0
            w1 = a1 * u + b1 * v + c1
            w2 = 1.0 - w0 - w1
            inverse_depth = w0 * iz0 + w1 * iz1 + w2 * iz2
            if inverse_depth <= 0.0:
                continue
            z = 1.0 / inverse_depth
            if z < depth[v, u]:
                depth[v, u] = z
                x_ray = (u - cx) / fx
                ray_length = np.sqrt(x_ray * x_ray + y_ray * y_ray + 1.0)
                cosine[v, u] = abs(nx * x_ray + ny * y_ray + nz) / (normal_length * ray_length)
                ids[v, u] = triangle


@njit(cache=True, nogil=True, error_model="numpy")
def rasterize(
    vertices: np.ndarray,
    triangles: np.ndarray,
    cullable: np.ndarray,
    triangle_visible: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    near: float,
    depth: np.ndarray,
    cosine: np.ndarray,
    ids: np.ndarray,
) -> None:
    """Draw camera-frame triangles into ``depth`` (z, m; fill with inf first), ``cosine`` (|cos| of the
    angle between the pixel's ray and the surface normal) and ``ids`` (triangle index, fill with -1).

    Triangles with ``cullable`` set are skipped when they face away from the camera; those with
    ``triangle_visible`` unset are skipped always. Triangles crossing the ``near`` plane are clipped.
    """
    clipped = np.empty((4, 3))
    for triangle in range(triangles.shape[0]):
        if not triangle_visible[triangle]:
            continue
        i0, i1, i2 = triangles[triangle, 0], triangles[triangle, 1], triangles[triangle, 2]
        x0, y0, z0 = vertices[i0, 0], vertices[i0, 1], vertices[i0, 2]
        x1, y1, z1 = vertices[i1, 0], vertices[i1, 1], vertices[i1, 2]
        x2, y2, z2 = vertices[i2, 0], vertices[i2, 1], vertices[i2, 2]
        ex1, ey1, ez1 = x1 - x0, y1 - y0, z1 - z0
        ex2, ey2, ez2 = x2 - x0, y2 - y0, z2 - z0
        nx, ny, nz = ey1 * ez2 - ez1 * ey2, ez1 * ex2 - ex1 * ez2, ex1 * ey2 - ey1 * ex2
        if cullable[triangle] and nx * x0 + ny * y0 + nz * z0 >= 0.0:
            continue  # faces away from the camera (at the origin)
        front = (z0 >= near) + (z1 >= near) + (z2 >= near)
        if front == 0:
            continue
        if front == 3:
            _draw(x0, y0, z0, x1, y1, z1, x2, y2, z2, nx, ny, nz, triangle, fx, fy, cx, cy, depth, cosine, ids)
            continue
        # Sutherland-Hodgman against z = near: the part in front is a triangle or a quadrilateral.
        count = 0
        corners = ((x0, y0, z0), (x1, y1, z1), (x2, y2, z2))
        for k in range(3):
            ax, ay, az = corners[k]
            bx, by, bz = corners[(k + 1) % 3]
            if az >= near:
                clipped[count, 0], clipped[count, 1], clipped[count, 2] = ax, ay, az
                count += 1
            if (az >= near) != (bz >= near):
                t = (near - az) / (bz - az)
                clipped[count, 0] = ax + t * (bx - ax)
                clipped[count, 1] = ay + t * (by - ay)
                clipped[count, 2] = near
                count += 1
        for k in range(1, count - 1):
            _draw(
                clipped[0, 0],
                clipped[0, 1],
                clipped[0, 2],
                clipped[k, 0],
                clipped[k, 1],
                clipped[k, 2],
                clipped[k + 1, 0],
                clipped[k + 1, 1],
                clipped[k + 1, 2],
                nx,
                ny,
                nz,
                triangle,
                fx,
                fy,
                cx,
                cy,
                depth,
                cosine,
                ids,
            )
