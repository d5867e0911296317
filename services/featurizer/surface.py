"""Per-point differential geometry of the object's surface: normals, signed principal curvatures, shape
index, from local quadric fits over organized-cloud neighbourhoods (all vectorised numpy); and the depth
smoothing along the Kinect's rays that comes before them (:func:`smooth_depth`).

Neighbourhoods. The object's points keep their pixel positions, so each point's neighbours are read off
the image: the pixels of a ``(2 * half_window + 1)^2`` window sampled every ``window_stride`` pixels that
belong to the same object and lie within ``radius`` of the point (the integral-image idea of PCL's normal
estimator the thesis used: no k-d tree, constant cost per point).

Normals. The eigenvector of the smallest eigenvalue of the neighbourhood's covariance (a plane fit),
flipped to face the camera, so that on a convex object they point outwards.

Curvatures. In the frame (u, v, n) of that normal, the neighbours' heights are fitted by least squares
with the quadric ``h = a u^2 + b uv + c v^2 + d u + e v + f``; the principal curvatures are the
eigenvalues of the shape operator of that Monge patch at the point (first and second fundamental forms
of the fit, so a tilted fit is handled exactly). They are *signed*: positive where the surface curves away
from its (outward, camera-facing) normal, i.e. convex as seen from the camera, negative where concave;
``k1 <= k2``. (PCL's principal curvatures are eigenvalues of a covariance of projected normals, never
negative, which is why they cannot give a shape index.)

Shape index. ``S = (2/pi) atan((k1 + k2) / (k2 - k1))`` (thesis §5.1), in [-1, 1]: +1 a convex cap (a
sphere seen from outside), +0.5 a ridge (a cylinder's side), 0 a saddle, -0.5 a rut, -1 a cup. It is
evaluated as ``(2/pi) atan2(k1 + k2, k2 - k1)``, the continuous extension at umbilics (k1 = k2: +1 or -1
by the sign of the curvature). Where the surface is flat - curvedness ``sqrt((k1^2 + k2^2) / 2)`` below
``flat_curvedness`` - the index has no meaning (it is the *direction* of the curvature, and a plane has
none; sensor noise alone would scatter it over [-1, 1]), and the point is given S = 0, the middle of
the scale; so a box's faces fill the middle bins, its edges the ridge bins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SurfaceConfig:
    """Neighbourhood and fit parameters of the per-point surface estimates."""

    half_window: int = 6  # px: neighbours come from a 13x13 pixel window (about 2.5 cm at 1 m) ...
    window_stride: int = 2  # px: ... read every 2nd pixel: 49 neighbours, a quarter of the cost
    radius: float = 0.014  # m: neighbours farther than this in space are dropped (depth edges)
    min_neighbours: int = 12  # fewer and the point gets no estimate (isolated or fringe points)
    flat_curvedness: float = 8.0  # 1/m: flatter than a 12.5 cm radius counts as flat for the shape index
    max_estimates: int = 1500  # estimates per object at most (every 2nd/3rd pixel on big objects): the
    #                            histograms are fractions, 1500 samples pin them, and the cost stays bounded


@dataclass(frozen=True)
class SurfaceEstimates:
    """Per-point estimates at the object's sampled points that have enough neighbours (``indices``)."""

    indices: np.ndarray  # (M,) int: the object points these estimates are for
    normals: np.ndarray  # (M,3) unit, robot frame, towards the camera
    k1: np.ndarray  # (M,) 1/m, minimum principal curvature (signed, convex positive)
    k2: np.ndarray  # (M,) 1/m, maximum principal curvature, k2 >= k1
    shape_index: np.ndarray  # (M,) in [-1, 1]
    denoised: np.ndarray  # (M,3) m: each point moved onto its fitted quadric (a moving-least-squares step)


def _window_offsets(config: SurfaceConfig) -> np.ndarray:
    steps = np.arange(-config.half_window, config.half_window + 1, config.window_stride)
    dr, dc = np.meshgrid(steps, steps, indexing="ij")
    return np.stack([dr.ravel(), dc.ravel()], axis=1)


