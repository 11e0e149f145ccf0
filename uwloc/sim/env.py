"""``uwloc/Localize-v0``: the paper's Algorithm 1 as a gymnasium environment.

The environment is the world plus the robot's own autonomy stack (navigator and particle
filter). The agent chooses MOVE (0) or LOCALIZE (1) and sees only ``[p_hat, d_hat]``, computed
from the belief alone (terminal observations included).

``info`` is light by default: costs, outcome, true pose, belief mean and scalars (see
:data:`LIGHT_INFO`). The heavy per-step fields (:data:`HEAVY_INFO`: particles, weights, collided
flags, the planned path, the move's probe sweep and the surfacing trajectory) cost copies that
no planner reads, so they come on demand: ``LocalizeEnv(full_info=True)``, the
:meth:`LocalizeEnv.full_info` context manager (recording uses it), or :meth:`LocalizeEnv.details`
for the current state.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from uwloc.config import from_dict
from uwloc.errors import UwlocError
from uwloc.estimation.features import Goal
from uwloc.estimation.lm_floor import Lattice, LMFloor, RouteTree
from uwloc.estimation.lookahead import RouteRisk, route_fix_risk
from uwloc.estimation.noise import FixModel, FixNoise, MotionModel, MotionNoise
from uwloc.estimation.particle_filter import FilterConfig, ParticleBelief, advance, assess
from uwloc.sim.assembly import GeometryConfig, MapAssets, load_assets
from uwloc.sim.maps import Cell, GridMap, family_members, load_map, member_index
from uwloc.sim.navigation import Navigator, route_tree_arrays
from uwloc.sim.render import TopDownRenderer, Window, pixel_centres, pixels_per_metre
from uwloc.sim.scene import VehicleConfig
from uwloc.sim.tasks import draw_task
from uwloc.sim.world import MoveResult, World

MOVE, LOCALIZE = 0, 1
RENDER_FPS = 10
# What every step's info carries ("fix" only after a LOCALIZE) ...
LIGHT_INFO = ("cost", "collided", "success", "failure", "timeout", "localizations", "steps",
              "max_steps", "true_pose", "belief_mean", "belief_recovered", "command",
              "final_approach", "p_hat", "d_hat", "risk_spent", "floor_ahead", "start", "goal",
              "sim_time")
# ... with EnvConfig.floor_lm (a value iteration per new goal, about 1.5 ms on a harbour) ...
OPTIONAL_INFO = ("floor_lm",)
# ... and what it adds on demand ("sweep" after a MOVE, "surfacing" after a LOCALIZE).
HEAVY_INFO = ("particles", "weights", "particles_collided", "path", "sweep", "surfacing")


class UnknownEnvOption(UwlocError, TypeError):
    """An unknown keyword to the env: a :class:`UwlocError` for the CLI, and a ``TypeError``
    like any Python call with a bad keyword (Stable-Baselines3 and gymnasium retry on it)."""


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an episode distribution; defaults follow the paper (Table I)."""

    map: str = "train"
    n_particles: int = 100
    max_steps: int | None = None  # None: three times the initial path plus 20
    world_motion: MotionNoise = field(default_factory=MotionNoise)
    world_fix: FixNoise = field(default_factory=FixNoise)
    filter_motion: MotionNoise | None = None  # None: the robot assumes the world's model
    filter_fix: FixNoise | None = None
    reward_localize: float = -1.0
    reward_move: float = 0.0
    reward_goal: float = 0.0
    reward_fail: float = 0.0  # BaseRL: -256
    goal_radius: float = 0.6  # cells
    min_path_steps: float = 50.0  # drawn tasks: start and goal at least this far apart
    resample_threshold: float = 0.5
    # the filter's draw of motion outcomes: "independent" or "stratified" (FilterConfig)
    propagation: str = "independent"
    start: Cell | None = None  # override the map's start cell (row, col)
    goal: Cell | None = None
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    # info["floor_lm"], the drift-aware floor (uwloc.estimation.lm_floor; shield=lm reads it):
    # solved once per new goal, which costs chesapeake's env about 15 % of its steps per second
    floor_lm: bool = False

    def __post_init__(self) -> None:
        if self.max_steps is not None and (not isinstance(self.max_steps, int)
                                           or self.max_steps < 1):
            raise UwlocError(f"EnvConfig.max_steps must be a positive integer, got "
                             f"{self.max_steps!r}")
        if not self.goal_radius > 0:
            raise UwlocError("EnvConfig.goal_radius must be positive")
        for name in ("start", "goal"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, (int(value[0]), int(value[1])))
        FilterConfig(self.n_particles, self.resample_threshold, self.propagation)  # validates
        if self.propagation == "stratified" and self.assumed_motion.kind == "gaussian":
            raise UwlocError("EnvConfig.propagation=stratified stratifies a discrete motion "
                             "model's outcomes; the filter's motion model is gaussian")

    @property
    def assumed_motion(self) -> MotionNoise:
        return self.filter_motion or self.world_motion

    @property
    def assumed_fix(self) -> FixNoise:
        return self.filter_fix or self.world_fix


