"""Two planners mixed episode by episode: the one-knob calibration's exact reading.

A calibrated planner's knob is read where its map's imagined failure curve crosses the target.
Between two grid knobs the curve is only known at its ends, and failure is no linear function
of the knob there: on 200 fixed tasks it is a step function, with jumps where many routes
share a ``p_hat`` value, so a knob read linearly between two grid knobs missed its target by
up to 0.065 on the validation maps (BENCHMARKS.md, "Two knobs mixed"). A mixture of the two
grid knobs does what the linear reading says: playing the less cautious one in a share ``w``
of the episodes and the other in the rest fails, on average over the same tasks, exactly the
failure read between them, and costs the localizations read between them. A constrained
problem's best policy may need such a draw: with one constraint, a mix of two deterministic
policies suffices (Beutler and Ross, 1985; Altman, *Constrained Markov Decision Processes*,
1999).

Which planner plays an episode is drawn from the episode's seed alone (its own stream), so an
episode is the same however it is batched, and evaluation stays deterministic.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from uwloc.errors import UwlocError
from uwloc.planners.base import Planner, PlannerBatch, batch_of

MIX_STREAM = 0x6D6978  # the episode draw's stream, apart from every other use of the seed


def draws_second(seed: int | None, weight: float, rng: np.random.Generator) -> bool:
    """Does the episode of ``seed`` play the second planner (probability ``weight``)? A
    uniform from the seed's own stream (``rng``'s, for an unseeded episode)."""
    u = rng.random() if seed is None else np.random.default_rng([MIX_STREAM, seed]).random()
    return bool(u < weight)


class Mixed:
    """``second`` in a share ``weight`` of the episodes, ``first`` in the rest."""

    def __init__(self, first: Planner, second: Planner, weight: float, name: str) -> None:
        if not 0.0 < weight < 1.0:
            raise UwlocError(f"a mixture needs a weight in (0, 1), got {weight}")
        self.first, self.second, self.weight, self.name = first, second, weight, name
        self.current = first
        self._rng = np.random.default_rng()

    def reset(self, seed: int | None = None) -> None:
        self.current = self.second if draws_second(seed, self.weight, self._rng) else self.first
        self.current.reset(seed)

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> int:
        return self.current.act(obs, info)

    def batch(self, n: int) -> MixedBatch:
        """The mixture for ``n`` envs: each planner's own batch (copies where it has none)."""
        return MixedBatch(_batch(self.first, n), _batch(self.second, n), self.weight, self.name)


class MixedBatch:
    """:class:`Mixed` over ``n`` envs: each slot's episode in one of two batches."""

    def __init__(self, first: PlannerBatch, second: PlannerBatch, weight: float,
                 name: str) -> None:
        self.first, self.second, self.weight, self.name = first, second, weight, name
        self.n = min(first.n, second.n)
        self._second = np.zeros(self.n, dtype=bool)
        self._rng = np.random.default_rng()

    def bind(self, envs: Sequence[Any]) -> None:
        for batch in (self.first, self.second):
            bind = getattr(batch, "bind", None)
            if bind is not None:
                bind(envs)

    def reset(self, slots: Sequence[int], seeds: Sequence[int | None]) -> None:
        picks = [draws_second(s, self.weight, self._rng) for s in seeds]
        self._second[list(slots)] = picks
        for batch, side in ((self.first, False), (self.second, True)):
            mine = [(k, s) for k, s, p in zip(slots, seeds, picks, strict=True) if p == side]
            if mine:
                batch.reset([k for k, _ in mine], [s for _, s in mine])

    def act(self, slots: Sequence[int], obs: np.ndarray,
            infos: Sequence[dict[str, Any]]) -> np.ndarray:
        index = np.asarray(slots, dtype=np.intp)
        second = self._second[index]
        actions = np.zeros(len(index), dtype=np.int64)
        for batch, rows in ((self.first, np.flatnonzero(~second)),
                            (self.second, np.flatnonzero(second))):
            if len(rows):
                actions[rows] = batch.act(index[rows].tolist(), obs[rows],
                                          [infos[j] for j in rows.tolist()])
        return actions


def _batch(planner: Planner, n: int) -> PlannerBatch:
    batch = batch_of(planner, n, lambda: copy.deepcopy(planner))
    if batch is None:
        raise UwlocError(f"{planner.name}: a mixture plays batches, and this planner has none")
    return batch
