"""``split=map``: a map's budget split over its routes (``uwloc.planners.budget_split``)."""

from __future__ import annotations

import numpy as np
import pytest
from toy import Corridor, toy_config  # tests/toy.py

from uwloc.errors import UwlocError
from uwloc.planners import budget_split as split_module
from uwloc.planners.base import LOCALIZE, MOVE, make_batch, make_planner
from uwloc.planners.budget_split import BudgetSplit, budget_split, split_level
from uwloc.planners.rl_policy import RLPlanner, Spec, parse_spec
from uwloc.rl.sac import DiscreteSAC
from uwloc.sim.env import make_config


def test_the_level_makes_the_mean_budget_the_target() -> None:
    floors = np.array([0.0, 0.0, 0.3, 0.3])
    # mean(max(b, F)) = (2 b + 0.6) / 4 = 0.2 at b = 0.1
    assert split_level(floors, 0.2) == pytest.approx(0.1)
    assert split_level(floors, 0.5) == pytest.approx(0.5)  # above every floor: b = target
    assert split_level(floors, 0.15) == 0.0  # the floors alone cost 0.15: infeasible
    assert split_level(floors, 0.1) == 0.0
    rng = np.random.default_rng(0)
    for _ in range(50):
        f = rng.uniform(0, 0.6, size=rng.integers(1, 40)) ** 2
        t = float(rng.uniform(0.01, 0.5))
        b = split_level(f, t)
        assert np.maximum(b, f).mean() == pytest.approx(t) if b > 0 else f.mean() >= t
    with pytest.raises(UwlocError, match="no route floors"):
        split_level(np.zeros(0), 0.1)


def test_each_route_gets_at_least_its_floor() -> None:
    split = BudgetSplit(0.2, 0.1, np.array([0.0, 0.3]))
    assert split.feasible
    assert split.episode_budget(0.02) == 0.1 and split.episode_budget(0.3) == 0.3
    assert split.spares(0.02) and not split.spares(0.1) and not split.spares(0.3)
    infeasible = BudgetSplit(0.1, 0.0, np.array([0.2]))
    assert not infeasible.feasible and infeasible.episode_budget(0.2) == 0.2


def test_spec_parsing_and_errors() -> None:
    assert parse_spec("riskrl", "c=0.2,shield=lm,split=map") == Spec(None, 0.2, "lm", True, None)
    assert parse_spec("riskrl", "c=0.2,split=0") == Spec(None, 0.2, "", False, None)
    with pytest.raises(UwlocError, match="split must be 0 or map"):
        parse_spec("riskrl", "c=0.2,split=yes")
    assert parse_spec("riskrl", "c=0.2,split=map,margin=0.01").margin == 0.01
    assert parse_spec("riskrl", "c=0.2,threshold=0.7").threshold == 0.7
    assert make_planner("riskrl:c=0.2,threshold=0.7").policy.threshold == 0.7  # type: ignore[attr-defined]
    assert make_planner("riskrl:c=0.2").policy.threshold != 0.7  # type: ignore[attr-defined]
    with pytest.raises(UwlocError, match=r"threshold must lie in \(0, 1\)"):
        parse_spec("riskrl", "c=0.2,threshold=1")
    for bad, message in (("margin=0.01", "add split=map"), ("split=map,margin=x", "a number"),
                         ("split=map,margin=-0.1", r"\[0, 1\)")):
        with pytest.raises(UwlocError, match=message):
            parse_spec("riskrl", f"c=0.2,{bad}")
    # the env must compute info["floor_lm"], before any episode
    with pytest.raises(UwlocError, match="floor_lm=true"):
        make_planner("riskrl:c=0.2,split=map", env_config=make_config(map="train"))
    with pytest.raises(UwlocError, match="env config"):
        budget_split(None, 0.2)
    with pytest.raises(UwlocError, match="margin"):
        budget_split(make_config(map="train"), 0.1, margin=0.1)


def test_the_map_floors_come_from_the_envs_own_task_draw() -> None:
    """On a generated map the tasks differ, so do their floors; the draw is deterministic and
    cached per config; ``train`` has one task, so one floor."""
    cfg = make_config(map="gen:3", n_particles=30, floor_lm=True)
    split = budget_split(cfg, 0.3, tasks=12)
    assert split.floors.shape == (12,) and (split.floors >= 0).all()
    assert np.unique(split.floors).size > 1
    assert budget_split(cfg, 0.3, tasks=12).floors is split.floors  # cached
    mean = np.maximum(split.level, split.floors).mean()
    assert mean == pytest.approx(0.28) if split.feasible else split.floors.mean() >= 0.28
    train = budget_split(make_config(map="train", n_particles=30), 0.2, tasks=3).floors
    assert np.unique(train).size == 1


