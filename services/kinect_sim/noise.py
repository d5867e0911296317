"""The Kinect v1 depth error model, applied to a clean (exact) depth image.

What a Kinect v1 does to depth, and how each effect is modelled (defaults in :class:`NoiseConfig`):

* Axial noise grows with the square of depth, because depth comes from triangulated disparity:
  ``sigma_z = axial_sigma_at_1m * z**2`` (Khoshelham & Elberink 2012 fit 1.425 mm at 1 m), plus a term
  that grows at grazing incidence (Nguyen, Izadi & Lovell 2012: ``0.1 mm / sqrt(z) * theta**2 /
  (pi/2 - theta)**2``). Drawn afresh every frame, as a sensor's noise is.
* Quantisation: the sensor measures disparity in 1/8 pixel steps, so depth comes in steps of
  ``z**2 / (8 fx b)`` (about 2.5 mm at 0.9 m, 7 cm at 5 m), then in whole millimetres (uint16).
* Missing returns: outside the working range; in the projector's shadow (the IR projector sits
  ``baseline`` to the camera's right, so a near object hides a band on its left from the pattern — found
  exactly along each image row, which is an epipolar line); on surfaces seen at grazing incidence
  (probability rising from ``grazing_start_deg`` to certain loss at ``grazing_max_deg``); on depth
  edges, where the correlation window straddles two surfaces; and a few random speckles.

The per-pixel work runs in two numba kernels (a 640x480 frame is ~20 full-image numpy passes, ~20 ms on
one core here; the kernels do it in one pass each, a few ms). :meth:`KinectNoise.prepare` does what
depends only on the clean image (once per render); :meth:`KinectNoise.apply` draws one frame's noise.
Random numbers come from the caller's numpy ``Generator``, one uniform double per pixel: its top 32 bits
give a normal deviate through a tabulated inverse normal CDF (exact to 1e-4 sigma, tails cut at 4.2
sigma), its last 21 bits the uniform that decides a dropout. Output images come from pools
(:mod:`.buffers`): fresh pages cost more to fault in than to fill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import ndtri

from graspling.services.kinect_sim.buffers import ArrayPool

_TABLE_BITS = 16
# Inverse normal CDF at (k + 0.5) / (2**16 + 1), k = 0 .. 2**16: interpolated linearly between entries.
_INVERSE_NORMAL = ndtri((np.arange(2**_TABLE_BITS + 1) + 0.5) / (2**_TABLE_BITS + 1)).astype(np.float32)


@dataclass(frozen=True)
class NoiseConfig:
    """The error model's parameters. ``NoiseConfig.exact()`` turns every effect off."""

    axial_sigma_at_1m: float = 1.425e-3  # m, axial std at 1 m; grows with depth squared
    grazing_sigma: float = 1.0e-4  # m, scale of the extra axial noise at grazing incidence
    baseline: float = 0.075  # m, IR projector to IR camera, along the camera's +x
    disparity_subpixel: int = 8  # disparity steps per pixel; 0 = no disparity quantisation
    quantise_mm: bool = True  # depth leaves the sensor in whole millimetres
    min_range: float = 0.5  # m, nearer surfaces give no return
    max_range: float = 4.0  # m, farther ones neither
    projector_shadow: bool = True  # no return where the projector's pattern cannot reach
    grazing_start_deg: float = 65.0  # deg of incidence where returns start to go missing
    grazing_max_deg: float = 80.0  # deg of incidence beyond which no return comes back
    edge_jump_px: float = 1.0  # px of disparity between neighbours that make a depth edge
    edge_dropout: float = 0.5  # probability that a pixel on a depth edge has no return
    speckle_dropout: float = 0.001  # probability that any pixel has no return

    @classmethod
    def exact(cls) -> NoiseConfig:
        """No noise, no quantisation, no missing returns: the clean depth of every surface hit."""
        return cls(
            axial_sigma_at_1m=0.0,
            grazing_sigma=0.0,
            disparity_subpixel=0,
            quantise_mm=False,
            min_range=0.0,
            max_range=1e6,
            projector_shadow=False,
            grazing_start_deg=90.0,
            grazing_max_deg=90.0,
            edge_dropout=0.0,
            speckle_dropout=0.0,
        )

    def check(self) -> None:
        """Raise ValueError naming the first parameter out of its sensible range."""
        if not 0.0 <= self.axial_sigma_at_1m < 0.1:
            raise ValueError("axial_sigma_at_1m must lie in [0, 0.1) m")
        if not 0.0 <= self.grazing_sigma < 0.1:
            raise ValueError("grazing_sigma must lie in [0, 0.1) m")
        if not 0.0 < self.baseline < 1.0:
            raise ValueError("baseline must lie in (0, 1) m")
        if not 0 <= self.disparity_subpixel <= 1024:
            raise ValueError("disparity_subpixel must lie in 0 .. 1024")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError("need 0 <= min_range < max_range")
        if not 0.0 <= self.grazing_start_deg <= self.grazing_max_deg <= 90.0:
            raise ValueError("need 0 <= grazing_start_deg <= grazing_max_deg <= 90")
        if not self.edge_jump_px > 0.0:
            raise ValueError("edge_jump_px must be positive")
        for name in ("edge_dropout", "speckle_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability")


