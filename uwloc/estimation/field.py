"""The collision field: signed distance to the rocks at cruise depth, sampled on a fine grid.

It is built once from the rocks' cross-sections at cruise depth (the meshes are the geometric
truth) and then answers thousands of "does a sphere of the vehicle's radius here touch a
rock?" queries in one numpy call. Rocks are vertical near cruise depth, so the 2-D distance to a
cross-section equals MuJoCo's 3-D sphere-to-mesh distance; bilinear interpolation of the samples
is the only approximation, so disagreements stay within the grid resolution of a rock surface.

Leaving the map counts as a collision: the map boundary is folded into the field, shifted by the
vehicle radius so that ``distance < radius`` exactly when the centre is outside.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uwloc.bitgen import ArrayAddresses, array_address
from uwloc.errors import UwlocError
from uwloc.estimation import kernels


@dataclass(frozen=True, eq=False)
class CollisionField(ArrayAddresses):
    """Signed distance samples ``sdf[iy, ix]`` at ``origin + (ix, iy) * resolution`` (metres)."""

    sdf: np.ndarray
    origin: np.ndarray
    resolution: float
    radius: float
    bounds: tuple[float, float]

    def __post_init__(self) -> None:
        ny, nx = self.sdf.shape
        # float64 samples: the compiled array lookup and the scalar one agree to the bit
        flat = np.ascontiguousarray(self.sdf, dtype=np.float64).ravel()
        # the compiled lookup's arguments: samples, row length, origin, 1 / resolution, limits
        grid = (flat, nx, float(self.origin[0]), float(self.origin[1]), 1.0 / self.resolution,
                nx - 1.000001, ny - 1.000001)
        object.__setattr__(self, "_grid", grid)
        # beyond the longest move plus this from rock, a start cannot hit (sweep_first_hits)
        object.__setattr__(self, "_margin", self.radius + 2 * self.resolution)
        object.__setattr__(self, "_scalar", (flat.tolist(), *grid[1:]))
        object.__setattr__(self, "_sweep_floats", (*grid[2:], float(self.radius),
                                                   self._margin))  # type: ignore[attr-defined]
        self._set_addresses()

    def _addresses(self) -> dict[str, tuple[int, ...]]:
        flat, nx = self._grid[0], self._grid[1]  # type: ignore[attr-defined]
        return {"_sweep_ints": (*array_address(flat, np.float64), nx)}

    @property
    def sweep_row(self) -> tuple[tuple[int, int, int], tuple[float, ...]]:
        """This field as one row of ``kernels.sweep_batch``'s per-belief field arrays: (the
        samples' address, their count, the row length) and (origin x, y, 1 / resolution, the
        two clamping limits, radius, margin). The address is valid while the field lives."""
        return self._sweep_ints, self._sweep_floats  # type: ignore[attr-defined]

    @property
    def kernel_grid(self) -> tuple:
        """The compiled lookup's leading arguments (``kernels.bilinear``): samples, row length,
        origin, 1 / resolution and the clamping limits."""
        return self._grid  # type: ignore[attr-defined, no-any-return]

    # ------------------------------------------------------------------ building
    @classmethod
    def from_polygons(
        cls,
        polygons: Sequence[np.ndarray],
        bounds: tuple[float, float],
        resolution: float,
        radius: float,
        pad: float,
        cap: float,
    ) -> CollisionField:
        """Rasterise the union of convex polygons (each (k, 2), counter-clockwise).

        ``pad`` metres of margin around the map (all in collision) keep every probe of a move
        that starts inside the map on the grid; distances are exact up to ``cap`` metres and
        clipped beyond it.
        """
        width, height = bounds
        if resolution <= 0 or radius <= 0:
            raise UwlocError("collision field resolution and radius must be positive")
        origin = np.array([-pad, -pad])
        nx = int(np.ceil((width + 2 * pad) / resolution)) + 1
        ny = int(np.ceil((height + 2 * pad) / resolution)) + 1
        xs = origin[0] + np.arange(nx) * resolution
        ys = origin[1] + np.arange(ny) * resolution
        gx, gy = np.meshgrid(xs, ys)
        boundary = np.minimum.reduce([gx, width - gx, gy, height - gy]) + radius
        sdf = np.minimum(boundary, cap)
        for poly in polygons:
            lo = poly.min(axis=0) - cap
            hi = poly.max(axis=0) + cap
            ix0 = max(int(np.floor((lo[0] - origin[0]) / resolution)), 0)
            iy0 = max(int(np.floor((lo[1] - origin[1]) / resolution)), 0)
            ix1 = min(int(np.ceil((hi[0] - origin[0]) / resolution)) + 1, nx)
            iy1 = min(int(np.ceil((hi[1] - origin[1]) / resolution)) + 1, ny)
            if ix0 >= ix1 or iy0 >= iy1:
                continue
            kernels.lower_to_polygon(sdf, xs, ys, np.ascontiguousarray(poly, dtype=np.float64),
                                     ix0, ix1, iy0, iy1)
        return cls(
            sdf=sdf.astype(np.float32),
            origin=origin.astype(float),
            resolution=float(resolution),
            radius=float(radius),
            bounds=(float(width), float(height)),
        )

    # ------------------------------------------------------------------ queries
    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (metres) at points (..., 2), bilinear between samples; points off
        the grid are clamped onto it (its margin is all rock, so they stay colliding)."""
        points = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(points.reshape(-1, 2))
        return kernels.distances(*self._grid, flat).reshape(points.shape[:-1])

    def distance_at(self, x: float, y: float) -> float:
        """Scalar :meth:`distance` in plain Python, for tree search (a compiled call costs
        more than the lookup): the same formula as ``kernels.bilinear``, the same values."""
        flat, nx, ox, oy, inv, gmax_x, gmax_y = self._scalar
        gx = min(max((x - ox) * inv, 0.0), gmax_x)
        gy = min(max((y - oy) * inv, 0.0), gmax_y)
        ix, iy = int(gx), int(gy)
        fx, fy = gx - ix, gy - iy
        i = iy * nx + ix
        s00 = flat[i]
        bottom = s00 + fx * (flat[i + 1] - s00)
        s01 = flat[i + nx]
        return bottom + fy * (s01 + fx * (flat[i + nx + 1] - s01) - bottom)

    def collides(self, points: np.ndarray) -> np.ndarray:
        """True where a vehicle sphere centred at the point touches rock or leaves the map."""
        return self.distance(points) < self.radius

    def probes(self, starts: np.ndarray, disp: np.ndarray, spacing: float) -> np.ndarray:
        """Probe points (..., K, 2) along straight moves ``starts -> starts + disp``.

        Probes sit every ``spacing`` metres along the move and at its end (the start is where
        the vehicle already is). The world's MuJoCo sweep uses the same rule.
        """
        starts = np.asarray(starts, dtype=float)
        disp = np.asarray(disp, dtype=float)
        length = np.sqrt((disp * disp).sum(-1))[..., None]  # (..., 1)
        k_max = max(1, int(np.ceil(float(length.max(initial=0.0)) / spacing)))
        steps = spacing * np.arange(1, k_max + 1)
        frac = np.minimum(steps, length) / np.maximum(length, 1e-12)  # (..., K)
        return starts[..., None, :] + frac[..., None] * disp[..., None, :]

    def probe_before(self, starts: np.ndarray, disp: np.ndarray, index: np.ndarray,
                     spacing: float) -> np.ndarray:
        """(H, 2) the probe before probe ``index`` (H,) of each move (the start for index 0):
        the last collision-free point of a move that first hits there. The same values as
        :meth:`probes` gives, without building the others."""
        length = np.sqrt((disp * disp).sum(-1))
        frac = np.minimum(spacing * index, length) / np.maximum(length, 1e-12)
        return np.where((index > 0)[:, None], starts + frac[:, None] * disp, starts)

    def sweep_first_hits(self, starts: np.ndarray, disp: np.ndarray,
                         spacing: float) -> tuple[np.ndarray, int, bool]:
        """First colliding probe (U, M) of every move ``starts[u] -> + disp[m]``, K, and
        whether no move can hit at all.

        A start farther from rock than the longest move (plus the radius and twice the grid
        resolution, which bounds the interpolation error of a 1-Lipschitz distance) cannot hit
        anything, so only the starts near rock are probed: in open water this skips nearly all
        the work.
        """
        return kernels.move_first_hits(*self._grid, self.radius, self._margin,
                                       np.ascontiguousarray(starts, dtype=float),
                                       np.ascontiguousarray(disp, dtype=float), float(spacing))

    def first_hit(self, probes: np.ndarray) -> np.ndarray:
        """Index of the first colliding probe along each move (K when none collides)."""
        probes = np.asarray(probes, dtype=float)
        flat = np.ascontiguousarray(probes.reshape(-1, probes.shape[-2], 2))
        return kernels.probe_first_hits(*self._grid, self.radius, flat).reshape(
            probes.shape[:-2])

    # ------------------------------------------------------------------ persistence
    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(
            buf,
            sdf=self.sdf,
            origin=self.origin,
            resolution=self.resolution,
            radius=self.radius,
            bounds=np.asarray(self.bounds),
        )
        return buf.getvalue()

    @classmethod
    def load(cls, path: Path) -> CollisionField:
        with np.load(path) as data:
            return cls(
                sdf=data["sdf"],
                origin=data["origin"],
                resolution=float(data["resolution"]),
                radius=float(data["radius"]),
                bounds=(float(data["bounds"][0]), float(data["bounds"][1])),
            )


def polygon_sdf(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Exact signed distance from points (n, 2) to a convex counter-clockwise polygon (m, 2)."""
    edges = np.roll(poly, -1, axis=0) - poly  # (m, 2)
    rel = points[:, None, :] - poly[None, :, :]  # (n, m, 2)
    t = np.clip((rel * edges).sum(-1) / (edges * edges).sum(-1), 0.0, 1.0)
    diff = rel - t[..., None] * edges
    dist = np.sqrt((diff * diff).sum(-1).min(axis=1))
    cross = edges[:, 0] * rel[..., 1] - edges[:, 1] * rel[..., 0]
    inside = (cross >= 0).all(axis=1)
    return np.where(inside, -dist, dist)