def make_config(config: EnvConfig | dict[str, Any] | None = None, **kwargs: Any) -> EnvConfig:
    """An :class:`EnvConfig` from a config, a dict and/or keyword overrides.

    Noise fields also take a preset name (``world_motion="gaussian"``, ``world_fix="pattern"``).
    """
    data: dict[str, Any] = {}
    if isinstance(config, EnvConfig):
        from uwloc.config import to_dict

        data = to_dict(config)
    elif isinstance(config, dict):
        data = dict(config)
    data.update(kwargs)
    for key in ("world_motion", "filter_motion", "world_fix", "filter_fix"):
        if isinstance(data.get(key), str):
            data[key] = {"kind": data[key]}
        elif isinstance(data.get(key), (MotionNoise, FixNoise)):
            from uwloc.config import to_dict

            data[key] = to_dict(data[key])
    if isinstance(data.get("map"), GridMap):
        raise UwlocError("EnvConfig.map takes a map name or path")
    data["map"] = str(data.get("map", "train"))
    return from_dict(EnvConfig, data, "env")


@dataclass
class _MapBinding:
    """One map's share of an env: what ``_bind`` switches between in a family."""

    map: GridMap
    assets: MapAssets
    world: World
    belief: ParticleBelief
    navigator: Navigator


def observe_next(envs: Sequence[LocalizeEnv]) -> None:
    """``o_{t+1}`` of each env: its next command from the belief mean, then the ``p_hat`` of
    all of them in one batched call (``assess``), then ``d_hat``."""
    commands = [env._plan_next() for env in envs]
    p_hats = assess([env.belief for env in envs], [u for u, _ in commands],
                    [env.goal for env in envs], [final for _, final in commands])
    for env, p_hat in zip(envs, p_hats.tolist(), strict=True):
        env._obs = np.array([p_hat, env._observed()], dtype=np.float32)


def advance_beliefs(envs: Sequence[LocalizeEnv], steps: Sequence[PendingStep]) -> None:
    """The belief side of each env's MOVE (predict, and condition on survival), for all of
    them in one batched call (``advance``); LOCALIZE steps have done theirs."""
    moving = [(env, st) for env, st in zip(envs, steps, strict=True) if st.move is not None]
    if moving:
        advance([env.belief for env, _ in moving], [st.command for _, st in moving],
                [env.goal for env, _ in moving], [st.survive for _, st in moving])


@dataclass
class PendingStep:
    """One step in the making, handed between the phases of :meth:`LocalizeEnv.step`."""

    move: MoveResult | None = None  # what the world did on a MOVE
    command: np.ndarray | None = None  # the command moved
    survive: bool = False  # a MOVE that neither failed nor reached the goal
    success: bool = False
    failure: str = ""
    reward: float = 0.0
    terminated: bool = False
    truncated: bool = False
    observe: bool = False  # the episode goes on: assess the next move
    extra: dict[str, Any] = field(default_factory=dict)  # fix, sweep, surfacing