@dataclass(frozen=True)
class PreparedDepth:
    """The frame-independent part of the model for one clean image."""

    depth: np.ndarray  # (H, W) float32 m, NaN where no return is possible
    loss: np.ndarray  # (H, W) float32 probability of a missing return, drawn each frame
    sigma: np.ndarray  # (H, W) float32 m, axial standard deviation
    level: np.ndarray  # (H, W) float32 disparity in quantisation steps (focal_baseline * subpixel / z)
    level_sigma: np.ndarray  # (H, W) float32 the axial noise as disparity steps


class KinectNoise:
    """Turns clean depth into Kinect-like depth, frame after frame."""

    def __init__(self, config: NoiseConfig, fx: float) -> None:
        config.check()
        self.config = config
        self._focal_baseline = fx * config.baseline  # px m: disparity (px) = focal_baseline / z
        # With quantised disparity only a few hundred depths can come out (0.5 m .. 4 m: ~560 levels at
        # 1/8 px): tabulate them, already in whole millimetres, with NaN outside the working range.
        self._level_step = self._focal_baseline * config.disparity_subpixel  # m per 1/level
        if config.disparity_subpixel:
            count = int(np.ceil(self._level_step / max(config.min_range, 0.02))) + 2
            with np.errstate(divide="ignore"):
                depths = self._level_step / np.arange(count, dtype=np.float64)
            if config.quantise_mm:
                depths = np.round(depths * 1000.0) / 1000.0
            depths[(depths < config.min_range) | (depths > config.max_range) | ~np.isfinite(depths)] = np.nan
            self._level_depth = depths.astype(np.float32)
        else:
            self._level_depth = np.zeros(0, np.float32)
        self._pools: dict[tuple[tuple[int, ...], str], ArrayPool] = {}
        self._scratch: dict[tuple[int, ...], np.ndarray] = {}

    def _take(self, shape: tuple[int, ...], dtype: type) -> np.ndarray:
        key = (shape, np.dtype(dtype).str)
        if key not in self._pools:
            self._pools[key] = ArrayPool(shape, dtype)
        return self._pools[key].take()

    def _scratch_for(self, shape: tuple[int, ...]) -> np.ndarray:
        """A float array private to this object, overwritten by every call that uses it."""
        if shape not in self._scratch:
            self._scratch[shape] = np.empty(shape, np.float64)
        return self._scratch[shape]

    def prepare(self, depth: np.ndarray, cosine: np.ndarray) -> PreparedDepth:
        """``depth``: (H, W) float32 z in m, inf where nothing was hit; ``cosine``: |cos| of the angle
        of incidence per pixel."""
        c = self.config
        shape = depth.shape
        usable, loss, sigma, level, level_sigma = (self._take(shape, np.float32) for _ in range(5))
        disparity = self._take(shape, np.float32)
        _prepare_kernel(
            np.ascontiguousarray(depth, np.float32),
            np.ascontiguousarray(cosine, np.float32),
            self._focal_baseline,
            c.min_range,
            c.max_range,
            c.projector_shadow,
            math.radians(c.grazing_start_deg),
            math.radians(c.grazing_max_deg),
            c.edge_jump_px,
            c.edge_dropout,
            c.speckle_dropout,
            c.axial_sigma_at_1m,
            c.grazing_sigma,
            self._level_step,
            disparity,
            usable,
            loss,
            sigma,
            level,
            level_sigma,
        )
        return PreparedDepth(usable, loss, sigma, level, level_sigma)

    def apply(
        self, prepared: PreparedDepth, rng: np.random.Generator, ray_x: np.ndarray, ray_y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One noisy frame: (depth (H, W) float32 m with NaN = no return, the organized cloud
        (H, W, 3) float32 back-projected from it through the normalised ray grid ``ray_x`` (W,) and
        ``ray_y`` (H,), and the uint16 millimetre image with 0 = no return)."""
        c = self.config
        shape = prepared.depth.shape
        uniforms = rng.random(out=self._scratch_for(shape))
        depth = self._take(shape, np.float32)
        points = self._take(shape + (3,), np.float32)
        depth_mm = self._take(shape, np.uint16)
        _apply_kernel(
            prepared.depth,
            prepared.loss,
            prepared.sigma,
            prepared.level,
            prepared.level_sigma,
            uniforms,
            _INVERSE_NORMAL,
            self._level_depth,
            c.disparity_subpixel > 0,
            c.quantise_mm,
            c.min_range,
            c.max_range,
            ray_x,
            ray_y,
            depth,
            points,
            depth_mm,
        )
        return depth, points, depth_mm


@njit(cache=True, nogil=True, error_model="numpy")
def _prepare_kernel(
    depth: np.ndarray,
    cosine: np.ndarray,
    focal_baseline: float,
    min_range: float,
    max_range: float,
    projector_shadow: bool,
    grazing_start: float,
    grazing_max: float,
    edge_jump_px: float,
    edge_dropout: float,
    speckle_dropout: float,
    axial_sigma_at_1m: float,
    grazing_sigma: float,
    level_step: float,
    disparity: np.ndarray,
    usable: np.ndarray,
    loss: np.ndarray,
    sigma: np.ndarray,
    level: np.ndarray,
    level_sigma: np.ndarray,
) -> None:  # pragma: no cover
    height, width = depth.shape
    _fill_disparity(depth, focal_baseline, disparity)
    shadowed = np.zeros(width, np.bool_)
    for v in range(height):
        if projector_shadow:
            _mark_projector_shadow(disparity[v], shadowed)
        for u in range(width):  # forwards: the outputs fill page by page (backwards costs ~40 % more)
            z = depth[v, u]
            returns = np.isfinite(z) and min_range <= z <= max_range and not shadowed[u]
            angle = _incidence_angle(cosine[v, u])
            if grazing_max < math.pi / 2 and angle >= grazing_max:
                returns = False
            if not returns:
                usable[v, u], loss[v, u], sigma[v, u] = np.nan, 0.0, 0.0
                level[v, u], level_sigma[v, u] = 0.0, 0.0
                continue
            keep = 1.0
            if angle > grazing_start:
                keep = 1.0 - min((angle - grazing_start) / max(grazing_max - grazing_start, 1e-9), 1.0)
            if edge_dropout > 0.0:
                # On a depth edge: a 4-neighbour sees no surface, or one over edge_jump_px px of disparity
                # away. (Written out: even inlined by numba, a helper here costs 40 % of the kernel.)
                d = disparity[v, u]
                edge = False
                if u > 0:
                    other = disparity[v, u - 1]
                    edge |= other == 0.0 or abs(other - d) > edge_jump_px
                if u + 1 < width:
                    other = disparity[v, u + 1]
                    edge |= other == 0.0 or abs(other - d) > edge_jump_px
                if v > 0:
                    other = disparity[v - 1, u]
                    edge |= other == 0.0 or abs(other - d) > edge_jump_px
                if v + 1 < height:
                    other = disparity[v + 1, u]
                    edge |= other == 0.0 or abs(other - d) > edge_jump_px
                if edge:
                    keep *= 1.0 - edge_dropout
            keep *= 1.0 - speckle_dropout
            usable[v, u] = z
            loss[v, u] = 1.0 - keep
            axial = _axial_sigma(z, angle, axial_sigma_at_1m, grazing_sigma)
            sigma[v, u] = axial
            # The same noise as disparity: d = step / z, so a depth error e is a disparity error step e / z^2.
            level[v, u] = level_step / z
            level_sigma[v, u] = level_step * axial / (z * z)


@njit(cache=True, nogil=True, error_model="numpy")
def _fill_disparity(depth: np.ndarray, focal_baseline: float, disparity: np.ndarray) -> None:  # pragma: no cover
    """Disparity (px) of every pixel, 0 where nothing was hit."""
    height, width = depth.shape
    for v in range(height):
        for u in range(width):
            z = depth[v, u]
            disparity[v, u] = focal_baseline / z if np.isfinite(z) and z > 0.0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _mark_projector_shadow(disparity_row: np.ndarray, shadowed: np.ndarray) -> None:  # pragma: no cover
    """Which pixels of one row the projector's pattern cannot reach, into ``shadowed``.

    A point at column u, disparity d, lies on projector column u - d. What hides it from the projector
    is on the same projector column but nearer, hence at a larger camera column: the pixel is in shadow
    when some pixel to its right has a smaller projector column.
    """
    nearest_right = np.inf
    for u in range(disparity_row.shape[0] - 1, -1, -1):
        projector_column = u - disparity_row[u]
        shadowed[u] = nearest_right < projector_column - 0.25
        nearest_right = min(nearest_right, projector_column)


# The per-pixel helpers below are inlined into the kernel by numba itself ("always"): a real call per
# pixel costs more than the whole rest of the pixel's work (the depth-edge test stays written out in the
# kernel, where even an inlined helper slows it down).


@njit(inline="always", error_model="numpy")
def _incidence_angle(cosine: float) -> float:  # pragma: no cover
    """The angle (rad) whose cosine is ``cosine`` clipped to [0, 1]: acos to within 7e-5 rad
    (Abramowitz & Stegun 4.4.45), a third the cost of libm's."""
    c = min(max(cosine, 0.0), 1.0)
    return math.sqrt(1.0 - c) * (1.5707288 + c * (-0.2121144 + c * (0.0742610 - 0.0187293 * c)))


@njit(inline="always", error_model="numpy")
def _axial_sigma(z: float, angle: float, axial_sigma_at_1m: float, grazing_sigma: float) -> float:  # pragma: no cover
    """Axial standard deviation (m) at depth ``z`` and incidence ``angle``: the depth-squared term and
    the extra noise at grazing incidence (the angle capped at 89 deg)."""
    theta = min(angle, math.radians(89.0))
    return axial_sigma_at_1m * z * z + grazing_sigma / math.sqrt(z) * theta * theta / (math.pi / 2 - theta) ** 2


@njit(cache=True, nogil=True, error_model="numpy")
def _apply_kernel(
    usable: np.ndarray,
    loss: np.ndarray,
    sigma: np.ndarray,
    level: np.ndarray,
    level_sigma: np.ndarray,
    uniforms: np.ndarray,
    inverse_normal: np.ndarray,
    level_depth: np.ndarray,
    quantise_disparity: bool,
    quantise_mm: bool,
    min_range: float,
    max_range: float,
    ray_x: np.ndarray,
    ray_y: np.ndarray,
    depth: np.ndarray,
    points: np.ndarray,
    depth_mm: np.ndarray,
) -> None:  # pragma: no cover
    height, width = usable.shape
    table_size = inverse_normal.shape[0] - 1
    level_count = level_depth.shape[0]
    for v in range(height):
        y_ray = ray_y[v]
        for u in range(width):
            z = usable[v, u]
            # One uniform's 53 random bits, split: the top 16 pick the inverse-CDF table entry, the next
            # 16 interpolate it, the last 21 decide a dropout (resolution 5e-7, fine for 1e-3 odds).
            scaled = uniforms[v, u] * table_size
            index = int(scaled)
            spread = (scaled - index) * 65536.0
            middle = int(spread)
            if z == z and spread - middle >= loss[v, u]:
                fraction = middle * (1.0 / 65536.0)
                low, high = inverse_normal[index], inverse_normal[index + 1]
                normal = low + fraction * (high - low)
                if quantise_disparity:
                    # Noise lives in disparity; the sensor reports whole disparity steps.
                    k = int(math.floor(level[v, u] + level_sigma[v, u] * normal + 0.5))
                    z = level_depth[k] if 0 < k < level_count else np.nan
                else:
                    z = z + sigma[v, u] * normal
                    if quantise_mm:
                        z = math.floor(z * 1000.0 + 0.5) * 0.001
                    if not min_range <= z <= max_range:
                        z = np.nan
            else:
                z = np.nan
            depth[v, u] = z
            if z == z:
                points[v, u, 0] = ray_x[u] * z
                points[v, u, 1] = y_ray * z
                points[v, u, 2] = z
                depth_mm[v, u] = min(int(z * 1000.0 + 0.5), 65535)
            else:
                points[v, u, 0] = np.nan
                points[v, u, 1] = np.nan
                points[v, u, 2] = np.nan
                depth_mm[v, u] = 0
