"""``gym.make_vec("uwloc/Localize-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

N episodes in one process, with gymnasium 1.x's default autoreset (``NEXT_STEP``: the step
after an episode ends resets that env and returns its first observation with reward 0) and the
vector-env ``info`` layout (one array per key plus a ``_key`` mask). The sub-envs share one
map's scene, collision field and route cache, so N envs cost little more memory than one.

A step runs each phase of :meth:`LocalizeEnv.step` for all envs in turn: the worlds' motion
draws and free moves in one compiled call (:func:`~uwloc.sim.world.move_worlds`; MuJoCo's
queries near a rock, and the navigators, one env at a time), the particle filters' in one
compiled call over (envs, particles) whatever map each env is on (predict, condition on
survival, resample, then ``p_hat`` of every next command:
``uwloc.estimation.particle_filter.advance`` and ``assess``; each row reads its own map's
collision field), so a family (``gen:0-3``) or training's mix of maps batches as one map does.
The single env runs the same calls with one env (its world's move in Python, the same draw
and floats: tested), so the episodes are those of N single envs seeded ``seed + i``, bit for
bit, exactly as ``SyncVectorEnv`` gives them (tested). The autoreset ``step`` reads its
``info`` columns straight from the envs' fields (:func:`light_info_columns`), not from per-env
dicts. Speed in ``BENCHMARKS.md`` (issue 13).

Callers that schedule episodes themselves (training's collection, evaluation's chunks) use the
explicit interface instead of the autoreset: :meth:`LocalizeVectorEnv.reset_envs` and
:meth:`LocalizeVectorEnv.step_envs` (chosen envs, chosen seeds, per-env infos), over envs on
any maps (:meth:`LocalizeVectorEnv.of`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from uwloc.errors import UwlocError
from uwloc.sim.env import (
    LIGHT_INFO,
    MOVE,
    LocalizeEnv,
    PendingStep,
    advance_beliefs,
    observe_next,
)
from uwloc.sim.world import move_worlds


def batch_infos(infos: list[dict[str, Any]]) -> dict[str, Any]:
    """The vector-env ``info`` of per-env infos, as gymnasium's ``VectorEnv._add_info`` builds
    it one env at a time: per key an array (dtype of the first value: a scalar's type, an
    array's dtype, else ``object``) and a ``_key`` mask of the envs that have it; keys in order
    of first appearance. Nested dicts and ``final_obs`` are left to gymnasium (none here)."""
    n = len(infos)
    out: dict[str, Any] = {}
    everywhere = set(infos[0]).intersection(*infos[1:])  # usually all but "fix"
    scalars = _scalar_columns(infos, [k for k in infos[0] if k in everywhere])
    order = dict.fromkeys(infos[0])
    for info in infos[1:]:
        if not order.keys() >= info.keys():  # a key the earlier envs lack ("fix")
            for key in info:
                order.setdefault(key)
    everyone = np.ones(n, dtype=np.bool_)
    for key in order:
        if key in scalars:
            out[key], out[f"_{key}"] = scalars[key], everyone.copy()
            continue
        if key in everywhere:
            present: list[int] | None = None
            values = [info[key] for info in infos]
        else:
            present = [i for i, info in enumerate(infos) if key in info]
            values = [infos[i][key] for i in present]
        out[key], out[f"_{key}"] = _column(key, values, present, n)
    return out


def _scalar_columns(infos: list[dict[str, Any]], keys: list[str]) -> dict[str, np.ndarray]:
    """The keys that every env has and whose first value is a Python scalar, as ``_column``
    builds them, one ``np.array`` call per scalar type instead of one per key."""
    by_type: dict[type, list[str]] = {}
    for key in keys:
        kind = type(infos[0][key])
        if kind in (int, float, bool):
            by_type.setdefault(kind, []).append(key)
    out: dict[str, np.ndarray] = {}
    for kind, group in by_type.items():
        table = np.array([[info[k] for k in group] for info in infos], dtype=np.dtype(kind))
        if table.shape != (len(infos), len(group)):
            continue  # a value that is no scalar: these keys go one by one
        for j, key in enumerate(group):
            out[key] = table[:, j].copy()
    return out


def _column(key: str, values: list[Any], present: list[int] | None,
            n: int) -> tuple[np.ndarray, np.ndarray]:
    """One key's array and mask; ``present`` lists the envs that have it (None: all)."""
    first = values[0]
    if key == "final_obs" or isinstance(first, dict):
        raise UwlocError(f"batch_infos: nested info field {key!r} is not supported")
    index = range(n) if present is None else present
    if type(first) in (int, float, bool) or isinstance(first, np.number):
        dtype, shape = np.dtype(type(first)), (n,)
    elif isinstance(first, np.ndarray):
        dtype, shape = first.dtype, (n, *first.shape)
    else:
        dtype, shape = None, (n,)
    if dtype is None:
        array = np.full(n, None, dtype=object)
        for i, v in zip(index, values, strict=True):
            array[i] = v
    else:
        array = _stacked(values, dtype, shape) if present is None else None
        if array is None:  # some envs lack the key, or shapes differ: one by one
            array = np.zeros(shape, dtype=dtype)
            for i, v in zip(index, values, strict=True):
                array[i] = v
    if present is None:
        mask = np.full(n, True)
    else:
        mask = np.zeros(n, dtype=np.bool_)
        mask[present] = True
    return array, mask


def _stacked(values: list[Any], dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray | None:
    """``values`` as one array of ``shape``, or None where they do not stack to it."""
    try:
        array = np.array(values, dtype=dtype)
    except ValueError:
        return None
    return array if array.shape == shape else None


# The light info's keys in the order of ``LocalizeEnv._info``, by the column each comes in.
_FLOAT_KEYS = ("cost", "risk_spent", "floor_ahead", "sim_time")
_BOOL_KEYS = ("collided", "success", "timeout", "belief_recovered", "final_approach")
_INT_KEYS = ("localizations", "steps", "max_steps")
_INFO_ORDER = ("cost", "collided", "success", "failure", "timeout", "localizations",
               "risk_spent", "steps", "max_steps", "true_pose", "belief_mean",
               "belief_recovered", "command", "final_approach", "p_hat", "d_hat", "floor_ahead",
               "start", "goal", "sim_time")
_MASK_KEYS = tuple(f"_{key}" for key in _INFO_ORDER)
# a light info key this module does not know (added to the env since): the per-env dicts
DIRECT_INFO = set(_INFO_ORDER) == set(LIGHT_INFO)


def light_info_columns(envs: Sequence[LocalizeEnv], steps: Sequence[PendingStep | None],
                       obs: np.ndarray) -> dict[str, Any]:
    """:func:`batch_infos` of the envs' light infos after a step (``None``: the env was just
    reset), read straight from the envs' fields: one ``np.array`` call per dtype instead of a
    dict of fresh arrays per env and a column per key from those. ``obs`` (n, 2) are the envs'
    new observations (``p_hat``, ``d_hat``). What ``LocalizeEnv._info`` says, bit for bit,
    dtypes and key order included (tested against gymnasium's ``SyncVectorEnv``)."""
    n = len(envs)
    scalars: list[float] = []  # flat (a list of tuples costs numpy twice the time)
    bools: list[bool] = []
    ints: list[int] = []
    failures = []
    for env, st in zip(envs, steps, strict=True):
        failure, success, timeout = ("", False, False) if st is None else (
            st.failure, st.success, st.truncated)
        world = env.world
        scalars += (1.0 if failure else 0.0, env.risk_spent, env.floor_ahead, world.time,
                    world.scene.map.cruise_depth, world.heading)  # (world.depth, inlined)
        bools += (failure in ("collision", "out_of_bounds"), success, timeout,
                  env.belief.recovered, env._command[1])
        ints += (env.localizations, env.steps, env.max_steps)
        failures.append(failure)
    # the (n, 2) columns: one C call each over the envs' arrays; the scalar columns as rows
    # of one transposed table (each key its own row: fresh, contiguous, nothing shared)
    table = np.array(scalars, dtype=np.float64).reshape(n, -1).T.copy()
    columns: dict[str, np.ndarray] = dict(zip(_FLOAT_KEYS, table, strict=False))
    pose = np.empty((n, 4))
    pose[:, :2] = [env.world.position for env in envs]
    pose[:, 2:] = table[len(_FLOAT_KEYS):].T
    columns["true_pose"] = pose
    columns["belief_mean"] = np.array([env.belief.mean for env in envs], dtype=np.float64)
    columns["command"] = np.array([env._command[0] for env in envs], dtype=np.float64)
    columns["start"] = np.array([env._start_xy for env in envs], dtype=np.float64)
    columns["goal"] = np.array([env.goal.position for env in envs], dtype=np.float64)
    columns.update(zip(_BOOL_KEYS, np.array(bools, dtype=np.bool_).reshape(n, -1).T.copy(),
                       strict=True))
    columns.update(zip(_INT_KEYS, np.array(ints, dtype=np.int64).reshape(n, -1).T.copy(),
                       strict=True))
    columns["failure"] = np.empty(n, dtype=object)
    columns["failure"][:] = failures
    columns["p_hat"], columns["d_hat"] = (obs[:, 0].astype(np.float64),
                                          obs[:, 1].astype(np.float64))
    out: dict[str, Any] = {}
    masks = np.ones((len(_INFO_ORDER), n), dtype=np.bool_)  # a mask of its own per key
    for key, mask_key, mask in zip(_INFO_ORDER, _MASK_KEYS, masks, strict=True):
        out[key], out[mask_key] = columns[key], mask
    extra: dict[str, list[int]] = {}  # the step's own fields ("fix"), in order of appearance
    for i, st in enumerate(steps):
        if st is not None and st.extra:
            for key in st.extra:
                extra.setdefault(key, []).append(i)
    for key, present in extra.items():
        values = [steps[i].extra[key] for i in present]  # type: ignore[union-attr]
        out[key], out[f"_{key}"] = _column(key, values, None if len(present) == n else present,
                                           n)
    return out


# At most this many particles per env, the vector env batches its steps' phases across envs
# (measured in BENCHMARKS.md, issue 13); beyond, it steps each env whole.
BATCH_PARTICLES = 4000


class LocalizeVectorEnv(VectorEnv):
    """``num_envs`` :class:`LocalizeEnv` episodes stepped in one process.

    Two interfaces over the same envs:

    - gymnasium's :meth:`reset` and :meth:`step`: every env at once, ``NEXT_STEP`` autoreset,
      the batched ``info`` dict (what ``gym.make_vec`` clients expect);
    - the explicit one, for callers that schedule episodes themselves (training's collection,
      evaluation's chunks): :meth:`reset_envs` resets chosen envs with chosen seeds (and
      options), :meth:`step_envs` steps only chosen envs; both return arrays for those envs
      and their light per-env ``info`` dicts, and never reset an env on their own (an ended
      env waits for :meth:`reset_envs`; stepping it raises).

    Either way an env's episode is the single env's for the same seed, bit for bit (tested).
    :meth:`of` wraps envs built elsewhere, on different maps too: the filter's batched calls
    read each env's own map (a family's members included) in the same calls.
    """

    metadata = {**LocalizeEnv.metadata,  # noqa: RUF012 - gymnasium's convention
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise UwlocError(f"num_envs must be a positive integer, got {num_envs!r}")
        self._adopt([LocalizeEnv(**kwargs) for _ in range(num_envs)])

    @classmethod
    def of(cls, envs: Sequence[LocalizeEnv]) -> LocalizeVectorEnv:
        """A vector env over existing ``envs`` (any maps; spaces are the first env's)."""
        envs = list(envs)
        if not envs or not all(isinstance(e, LocalizeEnv) for e in envs):
            raise UwlocError("LocalizeVectorEnv.of needs a non-empty list of LocalizeEnv")
        venv = cls.__new__(cls)
        venv._adopt(envs)
        return venv

    def _adopt(self, envs: list[LocalizeEnv]) -> None:
        num_envs = len(envs)
        self.num_envs = num_envs
        self.envs = envs
        first = self.envs[0]
        self.render_mode = first.render_mode
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._obs = np.zeros((num_envs, 2), dtype=np.float32)
        self._rewards = np.zeros(num_envs)
        self._terminated = np.zeros(num_envs, dtype=bool)
        self._truncated = np.zeros(num_envs, dtype=bool)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        # one batched call per phase pays with few particles; with many, the compiled work
        # dominates and runs faster on one belief's arrays at a time, hot in cache
        self.batched = max(e.config.n_particles for e in envs) <= BATCH_PARTICLES

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; an int seed gives env ``i`` the seed ``seed + i``."""
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise UwlocError(f"reset: {len(seeds)} seeds for {self.num_envs} envs")
        obs, infos = self.reset_envs(range(self.num_envs), seeds, options)
        return obs, batch_infos(infos)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """One step of every env, each phase of :meth:`LocalizeEnv.step` for all envs at once
        (the filter's in one compiled call); an env whose episode ended last step is
        reset instead (reward 0, not terminated)."""
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise UwlocError(f"step: expected {self.num_envs} actions, got shape "
                             f"{actions.shape}")
        infos = self._advance(list(range(self.num_envs)), actions.tolist(),
                              self._autoreset.tolist(), columns=True)
        return (self._obs.copy(), self._rewards.copy(), self._terminated.copy(),
                self._truncated.copy(), infos if isinstance(infos, dict) else batch_infos(infos))

    # ------------------------------------------------------------------ explicit API
    def reset_envs(self, indices: Iterable[int], seeds: Sequence[int | None],
                   options: dict[str, Any] | Sequence[dict[str, Any] | None] | None = None,
                   ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """Start a new episode in envs ``indices`` with ``seeds`` (one each) and ``options``
        (one dict for all, or one per env): their first observations (k, 2) and infos."""
        index = self._indices(indices, "reset_envs")
        seeds = list(seeds)
        if len(seeds) != len(index):
            raise UwlocError(f"reset_envs: {len(seeds)} seeds for {len(index)} envs")
        if options is None or isinstance(options, dict):
            per_env = [options] * len(index)
        else:
            per_env = list(options)
            if len(per_env) != len(index):
                raise UwlocError(f"reset_envs: {len(per_env)} options for {len(index)} envs")
        envs = [self.envs[i] for i in index]
        for env, s, opt in zip(envs, seeds, per_env, strict=True):
            env._begin_reset(s, opt)
        observe_next(envs)
        infos = []
        for i, env in zip(index, envs, strict=True):
            self._obs[i], info = env._end_reset()
            infos.append(info)
        self._autoreset[index] = False
        return self._obs[index], infos

    def step_envs(self, indices: Iterable[int], actions: Any,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                             list[dict[str, Any]]]:
        """One step of envs ``indices`` with ``actions`` (one each), the others untouched:
        observations (k, 2), rewards, terminated, truncated (k,) and the k infos."""
        index = self._indices(indices, "step_envs")
        actions = np.asarray(actions)
        if actions.shape != (len(index),):
            raise UwlocError(f"step_envs: expected {len(index)} actions, got shape "
                             f"{actions.shape}")
        infos = self._advance(index, actions.tolist(), [False] * len(index))
        return (self._obs[index], self._rewards[index], self._terminated[index],
                self._truncated[index], infos)

    def _indices(self, indices: Iterable[int], where: str) -> list[int]:
        index = [int(i) for i in indices]
        if len(set(index)) != len(index) or any(not 0 <= i < self.num_envs for i in index):
            raise UwlocError(f"{where}: env indices must be distinct, in [0, {self.num_envs}), "
                             f"got {index}")
        return index

    # ------------------------------------------------------------------ stepping
    def _advance(self, index: list[int], actions: list[int], resets: list[bool],
                 columns: bool = False) -> list[dict[str, Any]] | dict[str, Any]:
        """Step envs ``index`` (or reset those flagged in ``resets``), writing their outputs
        into the arrays; the ended ones are flagged for gymnasium's autoreset. The infos: per
        env, or (``columns``, where the light infos can be read directly) the batched dict."""
        if self.batched:
            infos = self._step_batched(index, actions, resets, columns and self._direct_info())
        else:
            infos = self._step_each(index, actions, resets)
        self._autoreset[index] = self._terminated[index] | self._truncated[index]
        return infos

    def _step_each(self, index: list[int], actions: list[int],
                   resets: list[bool]) -> list[dict[str, Any]]:
        """The envs one after another, each whole step at once (many particles: each belief's
        arrays stay in cache through its step)."""
        infos = []
        for i, action, reset in zip(index, actions, resets, strict=True):
            env = self.envs[i]
            if reset:
                self._obs[i], info = env.reset()
                self._rewards[i] = 0.0
                self._terminated[i] = self._truncated[i] = False
            else:
                self._obs[i], self._rewards[i], self._terminated[i], self._truncated[i], info = (
                    env.step(int(action)))
            infos.append(info)
        return infos

    def _direct_info(self) -> bool:
        """Can the light infos be read straight from the envs (:func:`light_info_columns`)?
        Not with heavy infos, an optional key (``floor_lm``: the columns read
        :data:`LIGHT_INFO` only) or a window to draw after each step."""
        return DIRECT_INFO and not any(e.heavy_info or e.config.floor_lm
                                       or e.render_mode == "human" for e in self.envs)

    def _step_batched(self, index: list[int], actions: list[int], resets: list[bool],
                      columns: bool = False) -> list[dict[str, Any]] | dict[str, Any]:
        envs = [self.envs[i] for i in index]
        movers = []  # the worlds move together, once every action has been checked
        for env, action, reset in zip(envs, actions, resets, strict=True):
            if not reset:
                env._check_action(action)
                if action == MOVE:
                    movers.append(env)
        moved = iter(move_worlds([env.world for env in movers],
                                 [env._command[0] for env in movers]))
        steps: list[PendingStep | None] = []
        for env, action, reset in zip(envs, actions, resets, strict=True):
            if reset:
                env._begin_reset(None, None)
                steps.append(None)
            else:
                steps.append(env._begin_step(int(action),
                                             next(moved) if action == MOVE else None))
        stepped = [(env, st) for env, st in zip(envs, steps, strict=True) if st is not None]
        advance_beliefs([env for env, _ in stepped], [st for _, st in stepped])
        for env, st in stepped:
            env._settle(st)
        observe_next([env for env, st in zip(envs, steps, strict=True)
                      if st is None or st.observe])
        if columns:  # what _end_reset and _end_step give, less the per-env info dicts
            obs = np.array([env._obs for env in envs])  # one assignment per array, not per env
            self._obs[index] = obs
            self._rewards[index] = [0.0 if st is None else st.reward for st in steps]
            self._terminated[index] = [st is not None and st.terminated for st in steps]
            self._truncated[index] = [st is not None and st.truncated for st in steps]
            return light_info_columns(envs, steps, obs)
        infos = []
        for i, env, st in zip(index, envs, steps, strict=True):
            if st is None:
                self._obs[i], info = env._end_reset()
                self._rewards[i] = 0.0
                self._terminated[i] = self._truncated[i] = False
            else:
                self._obs[i], self._rewards[i], self._terminated[i], self._truncated[i], info = (
                    env._end_step(st))
            infos.append(info)
        return infos

    def render(self) -> tuple[np.ndarray, ...] | None:
        if self.render_mode != "rgb_array":
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
