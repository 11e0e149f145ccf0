"""Top-down pictures of an episode for gymnasium's ``render``: numpy rasterisation only.

The background (rock and water) is sampled once per map from a rock mask the env hands in; a
frame is that background plus a few stamped point sets (path, particles, fixes, goal, true
pose), so ``RecordVideo`` can film whole episodes at thousands of frames per second. The
``human`` mode shows the same frames in a matplotlib window where there is a display.
"""

from __future__ import annotations

import os
import sys
import warnings

import numpy as np

WATER = np.array([24, 64, 112], dtype=np.uint8)
ROCK = np.array([120, 104, 88], dtype=np.uint8)
PATH = np.array([250, 220, 80], dtype=np.uint8)
PARTICLE = np.array([120, 220, 255], dtype=np.uint8)
FIX = np.array([255, 120, 40], dtype=np.uint8)
GOAL = np.array([90, 230, 110], dtype=np.uint8)
VEHICLE = np.array([255, 60, 60], dtype=np.uint8)
TARGET_PIXELS = 384  # longer side of a frame, roughly


def pixels_per_metre(size_m: tuple[float, float], target: int = TARGET_PIXELS) -> float:
    """A scale that makes the longer side of the map about ``target`` pixels."""
    return target / max(size_m)


def pixel_centres(shape: tuple[int, int], scale: float) -> np.ndarray:
    """World (x, y) of every pixel centre, (H, W, 2); row 0 is the north edge."""
    h, w = shape
    xs = (np.arange(w) + 0.5) / scale
    ys = (h - np.arange(h) - 0.5) / scale
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx, gy], axis=-1)


def _disc(radius_px: int, inner_px: int = -1) -> np.ndarray:
    """Pixel offsets (k, 2) of a filled disc (a ring when ``inner_px >= 0``)."""
    r = np.arange(-radius_px, radius_px + 1)
    dr, dc = np.meshgrid(r, r, indexing="ij")
    d2 = dr * dr + dc * dc
    keep = (d2 <= radius_px * radius_px) & (d2 > inner_px * inner_px)
    return np.stack([dr[keep], dc[keep]], axis=1)


class TopDownRenderer:
    """Frames (H, W, 3) uint8 of one map; the background is built once."""

    def __init__(self, rock: np.ndarray, scale: float) -> None:
        self.scale = float(scale)
        self.shape = rock.shape
        self.background = np.where(rock[..., None], ROCK, WATER).astype(np.uint8)
        self._dot = _disc(max(1, round(0.004 * max(self.shape))))
        marker = max(2, round(0.012 * max(self.shape)))
        self._marker = _disc(marker)
        self._ring = _disc(marker + 2, marker)  # fixes: rings, visible around the vehicle

    def frame(self, path: np.ndarray, particles: np.ndarray, fixes: np.ndarray,
              goal: np.ndarray, position: np.ndarray) -> np.ndarray:
        """One picture: planned path, particles, fixes so far, goal and the true position."""
        img = self.background.copy()
        self._stamp(img, self._polyline(path), self._dot[:1], PATH)
        self._stamp(img, particles, self._dot[:1], PARTICLE)
        self._stamp(img, fixes, self._ring, FIX)
        self._stamp(img, np.asarray(goal, dtype=float)[None, :2], self._marker, GOAL)
        self._stamp(img, np.asarray(position, dtype=float)[None, :2], self._marker, VEHICLE)
        return img

    def _polyline(self, points: np.ndarray) -> np.ndarray:
        """Points along the segments of a polyline, about one per pixel."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(points) < 2:
            return points
        seg = np.diff(points, axis=0)
        n = max(2, int(np.ceil(float(np.abs(seg).max()) * self.scale)) + 1)
        t = np.linspace(0.0, 1.0, n)[None, :, None]
        return (points[:-1, None, :] + t * seg[:, None, :]).reshape(-1, 2)

    def _stamp(self, img: np.ndarray, xy: np.ndarray, offsets: np.ndarray,
               color: np.ndarray) -> None:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if len(xy) == 0:
            return
        h, w = self.shape
        rows = (h - xy[:, 1] * self.scale).astype(np.intp)
        cols = (xy[:, 0] * self.scale).astype(np.intp)
        rr = (rows[:, None] + offsets[None, :, 0]).ravel()
        cc = (cols[:, None] + offsets[None, :, 1]).ravel()
        keep = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        img[rr[keep], cc[keep]] = color


def has_display() -> bool:
    """Whether a window can open (a desktop session on Linux; always elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class Window:
    """The ``human`` render mode: frames shown live in a matplotlib window.

    Without a display it warns once, naming the alternatives, and shows nothing.
    """

    def __init__(self, fps: float) -> None:
        self.pause = 1.0 / fps
        self._image = None
        self._warned = False

    def show(self, frame: np.ndarray) -> None:
        if not has_display():
            if not self._warned:
                warnings.warn("render_mode='human': no display found (DISPLAY is unset), so "
                              "nothing is shown; use render_mode='rgb_array' for frames or "
                              "`uwloc record` for a Rerun recording", stacklevel=3)
                self._warned = True
            return
        import matplotlib.pyplot as plt

        if self._image is None:
            plt.ion()
            _, ax = plt.subplots()
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        plt.pause(self.pause)

    def close(self) -> None:
        if self._image is not None:
            import matplotlib.pyplot as plt

            plt.close(self._image.figure)
            self._image = None
