"""Motion and fix noise: one set of models for the world's truth and the filter's assumption.

The world samples from its own instance, the particle filter from another; they default to the
same configuration, and changing only the world's side measures robustness to model error.
Noise is expressed in cells (the map's grid unit) and scaled by the distance actually
commanded, so a short correction move drifts less than a full step.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np

from uwloc.errors import UwlocError
from uwloc.estimation import kernels

# Probabilists' Gauss-Hermite nodes and weights for E[f(Z)], Z ~ N(0, 1), three points.
_GH_NODES = np.array([-np.sqrt(3.0), 0.0, np.sqrt(3.0)])
_GH_WEIGHTS = np.array([1.0, 4.0, 1.0]) / 6.0
OUTCOME_CACHE = 64  # commands whose outcomes a motion model keeps (cleared when full)


def _check_prob(value: float, name: str, owner: str) -> None:
    if not 0.0 <= value <= 1.0:
        raise UwlocError(f"{owner}.{name} must lie in [0, 1], got {value}")


def _check_nonneg(value: float, name: str, owner: str) -> None:
    if not value >= 0.0:
        raise UwlocError(f"{owner}.{name} must be >= 0, got {value}")


@dataclass(frozen=True)
class MotionNoise:
    """How a commanded move ``u`` is really executed.

    ``paper``: with ``forward_prob`` as commanded, otherwise a drift of ``drift`` cells to the
    left or right of the heading (equal odds): the paper's 80/10/10 preset.
    ``gaussian``: along-track and cross-track Gaussian errors (cells per step travelled).
    ``none``: exact. ``current`` (metres per step travelled, east and north) is added in every
    case, as a steady ocean current would.
    """

    kind: Literal["paper", "gaussian", "none"] = "paper"
    forward_prob: float = 0.8
    drift: float = 1.0
    sigma_along: float = 0.1
    sigma_lateral: float = 0.45
    current: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in ("paper", "gaussian", "none"):
            raise UwlocError(f"MotionNoise.kind must be paper, gaussian or none, got {self.kind!r}")
        _check_prob(self.forward_prob, "forward_prob", "MotionNoise")
        for name in ("drift", "sigma_along", "sigma_lateral"):
            _check_nonneg(getattr(self, name), name, "MotionNoise")
        if len(self.current) != 2:
            raise UwlocError(f"MotionNoise.current must be (east, north), got {self.current}")
        object.__setattr__(self, "current", (float(self.current[0]), float(self.current[1])))


@dataclass(frozen=True)
class FixNoise:
    """How a surfacing position fix relates to the true position.

    ``exact``: the true position (paper default). ``pattern``: the paper's 3x3 pattern, the
    true cell with ``true_prob`` and each of the 8 neighbouring cells with an equal share of the
    rest (0.68 and 0.04 in the paper). ``gaussian``: isotropic, ``sigma`` cells.
    """

    kind: Literal["exact", "pattern", "gaussian"] = "exact"
    true_prob: float = 0.68
    sigma: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in ("exact", "pattern", "gaussian"):
            raise UwlocError(f"FixNoise.kind must be exact, pattern or gaussian, got {self.kind!r}")
        _check_prob(self.true_prob, "true_prob", "FixNoise")
        _check_nonneg(self.sigma, "sigma", "FixNoise")


class MotionModel:
    """A :class:`MotionNoise` bound to the map's cell size and the navigator's step length."""

    def __init__(self, noise: MotionNoise, cell_size: float, step: float) -> None:
        self.noise = noise
        self.cell = float(cell_size)
        self.step = float(step)
        self._current = np.asarray(noise.current, dtype=float)
        side = (1.0 - noise.forward_prob) / 2.0
        self._paper_probs = np.array([noise.forward_prob, side, side])
        self._paper_probs.flags.writeable = False  # shared by every command's outcomes
        # outcomes of recent commands (a path's commands repeat: a few directions, one length)
        self._cache: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}
        # for :meth:`draw`: the running sums of the paper outcomes' probabilities (the inverse
        # CDF's thresholds, as _draw_one forms them) and their total
        self._paper_sums = list(itertools.accumulate(self._paper_probs.tolist()))
        self._paper_total = float(self._paper_probs.sum())

    @property
    def discrete(self) -> bool:
        """True when every outcome is one of :meth:`outcomes` (paper and none)."""
        return self.noise.kind != "gaussian"

    def _frame(self, u: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        ux, uy = float(u[0]), float(u[1])
        length = math.hypot(ux, uy)
        if length == 0.0:
            return 0.0, np.zeros(2), np.zeros(2)
        return length, np.array([ux / length, uy / length]), np.array([-uy / length, ux / length])

    def outcomes(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Displacements (M, 2) and probabilities (M,) that represent the executed move.

        Exact for ``paper`` and ``none``; a 3x3 Gauss-Hermite quadrature for ``gaussian``.
        Cached per command (the arrays are shared: read them, never write them): the env asks
        for each several times per step, and a route's commands repeat.
        """
        return self.outcomes_at((float(u[0]), float(u[1])))

    def outcomes_at(self, key: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`outcomes` of the command (ux, uy) given as two Python floats (the filter's
        batch reads every env's command in one call)."""
        result = self._cache.get(key)
        if result is None:
            if len(self._cache) >= OUTCOME_CACHE:
                self._cache.clear()
            result = self._cache[key] = self._outcomes(np.array(key))
        return result

    def _outcomes(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        kind = self.noise.kind
        if kind == "paper":  # in Python floats: the same IEEE operations as on arrays
            ux, uy = float(u[0]), float(u[1])
            length = math.hypot(ux, uy)
            if length > 0.0:  # (_frame's along and left, base = u + current * scale)
                scale = length / self.step if self.step > 0 else 0.0
                cx, cy = self.noise.current
                bx, by = ux + cx * scale, uy + cy * scale
                lateral = self.noise.drift * self.cell * scale
                lx, ly = lateral * (-uy / length), lateral * (ux / length)
                disp = np.array([[bx, by], [bx + lx, by + ly], [bx - lx, by - ly]])
                return disp, self._paper_probs
        length, along, left = self._frame(u)
        scale = length / self.step if self.step > 0 else 0.0
        base = u + self._current * scale
        if kind == "none" or length == 0.0:
            return base[None, :], np.ones(1)
        sa = self.noise.sigma_along * self.cell * scale
        sl = self.noise.sigma_lateral * self.cell * scale
        na, nl = np.meshgrid(_GH_NODES, _GH_NODES, indexing="ij")
        disp = base + (sa * na.ravel())[:, None] * along + (sl * nl.ravel())[:, None] * left
        probs = np.outer(_GH_WEIGHTS, _GH_WEIGHTS).ravel()
        return disp, probs

    def outcomes_many(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`outcomes` of many commands (n, 2) at once: displacements (n, M, 2) and the
        probabilities (M,), which do not depend on the command (a route's lookahead)."""
        u = np.asarray(commands, dtype=float).reshape(-1, 2)
        length = np.hypot(u[:, 0], u[:, 1])
        safe = np.where(length > 0, length, 1.0)
        along = u / safe[:, None]
        left = np.stack([-along[:, 1], along[:, 0]], axis=1)
        scale = (length / self.step if self.step > 0 else np.zeros_like(length))[:, None]
        base = u + self._current * scale  # (n, 2)
        kind = self.noise.kind
        if kind == "none":
            return base[:, None, :], np.ones(1)
        if kind == "paper":
            lateral = self.noise.drift * self.cell * scale * left  # (n, 2)
            disp = np.stack([base, base + lateral, base - lateral], axis=1)
            side = (1.0 - self.noise.forward_prob) / 2.0
            return disp, np.array([self.noise.forward_prob, side, side])
        sa = self.noise.sigma_along * self.cell * scale  # (n, 1)
        sl = self.noise.sigma_lateral * self.cell * scale
        na, nl = np.meshgrid(_GH_NODES, _GH_NODES, indexing="ij")
        disp = (base[:, None, :] + (sa * na.ravel())[:, :, None] * along[:, None, :]
                + (sl * nl.ravel())[:, :, None] * left[:, None, :])
        return disp, np.outer(_GH_WEIGHTS, _GH_WEIGHTS).ravel()

    def sample(self, u: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` executed displacements (n, 2) for command ``u``."""
        u = np.asarray(u, dtype=float)
        if self.noise.kind == "gaussian":
            length, along, left = self._frame(u)
            scale = length / self.step if self.step > 0 else 0.0
            base = u + self._current * scale
            if length == 0.0:
                return np.repeat(base[None, :], n, axis=0)
            z = rng.standard_normal((n, 2))
            sa = self.noise.sigma_along * self.cell * scale
            sl = self.noise.sigma_lateral * self.cell * scale
            return base + (sa * z[:, :1]) * along + (sl * z[:, 1:]) * left
        disp, probs = self.outcomes(u)
        if n == 1 and len(probs) > 1:  # the world's single draw: no index arrays
            i = self._draw_one(probs, rng)
            return disp[i : i + 1]
        return disp[self.sample_outcomes(probs, n, rng)]

    @cached_property
    def draw_constants(self) -> np.ndarray | None:
        """:meth:`draw`'s constants, for the world's compiled draw of many envs at once
        (:func:`uwloc.sim.world.move_worlds`): kind (0 none, 1 paper), the current (x, y), the
        step, drift * cell, the inverse CDF's total and its first two running sums. None for
        Gaussian noise, which is drawn in Python."""
        kind = self.noise.kind
        if kind == "gaussian":
            return None
        cx, cy = self.noise.current
        forward, left = self._paper_sums[:2]
        out = np.array([1.0 if kind == "paper" else 0.0, cx, cy, self.step,
                        self.noise.drift * self.cell, self._paper_total, forward, left])
        out.flags.writeable = False
        return out

    def draw(self, ux: float, uy: float, rng: np.random.Generator) -> tuple[float, float]:
        """One executed displacement for command (ux, uy): ``sample(u, 1, rng)[0]``, the same
        draw from ``rng`` and the same values, in plain floats (the world's move, every step:
        :meth:`_outcomes`' arithmetic on Python floats is the same IEEE operations)."""
        kind = self.noise.kind
        if kind == "gaussian":
            dx, dy = self.sample(np.array([ux, uy]), 1, rng)[0].tolist()
            return dx, dy
        length = math.hypot(ux, uy)
        scale = length / self.step if self.step > 0 else 0.0
        cx, cy = self.noise.current
        bx, by = ux + cx * scale, uy + cy * scale
        if kind == "none" or length == 0.0:  # one outcome: nothing drawn
            return bx, by
        r = rng.random() * self._paper_total
        forward, left = self._paper_sums[:2]  # _draw_one's rule: the last one when r >= both
        if r < forward:
            return bx, by
        lateral = self.noise.drift * self.cell * scale
        lx, ly = lateral * (-uy / length), lateral * (ux / length)
        return (bx + lx, by + ly) if r < left else (bx - lx, by - ly)

    @staticmethod
    def _draw_one(probs: np.ndarray, rng: np.random.Generator) -> int:
        """One index into ``probs`` by inverse CDF (one uniform), in plain Python."""
        r, acc = float(rng.random()) * float(probs.sum()), 0.0
        for i, p in enumerate(probs.tolist()):
            acc += p
            if r < acc:
                return i
        return len(probs) - 1

    @staticmethod
    def sample_outcomes(probs: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """Indices (n,) into :meth:`outcomes`, drawn by inverse CDF (one uniform each)."""
        if len(probs) == 1:
            return np.zeros(n, dtype=np.int64)
        if n == 1:  # a single draw: plain Python is several times faster
            return np.array([MotionModel._draw_one(probs, rng)])
        cdf = np.cumsum(probs)
        return kernels.inverse_cdf(cdf, rng.random(n) * cdf[-1])


class FixModel:
    """A :class:`FixNoise` bound to the map's cell size."""

    def __init__(self, noise: FixNoise, cell_size: float) -> None:
        self.noise = noise
        self.cell = float(cell_size)
        offsets = np.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)], dtype=float)
        self._pattern_offsets = offsets * self.cell
        self._pattern_probs = np.where(
            (offsets == 0).all(axis=1), noise.true_prob, (1.0 - noise.true_prob) / 8.0
        )

    @property
    def exact(self) -> bool:
        return self.noise.kind == "exact" or (
            self.noise.kind == "gaussian" and self.noise.sigma == 0.0
        ) or (self.noise.kind == "pattern" and self.noise.true_prob == 1.0)

    def _offsets(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.exact:
            return np.zeros((n, 2))
        if self.noise.kind == "pattern":
            idx = MotionModel.sample_outcomes(self._pattern_probs, n, rng)
            return self._pattern_offsets[idx]
        return rng.standard_normal((n, 2)) * (self.noise.sigma * self.cell)

    def sample(self, position: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One noisy fix (2,) of the true ``position``."""
        return np.asarray(position, dtype=float)[:2] + self._offsets(1, rng)[0]

    def candidates(self, fix: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` positions drawn from the fix likelihood seen as a density over the position.

        Every model here is symmetric, so ``x = fix - offset`` with ``offset`` drawn from the
        noise is a draw from ``p(fix | x)`` normalised over ``x``.
        """
        return np.asarray(fix, dtype=float)[None, :2] - self._offsets(n, rng)