def _smallest_eigenvectors(
    cxx: np.ndarray, cxy: np.ndarray, cxz: np.ndarray, cyy: np.ndarray, cyz: np.ndarray, czz: np.ndarray
) -> np.ndarray:
    """Unit eigenvectors of the smallest eigenvalue of symmetric 3x3 matrices given by their six entries
    (closed form: trigonometric eigenvalues, then the largest cross product of two rows of A - lambda I;
    several times faster than a batched ``eigh`` on thousands of tiny matrices)."""
    q = (cxx + cyy + czz) / 3.0
    off = cxy**2 + cxz**2 + cyz**2
    p = np.sqrt(((cxx - q) ** 2 + (cyy - q) ** 2 + (czz - q) ** 2 + 2.0 * off) / 6.0)
    safe_p = np.where(p > 0, p, 1.0)
    bxx, byy, bzz = (cxx - q) / safe_p, (cyy - q) / safe_p, (czz - q) / safe_p
    bxy, bxz, byz = cxy / safe_p, cxz / safe_p, cyz / safe_p
    det_b = bxx * (byy * bzz - byz**2) - bxy * (bxy * bzz - byz * bxz) + bxz * (bxy * byz - byy * bxz)
    phi = np.arccos(np.clip(det_b / 2.0, -1.0, 1.0)) / 3.0
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    row0 = np.stack([cxx - smallest, cxy, cxz], axis=1)
    row1 = np.stack([cxy, cyy - smallest, cyz], axis=1)
    row2 = np.stack([cxz, cyz, czz - smallest], axis=1)
    crosses = np.stack([np.cross(row0, row1), np.cross(row0, row2), np.cross(row1, row2)], axis=1)
    lengths = np.linalg.norm(crosses, axis=2)
    best = np.argmax(lengths, axis=1)
    picked = crosses[np.arange(len(best)), best]
    length = lengths[np.arange(len(best)), best]
    # An isotropic neighbourhood (p = 0) has no preferred normal; any unit vector is as good as another.
    picked[length <= 0] = (0.0, 0.0, 1.0)
    return np.asarray(picked / np.where(length > 0, length, 1.0)[:, None])


def _window_sums(images: np.ndarray, rows: np.ndarray, cols: np.ndarray, half_window: int) -> np.ndarray:
    """Sums of each of a stack of images (C, H, W) over the (2 * half_window + 1)^2 window around each
    (row, col), clipped to the image: (C, N), from integral images (constant cost whatever the window)."""
    channels, height, width = images.shape
    integral = np.zeros((channels, height + 1, width + 1))
    np.cumsum(np.cumsum(images, axis=1), axis=2, out=integral[:, 1:, 1:])
    top, bottom = np.clip(rows - half_window, 0, height), np.clip(rows + half_window + 1, 0, height)
    left, right = np.clip(cols - half_window, 0, width), np.clip(cols + half_window + 1, 0, width)
    corners = integral[:, bottom, right] - integral[:, top, right] - integral[:, bottom, left] + integral[:, top, left]
    return np.asarray(corners)


def smooth_depth(points_kinect: np.ndarray, rows: np.ndarray, cols: np.ndarray, half_window: int) -> np.ndarray:
    """The object's points with their depth replaced by a local linear fit of depth over the object's
    pixels in a (2 * half_window + 1)^2 window, evaluated at each pixel; (N, 3) float32, kinect frame.

    A Kinect's error is along the ray (depth noise and its quantisation into disparity steps), so each
    point stays on its ray and only its depth is re-estimated. A plane in depth over the window (rather
    than a mean) keeps slanted faces and one-sided windows at the object's rim unbiased; only the
    object's own pixels take part, so the background never bleeds in. Integral images of the nine
    moments make it a few image passes.
    """
    row0, col0 = rows.min(), cols.min()
    local_rows, local_cols = rows - row0, cols - col0
    observed = points_kinect[rows, cols].astype(np.float64)
    depth = observed[:, 2]
    # Pixel coordinates about the window's own centre are (u - u0, v - v0); the moments about the
    # centre follow from moments about the image origin, so one set of integral images serves all.
    u, v = local_cols.astype(np.float64), local_rows.astype(np.float64)
    images = np.zeros((9, rows.max() - row0 + 1, cols.max() - col0 + 1))
    for channel, values in enumerate((np.ones_like(depth), u, v, u * u, u * v, v * v, depth, depth * u, depth * v)):
        images[channel, local_rows, local_cols] = values
    n, su, sv, suu, suv, svv, sz, szu, szv = _window_sums(images, local_rows, local_cols, half_window)
    du, dv = su - u * n, sv - v * n
    duu = suu - 2 * u * su + u * u * n
    dvv = svv - 2 * v * sv + v * v * n
    duv = suv - u * sv - v * su + u * v * n
    dz, dzu, dzv = sz, szu - u * sz, szv - v * sz
    # Cramer's rule for the constant term of [n du dv; du duu duv; dv duv dvv] [a b c] = [dz dzu dzv].
    det = n * (duu * dvv - duv * duv) - du * (du * dvv - duv * dv) + dv * (du * duv - duu * dv)
    det_a = dz * (duu * dvv - duv * duv) - du * (dzu * dvv - duv * dzv) + dv * (dzu * duv - duu * dzv)
    # A window whose pixels lie on one line cannot fit a plane: fall back to the mean depth there.
    planar = np.abs(det) > 1e-6 * n**3
    fitted = np.where(planar, det_a / np.where(planar, det, 1.0), dz / n)
    return np.asarray((observed * (fitted / depth)[:, None]).astype(np.float32))


