"""Colours shared by the Rerun recordings and the PNG figures, so both read the same way.

The paper's qualitative figure draws the actual path in blue and the estimated path and the
localization positions in red; every other colour here is chosen not to clash with those.
"""

from __future__ import annotations

import numpy as np

RGB = tuple[int, int, int]

TRUE_PATH: RGB = (40, 110, 230)
ESTIMATE: RGB = (220, 40, 40)
FIX: RGB = ESTIMATE  # a fix is where the estimate jumps to: the same red
PLANNED_PATH: RGB = (60, 200, 120)
INITIAL_PATH: RGB = (150, 150, 150)
COVARIANCE: RGB = (255, 150, 40)
SWEEP: RGB = (120, 220, 255)
SURFACING: RGB = (255, 255, 255)
COLLIDED: RGB = (255, 0, 255)
START: RGB = (240, 200, 30)
GOAL: RGB = (40, 180, 60)
WATER: RGB = (215, 232, 245)
SEA_SURFACE = (60, 140, 220, 50)  # RGBA: translucent, so the scene shows through

# perceptually ordered dark-to-bright ramp (low weight dark, high weight bright)
_RAMP = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (253, 231, 37)],
                 dtype=float)
WEIGHT_LEVELS = 256  # particle classes 0..255: weight relative to the step's heaviest particle
COLLIDED_CLASS = WEIGHT_LEVELS  # the class of particles whose last move hit a rock


def weight_ramp() -> np.ndarray:
    """RGB (WEIGHT_LEVELS, 3) uint8: the colour of each weight class, dark to bright."""
    x = np.linspace(0.0, len(_RAMP) - 1, WEIGHT_LEVELS)
    rgb = np.stack([np.interp(x, np.arange(len(_RAMP)), _RAMP[:, k]) for k in range(3)], axis=1)
    return rgb.round().astype(np.uint8)


def weight_classes(weights: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
    """Class ids (N,) uint16 for particle weights, each batch scaled to its own maximum.

    ``weights`` may hold several batches back to back, ``lengths`` long each (default: one).
    Scaling per batch shows which particles the filter currently believes, whatever N is; a
    uniform batch is all in the top class. Ids index :func:`weight_ramp` (an annotation
    context in the recording), which costs 2 bytes a particle instead of a colour and radius.
    """
    w = np.asarray(weights, dtype=float)
    if w.size == 0:
        return np.zeros(0, dtype=np.uint16)
    sizes = np.asarray([len(w)] if lengths is None else lengths, dtype=np.int64)
    starts = np.r_[0, np.cumsum(sizes)[:-1]][sizes > 0]
    top = np.repeat(np.maximum.reduceat(w, starts), sizes[sizes > 0])
    t = np.divide(w, top, out=np.ones_like(w), where=top > 0)
    return np.clip((t * (WEIGHT_LEVELS - 1)).round(), 0, WEIGHT_LEVELS - 1).astype(np.uint16)


def unit(rgb: tuple[int, ...]) -> tuple[float, ...]:
    """A 0-255 colour as matplotlib's 0-1 floats."""
    return tuple(c / 255.0 for c in rgb)