def test_the_policy_plays_each_episode_at_its_share() -> None:
    """The planner reads the episode's first ``floor_lm``, gives the policy's budget inputs and
    the shield that share, alone and batched; an info without ``floor_lm`` is refused."""
    cfg = toy_config(**{"sac.init_localize_prob": 0.01, "features.budget": True,
                        "features.d_periods": [], "constraint.c_range": [0.05, 0.5]})
    agent = DiscreteSAC(cfg.features.dim, cfg.net, cfg.sac, cfg.constraint)
    split = BudgetSplit(0.2, 0.1, np.array([0.0, 0.3]))
    planner = RLPlanner(agent.policy(cfg.features), "split", c_hat=0.2, shield="lm",
                        split=split)
    env = Corridor(width=0, drift=0.05, length=20)  # every move risks 0.1
    obs, info = env.reset(seed=0)
    easy, hard = ({**info, "floor_ahead": 0.0, "floor_lm": f} for f in (0.0, 0.3))
    planner.reset(0)
    planner.act(obs, easy)
    assert planner.episode_c == 0.1
    assert planner._state is not None and planner._state.tracker.c_hat[0] == np.float32(0.1)
    planner.reset(1)
    # the hard route: its share is its floor, so it plays static:1 (M, L, M, L, ...)
    played = [planner.act(obs, hard) for _ in range(4)]
    assert played == [MOVE, LOCALIZE, MOVE, LOCALIZE] and planner.episode_c == 0.3
    batch = planner.batch(2)
    batch.reset([0, 1], [0, 1])
    actions = [batch.act([0, 1], np.stack([obs, obs]), [easy, hard])[1] for _ in range(4)]
    assert list(batch._c) == [0.1, 0.3] and actions == [MOVE, LOCALIZE, MOVE, LOCALIZE]
    assert batch._state.tracker.c_hat.tolist() == pytest.approx([0.1, 0.3])
    assert batch.act([0], obs[None], [{**easy, "floor_lm": 0.3}])[0] in (MOVE, LOCALIZE)
    assert batch._c[0] == 0.1  # the share is fixed at the episode's start
    planner.reset(2)
    with pytest.raises(UwlocError, match="floor_lm"):
        planner.act(obs, {k: v for k, v in easy.items() if k != "floor_lm"})


def test_the_shipped_policy_splits_the_maps_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(split_module, "SPLIT_TASKS", 12)  # the draw of the test above
    cfg = make_config(map="gen:3", n_particles=30, floor_lm=True)
    planner = make_planner("riskrl:c=0.3,shield=lm,split=map", env_config=cfg)
    assert isinstance(planner, RLPlanner) and planner.split is not None
    assert planner.split.c_hat == 0.3
    tighter = make_planner("riskrl:c=0.3,shield=lm,split=map,margin=0.1", env_config=cfg)
    assert isinstance(tighter, RLPlanner) and tighter.split is not None
    floors = planner.split.floors
    for p, margin in ((planner, split_module.SPLIT_MARGIN), (tighter, 0.1)):
        assert p.split is not None
        assert p.split.level == split_level(floors, 0.3 - margin)
    assert make_batch("riskrl:c=0.3,shield=lm,split=map", 3, env_config=cfg) is not None


def test_a_chunk_on_the_vector_env_gives_the_per_episode_rows(monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    """The batched adapter splits as the one-env planner does: the same rows, timing aside,
    on a map whose routes differ (some strict, some with budget to spend)."""
    from uwloc.eval import worker
    from uwloc.eval.plan import Setting, grid_plan

    monkeypatch.setattr(split_module, "SPLIT_TASKS", 12)
    setting = Setting("g3", {"map": "gen:3", "n_particles": 30, "max_steps": 80,
                             "floor_lm": True})
    plan = grid_plan(["riskrl:c=0.15,shield=lm,split=map"], [setting], 6, seed=7)
    tasks = plan.tasks()
    untimed = [[{k: v for k, v in r.items() if not k.startswith("decision_ms")} for r in rows]
               for rows in (worker.run_chunk(tasks), worker.run_chunk(tasks, batched=False))]
    assert untimed[0] == untimed[1]


def test_the_split_keeps_the_maps_mean_budget_where_a_budget_per_episode_overruns_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``gen:3``'s routes are either easy (floors ~0.03) or hard (0.3-0.9; mean floor ~0.27).
    At c_hat 0.35 a budget kept per episode spends 0.35 on the easy ones and the floor on the
    hard ones: its mean ledger (the predicted failure) overruns c_hat. The split pays for the
    hard routes with the easy ones: on the same episodes its ledger is lower by far more than
    its standard error, and within c_hat plus noise."""
    from uwloc.eval import worker
    from uwloc.eval.plan import Setting, grid_plan

    monkeypatch.setattr(split_module, "SPLIT_TASKS", 40)
    setting = Setting("g3", {"map": "gen:3", "n_particles": 30, "floor_lm": True})
    plan = grid_plan(["riskrl:c=0.35,shield=lm", "riskrl:c=0.35,shield=lm,split=map"],
                     [setting], 60, seed=0)
    per_episode, split = (
        np.array([r["risk_spent"] for r in worker.run_chunk(
            [t for t in plan.tasks() if t.cell == cell])]) for cell in plan.cells)
    diff = per_episode - split
    assert per_episode.mean() > 0.35
    assert diff.mean() > 0.05 and diff.mean() > 4 * diff.std() / np.sqrt(len(diff))
    assert split.mean() <= 0.35 + 0.05