def estimate_surface(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, camera_position: np.ndarray, config: SurfaceConfig
) -> SurfaceEstimates:
    """Normals, signed principal curvatures and shape index of an object's points (see module doc).

    ``points`` (N, 3) robot frame; ``rows``/``cols`` their pixels in the organized frame;
    ``camera_position`` (3,) the camera's origin in the robot frame (the normals are turned towards it).
    Estimates are made at the points on every ``stride``-th pixel, the smallest stride that keeps them
    within ``config.max_estimates``; their neighbourhoods always use every point. The per-neighbour sums
    are batched matrix products over (M, K, .) arrays, a handful of numpy calls for all points.
    """
    centres = _estimate_centres(rows, cols, config.max_estimates)
    hood = _neighbourhoods(points, rows, cols, centres, config)
    centres = hood.centres
    normals = _plane_normals(hood)
    # Turned to face the camera, so that on a convex object they point outwards.
    towards_camera = np.asarray(camera_position, np.float64)[None, :] - points[centres].astype(np.float64)
    normals *= np.where((normals * towards_camera).sum(axis=1) < 0, -1.0, 1.0)[:, None]
    a, b, c, d, e, f = _fit_quadrics(hood, normals, config.radius)
    k1, k2 = _principal_curvatures(a, b, c, d, e)
    # Flat points get the middle of the scale: a plane's curvature has no direction (module doc).
    shape_index = (2.0 / np.pi) * np.arctan2(k1 + k2, k2 - k1)
    curvedness = np.sqrt((k1 * k1 + k2 * k2) / 2.0)
    shape_index[curvedness < config.flat_curvedness] = 0.0
    denoised = points[centres].astype(np.float64) + f[:, None] * normals
    return SurfaceEstimates(indices=centres, normals=normals, k1=k1, k2=k2, shape_index=shape_index, denoised=denoised)


def _estimate_centres(rows: np.ndarray, cols: np.ndarray, max_estimates: int) -> np.ndarray:
    """The points on every ``stride``-th pixel, for the smallest stride that gives at most ``max_estimates``."""
    stride = 1
    while np.count_nonzero((rows % stride == 0) & (cols % stride == 0)) > max_estimates:
        stride += 1
    return np.flatnonzero((rows % stride == 0) & (cols % stride == 0))


@dataclass(frozen=True)
class _Neighbourhoods:
    """The neighbours of the estimate centres that have enough of them, as offsets from the centre."""

    centres: np.ndarray  # (M,) int: the object points with at least min_neighbours neighbours
    deltas: np.ndarray  # (M, K, 3) float32, neighbour minus centre in units of the radius, 0 for outsiders
    inside: np.ndarray  # (M, K) bool: the window's pixel is a neighbour (same object, within the radius)
    neighbour_count: np.ndarray  # (M,) float64: neighbours per centre


def _neighbourhoods(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, centres: np.ndarray, config: SurfaceConfig
) -> _Neighbourhoods:
    """Each centre's neighbours read off the image window around its pixel (see module doc)."""
    count = len(points)
    row0, col0 = rows.min(), cols.min()
    pad = config.half_window
    index = np.full((rows.max() - row0 + 1 + 2 * pad, cols.max() - col0 + 1 + 2 * pad), count, dtype=np.int64)
    index[rows - row0 + pad, cols - col0 + pad] = np.arange(count)
    offsets = _window_offsets(config)
    neighbours = index[
        (rows[centres] - row0 + pad)[:, None] + offsets[:, 0], (cols[centres] - col0 + pad)[:, None] + offsets[:, 1]
    ]  # (M, K); count = none
    # One extra point far away stands for "no neighbour", so that gathers need no masking.
    # Offsets are float32 in units of the radius (|offset| <= 1 inside): float32 halves the memory
    # traffic that dominates the cost, and unit-scale numbers keep the normal equations well conditioned.
    padded = np.concatenate([points.astype(np.float32), np.full((1, 3), 1e3, np.float32)]) / np.float32(config.radius)
    deltas = np.take(padded, neighbours, axis=0) - padded[centres, None, :]  # (M, K, 3) neighbour - centre
    inside = (deltas[:, :, 0] ** 2 + deltas[:, :, 1] ** 2 + deltas[:, :, 2] ** 2) < 1.0
    neighbour_count = inside.sum(axis=1)
    valid = neighbour_count >= config.min_neighbours
    # Zeroed outsiders contribute nothing to any sum below; only the counts need the mask.
    deltas = deltas[valid]
    deltas *= inside[valid][:, :, None]
    return _Neighbourhoods(
        centres=centres[valid],
        deltas=deltas,
        inside=inside[valid],
        neighbour_count=neighbour_count[valid].astype(np.float64),
    )