class LocalizeEnv(gym.Env):
    """Move or localize? A vehicle among rocks, its particle filter and its navigator."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"],
                                          "render_fps": RENDER_FPS}

    def __init__(self, config: EnvConfig | dict[str, Any] | None = None, *,
                 render_mode: str | None = None, full_info: bool = False,
                 **kwargs: Any) -> None:
        known = {f.name for f in EnvConfig.__dataclass_fields__.values()}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise UnknownEnvOption(f"env: unknown field(s) {', '.join(unknown)} "
                                   f"(known: {', '.join(sorted(known))}, render_mode, full_info)")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UwlocError(f"env: render_mode must be one of "
                             f"{self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.heavy_info = bool(full_info)
        self.config = make_config(config, **kwargs)
        cfg = self.config
        # a family (``gen:0-63``) binds one member per episode, chosen from the episode seed
        self.family = family_members(cfg.map)
        self._bindings: dict[str, _MapBinding] = {}
        self._bind(self.family[0])
        gmap = self.map
        self.action_space = gym.spaces.Discrete(2)
        self.observation_space = gym.spaces.Box(
            low=np.array([0.0, 0.0], dtype=np.float32),
            # d_hat is a path length in steps, never longer than the number of cells
            high=np.array([1.0, float(gmap.rock.size + 1)], dtype=np.float32),
            dtype=np.float32,
        )
        self.goal = Goal(np.zeros(2), cfg.goal_radius * gmap.cell_size)
        self._command = (np.zeros(2), False)
        self._obs = np.zeros(2, dtype=np.float32)
        self.start_cell: Cell = (0, 0)
        self.goal_cell: Cell = (0, 0)
        self.steps = 0
        self.localizations = 0
        self.risk_spent = 0.0  # the ledger: p_hat summed over the moves made
        self.max_steps = 1
        self._route_risk = RouteRisk(np.zeros(0))
        self._risk_route: np.ndarray | None = None  # the waypoints _route_risk belongs to
        self._lattices: dict[int, Lattice] = {}  # per map (id of its assets), recent
        self._lm_floors: dict[tuple[int, Cell], LMFloor] = {}  # per map and goal, recent
        self._lm_floor: LMFloor | None = None
        self._done = True
        self._start_xy = np.zeros(2)
        self._fixes: list[np.ndarray] = []
        self._renderer: TopDownRenderer | None = None
        self._window: Window | None = None

    def _bind(self, name: str) -> None:
        """Make map ``name`` the current one; its world, belief and navigator are built on
        first use and kept, so a family costs each member's assets once per env."""
        binding = self._bindings.get(name)
        if binding is None:
            cfg = self.config
            gmap = load_map(name)
            if cfg.start is not None or cfg.goal is not None:
                gmap = gmap.with_task(cfg.start or gmap.start, cfg.goal or gmap.goal)
            assets = load_assets(gmap, cfg.vehicle, cfg.geometry)
            cs = step = gmap.cell_size
            world_motion = MotionModel(cfg.world_motion, cs, step)
            # the same model when the robot assumes the truth: the world's draw then reuses the
            # outcomes the filter built for p_hat (a model keeps no state but that cache)
            assumed_motion = (world_motion if cfg.assumed_motion == cfg.world_motion
                              else MotionModel(cfg.assumed_motion, cs, step))
            world = World(assets.scene, world_motion, FixModel(cfg.world_fix, cs))
            belief = ParticleBelief(
                assets.field,
                assumed_motion,
                FixModel(cfg.assumed_fix, cs),
                FilterConfig(cfg.n_particles, cfg.resample_threshold, cfg.propagation),
            )
            binding = self._bindings[name] = _MapBinding(gmap, assets, world, belief,
                                                         Navigator(assets.planner))
        self.map, self.assets = binding.map, binding.assets
        self.world, self.belief, self.navigator = binding.world, binding.belief, binding.navigator

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._begin_reset(seed, options)
        observe_next([self])
        return self._end_reset()

    def _begin_reset(self, seed: int | None, options: dict[str, Any] | None) -> None:
        """A new episode up to its first observation (the caller assesses the first move)."""
        super().reset(seed=seed)
        if len(self.family) > 1:
            self._bind(self.family[member_index(len(self.family), seed, self.np_random)])
        rng_task, rng_motion, rng_fix, rng_filter = self.np_random.spawn(4)
        options = options or {}
        if "start" in options or "goal" in options:
            start = tuple(options.get("start") or self.map.start or ())
            goal = tuple(options.get("goal") or self.map.goal or ())
            if len(start) != 2 or len(goal) != 2:
                raise UwlocError("reset options need both 'start' and 'goal' as (row, col)")
            self.map.with_task(start, goal)  # type: ignore[arg-type]  # validates
        else:
            start, goal = draw_task(self.map, self.assets.planner, rng_task,
                                    self.config.min_path_steps)
        self.start_cell, self.goal_cell = start, goal  # type: ignore[assignment]
        self.navigator.set_goal(self.goal_cell)
        self.goal = Goal(self.navigator.goal_position,
                         self.config.goal_radius * self.map.cell_size)
        start_xy = self.map.cell_center(self.start_cell)
        self.navigator.replan(start_xy)
        first = self.navigator.remaining[min(1, len(self.navigator.remaining) - 1)] - start_xy
        self.world.reset(start_xy, float(np.arctan2(first[1], first[0])), rng_motion, rng_fix)
        self.belief.reset(start_xy, rng_filter)
        self.max_steps = self.config.max_steps or 3 * self.navigator.path_steps + 20
        self.steps = 0
        self.localizations = 0
        self.risk_spent = 0.0
        self._start_xy = start_xy
        self._fixes = []
        self._done = False

    def _end_reset(self) -> tuple[np.ndarray, dict[str, Any]]:
        info = self._info()
        if self.heavy_info:
            info.update(self.details())
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        step = self._begin_step(action)
        advance_beliefs([self], [step])
        self._settle(step)
        if step.observe:
            observe_next([self])
        return self._end_step(step)

    # The phases of a step: the vector env runs each for all of its envs, the filter's
    # (``advance``, ``assess``) in one batched call, so its episodes are the single env's.
    def _check_action(self, action: Any) -> None:
        if self._done:
            raise UwlocError("step() called on a finished episode; call reset() first")
        if action not in (MOVE, LOCALIZE) or isinstance(action, bool):
            raise UwlocError(f"action must be 0 (move) or 1 (localize), got {action!r}")

    def _begin_step(self, action: Any, moved: MoveResult | None = None) -> PendingStep:
        """Validate ``action``; for a MOVE, move the world (the belief is advanced next, by
        the caller); for a LOCALIZE, surface, condition the belief on the fix and replan.
        ``moved``: this MOVE's world move, made already (the vector env moves its worlds
        together, :func:`~uwloc.sim.world.move_worlds`, once it has checked the actions)."""
        if moved is None:
            self._check_action(action)
        cfg = self.config
        step = PendingStep()
        if int(action) == MOVE:
            self.risk_spent += float(self._obs[0])  # the p_hat the agent saw choosing MOVE
            u, final = self._command
            move = self.world.move(u) if moved is None else moved
            step.move, step.command = move, u
            if self.heavy_info:
                step.extra["sweep"] = move.probes.tolist()
            step.success = self._reached_goal(move)
            if not step.success:
                if move.collided:
                    step.failure = "collision"
                elif move.out_of_bounds:
                    step.failure = "out_of_bounds"
                elif final:
                    step.failure = "missed_goal"
            step.survive = not step.success and not step.failure
            step.reward = cfg.reward_move
        else:
            surf = self.world.surface()
            self.belief.update(surf.fix)
            self.navigator.replan(self.belief.mean)
            self.localizations += 1
            self._fixes.append(surf.fix)
            step.extra["fix"] = surf.fix.copy()
            if self.heavy_info:
                step.extra["surfacing"] = surf.trajectory
            step.reward = cfg.reward_localize
        return step

    def _settle(self, step: PendingStep) -> None:
        """After the belief has moved: advance the navigator, count, end the episode or not."""
        cfg = self.config
        if step.survive:
            self.navigator.advance()
        self.steps += 1
        step.terminated = step.success or bool(step.failure)
        if step.success:
            step.reward += cfg.reward_goal
        if step.failure:
            step.reward += cfg.reward_fail
        step.truncated = not step.terminated and self.steps >= self.max_steps
        self._done = step.terminated or step.truncated
        step.observe = not step.terminated
        if step.terminated:  # no next move to assess; d_hat still comes from the belief alone
            self._obs = np.array([0.0, self.navigator.steps_to_goal(self.belief.mean)],
                                 dtype=np.float32)

    def _end_step(self, step: PendingStep) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        info = self._info(success=step.success, failure=step.failure, timeout=step.truncated)
        info.update(step.extra)
        if self.heavy_info:
            info.update(self.details())
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), float(step.reward), step.terminated, step.truncated, info

    # ------------------------------------------------------------------ heavy info, render
    def details(self) -> dict[str, Any]:
        """The heavy state fields of ``info`` (fresh copies): particles, weights, collided
        flags and the planned path. Step-specific ones (``sweep``, ``surfacing``) only come
        through ``full_info``."""
        belief = self.belief
        return {
            "particles": belief.positions.copy(),
            "weights": belief.weights.copy(),
            "particles_collided": belief.collided.copy(),
            # a list of [x, y]: vector envs can batch infos whose paths differ in length
            "path": self.navigator.remaining.tolist(),
        }

    @contextmanager
    def full_info(self, enabled: bool = True) -> Iterator[LocalizeEnv]:
        """Within the block, every ``info`` carries the heavy fields too (recording)."""
        before = self.heavy_info
        self.heavy_info = enabled
        try:
            yield self
        finally:
            self.heavy_info = before

    def render(self) -> np.ndarray | None:
        """``rgb_array``: a top-down (H, W, 3) uint8 picture of rocks, water, the planned
        path, particles, fixes so far, the goal and the true pose. ``human``: the same picture
        in a window (a warning and nothing shown where there is no display)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode="
                            "'rgb_array' or 'human' to the env")
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = Window(self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None

    def _frame(self) -> np.ndarray:
        if self._renderer is None:
            scale = pixels_per_metre(self.map.size_m)
            w, h = self.map.size_m
            # sides rounded up to multiples of 16 (video encoders' macro blocks); the margin
            # beyond the map is drawn as rock, which it is to the collision field
            shape = (16 * max(1, math.ceil(h * scale / 16)), 16 * max(1, math.ceil(w * scale / 16)))
            centres = pixel_centres(shape, scale)
            rock = self.assets.field.distance(centres) < 0.0
            self._renderer = TopDownRenderer(rock, scale)
        fixes = np.array(self._fixes).reshape(-1, 2)
        return self._renderer.frame(self.navigator.remaining, self.belief.positions, fixes,
                                    self.goal.position, self.world.position)

    # ------------------------------------------------------------------ internals
    def _plan_next(self) -> tuple[np.ndarray, bool]:
        """The next command, from the belief mean (the first half of ``o_{t+1}``)."""
        self._command = self.navigator.next_command(self.belief.mean)
        return self._command

    def _observed(self) -> float:
        """``d_hat`` of ``o_{t+1}`` (the caller assessed ``p_hat`` of the NEXT move): steps to
        go, from the belief alone; a new route's floor after a replan."""
        d_hat = self.navigator.steps_to_goal(self.belief.mean)
        if self.navigator.waypoints is not self._risk_route:  # replanned: a new route's floor
            self._risk_route = self.navigator.waypoints
            b = self.belief
            self._route_risk = RouteRisk(route_fix_risk(b.field, b.motion, self._risk_route,
                                                        b.spacing, self.goal))
            if self.config.floor_lm:
                self._lm_floor = self._lm_floor_of_goal()
        return d_hat

    def _lm_floor_of_goal(self) -> LMFloor:
        """The L-M floor towards the current goal: one per map and goal (the 8 most recent
        kept, each solved where it is read), on the map's lattice (the 4 most recent maps')."""
        key = (id(self.assets), self.goal_cell)
        solved = self._lm_floors.pop(key, None)
        if solved is None:
            b, gmap, nav = self.belief, self.map, self.navigator
            lattice = self._lattices.pop(id(self.assets), None) or Lattice.of(
                b.field, gmap.shape, gmap.cell_size)
            self._lattices[id(self.assets)] = lattice  # the most recent last
            assert nav.route is not None
            tree = RouteTree(*route_tree_arrays(nav.planner, nav.route), gmap.shape,
                             gmap.cell_size)
            solved = LMFloor(b.field, b.motion, tree, self.goal, b.spacing, lattice)
        self._lm_floors[key] = solved
        for cache, size in ((self._lm_floors, 8), (self._lattices, 4)):  # a few MB each
            while len(cache) > size:
                cache.pop(next(iter(cache)))
        return solved

    @property
    def floor_lm(self) -> float:
        """P(localizing before every move from now on fails), under the filter's model with
        the navigator's replanning after each fix, averaged over the particles
        (:mod:`uwloc.estimation.lm_floor`), from the belief side only."""
        if self._lm_floor is None:
            return 0.0
        return self._lm_floor.at(self.belief.positions, self.belief.weights)

    @property
    def floor_ahead(self) -> float:
        """The least risk still to spend on the planned route (fresh-fix risk of each move
        ahead, summed; :mod:`uwloc.estimation.lookahead`), from the belief side only."""
        return self._route_risk.floor_ahead(self.navigator.index)

    @property
    def next_fix_risk(self) -> float:
        """The next move's share of :attr:`floor_ahead`: its risk after a fresh fix."""
        return self._route_risk.of_move(self.navigator.index)

    def _reached_goal(self, move: MoveResult) -> bool:
        if move.first_hit == 0:  # no free probe
            return False
        # every probe lies within the move's length of its start: a goal farther than that
        # (plus its radius and a rounding margin) cannot be touched, and usually is not
        gx, gy = self.goal.position.tolist()
        sx, sy = move.start.tolist()
        reach = math.hypot(move.dx, move.dy) + self.goal.radius
        if math.hypot(sx - gx, sy - gy) > reach * (1.0 + 1e-9) + 1e-9:
            return False
        off = move.probes[: move.first_hit] - self.goal.position
        return bool(((off * off).sum(axis=1) <= self.goal.radius**2).any())

    def _info(self, success: bool = False, failure: str = "",
              timeout: bool = False) -> dict[str, Any]:
        """The light ``info`` (:data:`LIGHT_INFO`); fresh objects every call, as gymnasium's
        checker demands."""
        u, final = self._command
        return {
            "cost": 1.0 if failure else 0.0,
            "collided": failure in ("collision", "out_of_bounds"),
            "success": success,
            "failure": failure,
            "timeout": timeout,
            "localizations": self.localizations,
            "risk_spent": self.risk_spent,
            "steps": self.steps,
            "max_steps": self.max_steps,
            "true_pose": self.world.pose,
            "belief_mean": self.belief.mean.copy(),
            "belief_recovered": self.belief.recovered,
            "command": np.array(u, dtype=float),
            "final_approach": final,
            "p_hat": float(self._obs[0]),
            "d_hat": float(self._obs[1]),
            "floor_ahead": self.floor_ahead,
            "start": self._start_xy.copy(),
            "goal": self.goal.position.copy(),
            "sim_time": self.world.time,
            **({"floor_lm": self.floor_lm} if self.config.floor_lm else {}),
        }
