"""Arrays for the Rerun scene: the batched rock mesh, the hull, flat quads, belief ellipses.

The rock mesh is built once per scene (it depends only on the map, not on the episode) and
kept in memory, so recording many episodes on one map pays for it once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from uwloc.cache import Memo
from uwloc.sim.scene import HULL_RGBA, LAND_RGBA, ROCK_RGBA, Scene, VehicleConfig

ELLIPSE_SIGMA = 2.0  # the covariance ellipse drawn is the 2-sigma contour (86 % in 2-D)
ELLIPSE_POINTS = 48


@dataclass(frozen=True)
class TriangleMesh:
    """Arrays as Rerun's Mesh3D takes them."""

    vertices: np.ndarray  # (V, 3) float32
    triangles: np.ndarray  # (F, 3) uint32
    normals: np.ndarray  # (V, 3) float32
    colors: np.ndarray  # (V, 4) uint8


_ROCK_MESHES: Memo[str, TriangleMesh] = Memo(8)


def rgba8(rgba: tuple[float, ...]) -> np.ndarray:
    """A 0-1 RGBA tuple (MuJoCo's convention) as 0-255 uint8."""
    return (np.asarray(rgba, dtype=float) * 255).round().astype(np.uint8)


def batched_mesh(parts: list[tuple[trimesh.Trimesh, np.ndarray, bool]]) -> TriangleMesh:
    """Many meshes as one: ``(mesh, rgba8 colour, flat)`` each.

    A flat part gets its own vertices per face (crisp facets, 3x the vertices); a smooth one
    shares vertices with averaged normals, which suits rounded boulders and keeps the file
    small (recording a mesh costs about as much as its bytes).
    """
    verts, norms, cols, tris = [], [], [], []
    count = 0
    for mesh, color, flat in parts:
        if flat:
            v = mesh.vertices[mesh.faces].reshape(-1, 3)
            n = np.repeat(mesh.face_normals, 3, axis=0)
            f = np.arange(len(v)).reshape(-1, 3)
        else:
            v, n, f = mesh.vertices, mesh.vertex_normals, mesh.faces
        verts.append(v)
        norms.append(n)
        cols.append(np.broadcast_to(color, (len(v), 4)))
        tris.append(f + count)
        count += len(v)
    if not parts:
        empty = np.zeros((0, 3), np.float32)
        return TriangleMesh(empty, np.zeros((0, 3), np.uint32), empty, np.zeros((0, 4), np.uint8))
    return TriangleMesh(
        vertices=np.concatenate(verts).astype(np.float32),
        triangles=np.concatenate(tris).astype(np.uint32),
        normals=np.concatenate(norms).astype(np.float32),
        colors=np.concatenate(cols).astype(np.uint8),
    )


def rock_mesh(scene: Scene) -> TriangleMesh:
    """All rocks of a scene as one mesh: boulders rock-coloured and smooth, land blocks
    land-coloured and flat."""
    return _ROCK_MESHES.get(scene.key, lambda: batched_mesh([
        (r.mesh, rgba8(ROCK_RGBA), False) if r.kind == "boulder"
        else (r.mesh, rgba8(LAND_RGBA), True)
        for r in scene.rocks
    ]))


def hull_mesh(vehicle: VehicleConfig) -> TriangleMesh:
    """The visual hull: MuJoCo's capsule (radius L/8, length L) along the body's x axis."""
    radius = vehicle.length / 8
    capsule = trimesh.creation.capsule(height=vehicle.length - 2 * radius, radius=radius,
                                       count=[16, 16])
    capsule.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return batched_mesh([(capsule, rgba8(HULL_RGBA), False)])


def quad(width: float, height: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (4, 3) and two counter-clockwise (upward-facing) triangles of a map-sized
    rectangle at height ``z``."""
    vertices = np.array([[0, 0, z], [width, 0, z], [width, height, z], [0, height, z]],
                        dtype=np.float32)
    return vertices, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)


def circle(center: np.ndarray, radius: float, z: float, points: int = ELLIPSE_POINTS
           ) -> np.ndarray:
    """A closed ring (points + 1, 3) at height ``z``."""
    a = np.linspace(0.0, 2 * np.pi, points + 1)
    ring = np.asarray(center, dtype=float)[:2] + radius * np.c_[np.cos(a), np.sin(a)]
    return np.c_[ring, np.full(len(ring), z)]


def weighted_covariance(points: np.ndarray, weights: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted means (n, 2) and covariances (n, 2, 2) of n clouds of N particles each,
    ``points`` (n, N, 2) and ``weights`` (n, N); a cloud with zero total weight is averaged."""
    total = weights.sum(axis=1, keepdims=True)
    w = np.divide(weights, total, out=np.full_like(weights, 1.0 / max(weights.shape[1], 1)),
                  where=total > 0)
    x, y = np.ascontiguousarray(points[..., 0]), np.ascontiguousarray(points[..., 1])
    mx, my = (w * x).sum(axis=1), (w * y).sum(axis=1)
    dx, dy = x - mx[:, None], y - my[:, None]
    wdx = w * dx
    covs = np.empty((len(points), 2, 2))
    covs[:, 0, 0] = (wdx * dx).sum(axis=1)
    covs[:, 1, 1] = (w * dy * dy).sum(axis=1)
    covs[:, 0, 1] = covs[:, 1, 0] = (wdx * dy).sum(axis=1)
    return np.stack([mx, my], axis=1), covs


def covariance_ellipses(means: np.ndarray, covs: np.ndarray, z: float,
                        sigma: float = ELLIPSE_SIGMA, points: int = ELLIPSE_POINTS
                        ) -> np.ndarray:
    """Closed ``sigma`` contours (n, points + 1, 3) of n 2-D Gaussians, all at height ``z``."""
    vals, vecs = np.linalg.eigh(covs)  # batched over n
    axes = vecs * (sigma * np.sqrt(np.clip(vals, 0.0, None)))[:, None, :]  # columns scaled
    a = np.linspace(0.0, 2 * np.pi, points + 1)
    unit = np.stack([np.cos(a), np.sin(a)])  # (2, P)
    rings = means[:, :, None] + axes @ unit  # (n, 2, P)
    rings = np.transpose(rings, (0, 2, 1))
    return np.concatenate([rings, np.full((*rings.shape[:2], 1), z)], axis=2)