def _plane_normals(hood: _Neighbourhoods) -> np.ndarray:
    """(M, 3) unit normals of the plane fits (either orientation): covariance of each neighbourhood about
    its mean. One batched matmul of [offsets, mask] with itself gives every sum of products and every sum
    at once."""
    augmented = np.concatenate([hood.deltas, hood.inside[:, :, None].astype(np.float32)], axis=2)  # (M, K, 4)
    gram = (augmented.transpose(0, 2, 1) @ augmented).astype(np.float64)
    mean = gram[:, 3, :3] / hood.neighbour_count[:, None]
    cov = gram[:, :3, :3] / hood.neighbour_count[:, None, None] - mean[:, :, None] * mean[:, None, :]
    return _smallest_eigenvectors(cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 1], cov[:, 1, 2], cov[:, 2, 2])


def _fit_quadrics(hood: _Neighbourhoods, normals: np.ndarray, scale: float) -> np.ndarray:
    """(6, M): the coefficients a..f of ``h = a x^2 + b xy + c y^2 + d x + e y + f`` fitted to each
    neighbourhood in its tangent frame (x, y along the tangents, h along the normal), in metres."""
    # Tangent frame (u, v, n): u is any unit vector orthogonal to n (built from the axis n is least
    # aligned with, so it never degenerates), v = n x u.
    helper = np.zeros_like(normals)
    helper[np.arange(len(normals)), np.argmin(np.abs(normals), axis=1)] = 1.0
    u = np.cross(normals, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(normals, u)
    frame = np.stack([u, v, normals], axis=2).astype(np.float32)  # (M, 3, 3): columns u, v, n
    local = hood.deltas @ frame  # (M, K, 3): x, y, h of every neighbour
    x, y, h = local[:, :, 0], local[:, :, 1], local[:, :, 2]

    # Least squares by the normal equations in one batched matmul; outsiders have zero rows because
    # x = y = 0 and the constant column is the mask.
    design = np.empty(x.shape + (6,), np.float32)  # (M, K, 6)
    np.multiply(x, x, out=design[:, :, 0])
    np.multiply(x, y, out=design[:, :, 1])
    np.multiply(y, y, out=design[:, :, 2])
    design[:, :, 3], design[:, :, 4], design[:, :, 5] = x, y, hood.inside
    transposed = design.transpose(0, 2, 1)
    normal_matrix = (transposed @ design).astype(np.float64)
    rhs = (transposed @ h[:, :, None])[:, :, 0].astype(np.float64)
    # A tiny ridge keeps every system solvable when neighbours are nearly collinear (a thin rim); on unit-
    # scale coordinates it moves a well-posed fit by about a millionth.
    normal_matrix += np.eye(6) * 1e-6 * hood.neighbour_count[:, None, None]
    a, b, c, d, e, f = np.linalg.solve(normal_matrix, rhs[:, :, None])[:, :, 0].T
    return np.stack([a / scale, b / scale, c / scale, d, e, f * scale])  # back to metres (d, e are slopes)


def _principal_curvatures(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, e: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(k1, k2), k1 <= k2: the eigenvalues of the shape operator of the Monge patch
    ``h = a x^2 + b xy + c y^2 + d x + e y`` at the origin, with the inward normal so that convex is positive."""
    g = 1.0 + d * d + e * e
    first_e, first_f, first_g = 1.0 + d * d, d * e, 1.0 + e * e
    second_l, second_m, second_n = -2.0 * a / np.sqrt(g), -b / np.sqrt(g), -2.0 * c / np.sqrt(g)
    denominator = first_e * first_g - first_f**2
    mean_curvature = (first_e * second_n - 2.0 * first_f * second_m + first_g * second_l) / (2.0 * denominator)
    gaussian_curvature = (second_l * second_n - second_m**2) / denominator
    spread = np.sqrt(np.maximum(mean_curvature**2 - gaussian_curvature, 0.0))
    return mean_curvature - spread, mean_curvature + spread
