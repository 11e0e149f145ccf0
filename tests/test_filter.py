"""The particle filter: resampling, survival conditioning, fixes, and a calibrated p_hat."""

from __future__ import annotations

import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.estimation.features import failure_probability
from uwloc.estimation.noise import FixModel, FixNoise, MotionModel, MotionNoise
from uwloc.estimation.particle_filter import (
    FilterConfig,
    ParticleBelief,
    effective_sample_size,
    systematic_resample,
)
from uwloc.sim.assembly import load_assets
from uwloc.sim.env import LOCALIZE, MOVE, LocalizeEnv


def _belief(fix: FixNoise | None = None, n: int = 200, motion: MotionNoise | None = None,
            propagation: str = "independent"):
    assets = load_assets("train")
    cs = assets.map.cell_size
    belief = ParticleBelief(assets.field, MotionModel(motion or MotionNoise(), cs, cs),
                            FixModel(fix or FixNoise(), cs), FilterConfig(n, 0.5, propagation))
    return belief, assets


def test_systematic_resampling_keeps_proportions():
    rng = np.random.default_rng(0)
    w = np.array([0.5, 0.25, 0.25, 0.0])
    idx = systematic_resample(w, rng)
    counts = np.bincount(idx, minlength=4)
    assert counts.tolist() == [2, 1, 1, 0]
    assert effective_sample_size(np.ones(10)) == pytest.approx(10)
    assert effective_sample_size(np.eye(1, 10).ravel()) == pytest.approx(1)


def test_motion_presets_have_the_papers_frequencies():
    rng = np.random.default_rng(0)
    model = MotionModel(MotionNoise(), 10.0, 10.0)
    disp = model.sample(np.array([10.0, 0.0]), 20_000, rng)
    lateral = np.round(disp[:, 1] / 10.0).astype(int)
    freq = np.bincount(lateral + 1, minlength=3) / len(lateral)
    assert freq == pytest.approx([0.1, 0.8, 0.1], abs=0.01)
    gauss = MotionModel(MotionNoise(kind="gaussian"), 10.0, 10.0)
    d = gauss.sample(np.array([10.0, 0.0]), 20_000, rng)
    assert d.std(axis=0) == pytest.approx([1.0, 4.5], rel=0.05)
    out, probs = gauss.outcomes(np.array([10.0, 0.0]))
    assert probs.sum() == pytest.approx(1.0) and (probs @ out) == pytest.approx([10.0, 0.0])


@pytest.mark.parametrize("probs", [[0.8, 0.1, 0.1], [1.0, 0.0, 0.0], [0.0, 0.5, 0.5],
                                   [0.68] + [0.04] * 8])
def test_outcome_draws_are_searchsorted_draws(probs):
    """The compiled inverse-CDF draw gives ``searchsorted``'s indices, at the CDF's own
    entries and next to them included (ties and zero-probability outcomes)."""
    from uwloc.estimation.kernels import inverse_cdf

    cdf = np.cumsum(probs)
    values = np.concatenate([np.random.default_rng(0).random(5000) * cdf[-1], cdf[:-1],
                             np.nextafter(cdf[:-1], 0.0), [0.0]])
    want = np.minimum(np.searchsorted(cdf, values, side="right"), len(probs) - 1)
    got = inverse_cdf(cdf, values)
    assert got.dtype == want.dtype and np.array_equal(got, want)


@pytest.mark.parametrize("noise", [MotionNoise(), MotionNoise(forward_prob=0.5, drift=0.3,
                                                                current=(0.2, -0.1)),
                                   MotionNoise(forward_prob=1.0), MotionNoise(kind="none"),
                                   MotionNoise(kind="gaussian")])
def test_the_worlds_float_draw_is_the_single_sample(noise):
    """``draw`` (the world's move) takes what ``sample(u, 1, rng)`` takes from the generator
    and gives its displacement to the bit, commands repeated (the cache) or not, zero too."""
    a, b = MotionModel(noise, 7.0, 5.0), MotionModel(noise, 7.0, 5.0)
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    commands = np.random.default_rng(4).normal(0.0, 7.0, (300, 2))
    commands[::7] = commands[::7] * 0.0
    for u in np.repeat(commands, 3, axis=0):
        got = a.draw(float(u[0]), float(u[1]), rng_a)
        want = b.sample(u, 1, rng_b)[0]
        assert type(got[0]) is float and got == tuple(want.tolist())
    assert rng_a.random() == rng_b.random()  # the streams are in step


def test_collided_particles_lose_weight_and_a_degenerate_belief_recovers():
    belief, assets = _belief()
    rng = np.random.default_rng(0)
    start = assets.map.cell_center(assets.map.start)
    belief.reset(start, rng)
    # command a move straight into the map's southern wall (two cells south is rock)
    belief.predict(np.array([0.0, -3.0 * assets.map.cell_size]))
    assert belief.collided.all()
    belief.condition_on_survival()
    assert belief.recovered
    assert np.isfinite(belief.positions).all() and np.isfinite(belief.weights).all()
    assert belief.weights.sum() == pytest.approx(1.0)
    assert not assets.field.collides(belief.positions).any()


def test_exact_fix_collapses_and_noisy_fix_weights_by_prior():
    belief, assets = _belief(FixNoise(kind="pattern"), n=2000)
    rng = np.random.default_rng(0)
    start = assets.map.cell_center(assets.map.start)
    belief.reset(start, rng)
    cs = assets.map.cell_size
    # a fix one cell east of a belief that is sure of its position: the pattern model says the
    # fix is wrong with probability 0.04, and the prior puts all mass at the start, so the
    # posterior puts (nearly) all mass on the start
    belief.update(start + np.array([cs, 0.0]))
    assert np.abs(belief.positions - start).max() < 1e-9
    # a fix far from any prior mass: trust the fix (flat prior), never NaN
    far = start + np.array([4 * cs, 0.0])
    belief.update(far)
    assert belief.recovered
    assert np.abs(belief.mean - far).max() < 1.5 * cs
    exact, _ = _belief(FixNoise(kind="exact"))
    exact.reset(start, rng)
    exact.update(far)
    assert np.array_equal(exact.positions, np.repeat(far[None], exact.n, axis=0))


def test_p_hat_is_calibrated():
    """Random move/localize play with the filter's models equal to the world's: the observed
    frequency of failure on the next move matches p_hat."""
    env = LocalizeEnv(map="train", n_particles=300)
    rng = np.random.default_rng(123)
    p_hats, fails = [], []
    for seed in range(400):
        obs, info = env.reset(seed=seed)
        while True:
            action = LOCALIZE if rng.random() < 0.25 else MOVE
            p = float(obs[0])
            obs, _, terminated, truncated, info = env.step(action)
            if action == MOVE:
                p_hats.append(p)
                fails.append(info["cost"])
            if terminated or truncated:
                break
    p_hats, fails = np.array(p_hats), np.array(fails)
    bins = np.minimum((p_hats * 10).astype(int), 9)
    ece = sum(
        abs(p_hats[bins == b].mean() - fails[bins == b].mean()) * (bins == b).mean()
        for b in range(10) if (bins == b).any()
    )
    assert ece < 0.03
    risky = p_hats > 0
    assert fails.sum() > 100
    # expected and observed failures agree on the steps that carry risk
    assert p_hats[risky].sum() == pytest.approx(fails[risky].sum(), rel=0.15)
    assert fails[~risky].sum() == 0  # p_hat = 0 is never wrong


def test_p_hat_counts_the_goal_on_the_final_approach():
    belief, assets = _belief()
    rng = np.random.default_rng(0)
    from uwloc.estimation.features import Goal

    goal_xy = assets.map.cell_center(assets.map.goal)
    goal = Goal(goal_xy, 0.6 * assets.map.cell_size)
    belief.reset(goal_xy - [assets.map.cell_size, 0.0], rng)
    u = np.array([assets.map.cell_size, 0.0])
    # straight at the goal: only the 20 % drifts miss it on the final approach
    assert failure_probability(belief, u, goal, final=True) == pytest.approx(0.2)
    assert failure_probability(belief, u, goal, final=False) == pytest.approx(0.0)


def test_ten_thousand_particles_work():
    env = LocalizeEnv(map="train", n_particles=10_000, full_info=True)
    obs, info = env.reset(seed=0)
    for t in range(30):
        obs, _, terminated, truncated, info = env.step(LOCALIZE if t % 4 == 3 else MOVE)
        assert np.isfinite(obs).all() and 0.0 <= obs[0] <= 1.0
        if terminated or truncated:
            break
    assert info["particles"].shape == (10_000, 2)


def _stepped_beliefs(n_beliefs: int, fix: FixNoise | None = None,
                     motion: MotionNoise | None = None):
    """Beliefs of the same map after different random histories (moves, fixes)."""
    beliefs = []
    for k in range(n_beliefs):
        belief, assets = _belief(fix, n=150, motion=motion)
        rng = np.random.default_rng(k)
        start = assets.map.cell_center(assets.map.start)
        belief.reset(start, rng)
        cs = assets.map.cell_size
        for t in range(k + 1):
            belief.predict(np.array([cs, 0.0]))
            belief.condition_on_survival()
            if t == 1:
                belief.update(belief.mean)
        beliefs.append(belief)
    return beliefs, assets


@pytest.mark.parametrize("noise", [{}, {"fix": FixNoise(kind="pattern")},
                                   {"motion": MotionNoise(kind="gaussian")}])
def test_a_batch_of_beliefs_steps_as_each_alone(noise):
    """``assess`` and ``advance`` on several beliefs at once (some of them moving, some
    surviving, one losing all weight and recovering) give each belief bit for bit what it
    gets stepped alone: the vector env's contract, at the filter's level."""
    from uwloc.estimation.features import Goal
    from uwloc.estimation.particle_filter import advance, assess

    together, assets = _stepped_beliefs(4, **noise)
    alone, _ = _stepped_beliefs(4, **noise)
    cs = assets.map.cell_size
    goal = Goal(assets.map.cell_center(assets.map.goal), 0.6 * cs)
    recovered = 0
    for t in range(6):
        commands = [np.array([cs * (0.5 + 0.2 * k), cs * 0.1 * (t - 2)]) for k in range(4)]
        if t == 3:  # far off the map: every particle of belief 1 "collides"
            commands[1] = np.array([0.0, -50.0 * cs])
        finals = [k == 3 and t == 5 for k in range(4)]
        p_together = assess(together, commands, [goal] * 4, finals)
        p_alone = [assess([b], [u], [goal], [f])[0]
                   for b, u, f in zip(alone, commands, finals, strict=True)]
        assert p_together.tolist() == p_alone
        moving = [k for k in range(4) if (k + t) % 3]  # a subset of those assessed
        survive = [bool(t % 2) or k == 0 for k in moving]
        advance([together[k] for k in moving], [commands[k] for k in moving],
                [goal] * len(moving), survive)
        for k, s in zip(moving, survive, strict=True):
            advance([alone[k]], [commands[k]], [goal], [s])
        for a, b in zip(together, alone, strict=True):
            assert np.array_equal(a.positions, b.positions)
            assert np.array_equal(a.weights, b.weights)
            assert np.array_equal(a.mean, b.mean) and a.recovered == b.recovered
        recovered += together[1].recovered
    assert recovered
    assert assess([], [], [], []).shape == (0,)  # a vector env whose episodes all ended
    advance([], [], [], [])


def test_a_copied_or_unpickled_belief_draws_from_its_own_generator():
    """The compiled draws read the generator's C state by address; a deep copy or a pickled
    and restored belief must take its own, so it moves as the original would and leaves the
    original's stream alone."""
    import copy
    import pickle

    (original,), assets = _stepped_beliefs(1)
    (reference,), _ = _stepped_beliefs(1)
    u = np.array([assets.map.cell_size, 0.0])
    copies = [copy.deepcopy(original), pickle.loads(pickle.dumps(original))]
    for c in copies:
        assert c._generator != original._generator
        # the sweep reads the field's samples by address: the copy's own, not the original's
        address, size, _ = c.field.sweep_row[0]
        assert (address, size) == (c.field.kernel_grid[0].ctypes.data, c.field.kernel_grid[0].size)
        assert address != original.field.sweep_row[0][0]
        c.predict(u)
    reference.predict(u)
    for c in copies:
        assert np.array_equal(c.positions, reference.positions)
    original.predict(u)  # its stream untouched by the copies' draws
    assert np.array_equal(original.positions, reference.positions)


def test_a_fork_predicts_ahead_and_leaves_the_belief_alone():
    """A fork shares the models and starts in the belief's state; its draws come from its
    own generator, so propagating it changes neither the belief nor the belief's stream."""
    (original,), assets = _stepped_beliefs(1)
    (reference,), _ = _stepped_beliefs(1)
    u = np.array([assets.map.cell_size, 0.0])
    fork = original.fork(np.random.default_rng(7))
    assert fork.field is original.field and fork._generator != original._generator
    assert np.array_equal(fork.mean, original.mean)
    before = original.positions
    for _ in range(3):
        fork.predict(u)
    assert original.positions is before and not np.array_equal(fork.positions, before)
    original.predict(u)  # as if no fork had drawn
    reference.predict(u)
    assert np.array_equal(original.positions, reference.positions)


def test_a_wider_fork_holds_the_same_distribution_and_refuses_a_bad_spread():
    (original,), _ = _stepped_beliefs(1)
    wide = original.fork(np.random.default_rng(7), spread=3, propagation="stratified")
    assert wide.n == 3 * original.n and wide.config.propagation == "stratified"
    assert wide.weights.sum() == pytest.approx(1.0)
    assert np.allclose(wide.mean, original.mean)
    assert original.config.n_particles == original.n  # the belief's own setting untouched
    for bad in (0, -1, 1.5):
        with pytest.raises(UwlocError, match="spread"):
            original.fork(np.random.default_rng(7), spread=bad)


def test_compiled_draws_are_the_generators_own():
    """The filter's kernels draw each belief's uniforms through its generator's C entry point
    (``uwloc.bitgen.generator_address``): the same numbers as ``rng.random`` and the
    generator left where ``rng.random`` would leave it, for every bit generator numpy ships."""
    from uwloc.bitgen import generator_address
    from uwloc.estimation import kernels

    for kind in (np.random.PCG64, np.random.PCG64DXSM, np.random.Philox, np.random.SFC64,
                 np.random.MT19937):
        drawn = [np.random.Generator(kind(seed)) for seed in range(3)]
        reference = [np.random.Generator(kind(seed)) for seed in range(3)]
        generators = np.array([generator_address(r) for r in drawn], dtype=np.intp)
        out = kernels.draw_uniforms(generators, 257)
        for rng, ref, row in zip(drawn, reference, out, strict=True):
            assert row.tolist() == ref.random(257).tolist()
            assert rng.random(5).tolist() == ref.random(5).tolist()  # in step afterwards


def test_distinct_points_groups_equal_floats_only():
    """The sweeps run once per distinct start point: equal floats share a row (0.0 and -0.0
    included: they sweep alike), points an ulp apart do not, NaN and inf stand alone."""
    from uwloc.estimation import kernels

    rng = np.random.default_rng(4)
    base = rng.uniform(0, 500, (40, 2))
    points = np.concatenate([base, base[::-1], base[:5] + np.spacing(base[:5]) * [1.0, 0.0],
                             [[0.0, 1.0], [-0.0, 1.0], [np.nan, 1.0], [np.nan, 1.0],
                              [np.inf, 2.0], [np.inf, 2.0]]])
    rows, of = kernels.distinct_points(points)
    assert len(rows) == 40 + 5 + 1 + 2 + 2
    assert np.array_equal(rows[of], points, equal_nan=True)  # -0.0 == 0.0 here too
    assert of[:40].tolist() == of[40:80][::-1].tolist() == list(range(40))
    assert of[85] == of[86] and len({of[87], of[88], of[89], of[90]}) == 4


def _lateral_counts(belief, start: np.ndarray, reach: int = 2) -> np.ndarray:
    """Particles per lateral offset (-reach..reach cells) of a belief moved east from
    ``start``."""
    cs = belief.motion.cell
    lateral = np.round((belief.positions[:, 1] - start[1]) / cs).astype(int)
    return np.bincount(lateral + reach, minlength=2 * reach + 1)


def test_stratified_propagation_keeps_the_models_proportions():
    """One uniform per start point: a collapsed belief of 100 moves to exactly 10 / 80 / 10
    particles on the paper's three outcomes, and after a second move each stratum splits
    alike (64 of the 80 stay ahead, 8 / 1 / 1 of each side's 10), where independent draws
    scatter both binomially. (Strata this size split the same way for every uniform.)"""
    belief, assets = _belief(n=100, propagation="stratified")
    start = assets.map.cell_center(assets.map.start)
    u = np.array([assets.map.cell_size, 0.0])
    for seed in range(5):
        belief.reset(start, np.random.default_rng(seed))
        belief.predict(u)
        assert _lateral_counts(belief, start).tolist() == [0, 10, 80, 10, 0]
        belief.predict(u)
        counts = _lateral_counts(belief, start)
        assert counts.tolist() == [1, 16, 66, 16, 1]
    loose, _ = _belief(n=100)
    loose.reset(start, np.random.default_rng(0))
    loose.predict(u)
    assert _lateral_counts(loose, start).tolist() != [0, 10, 80, 10, 0]


def test_stratified_propagation_is_unbiased_where_strata_are_single_particles():
    """By the third move strata hold one particle each, which draws its outcome at the
    model's odds: the mean count per lateral offset over many seeds is 100 times the
    three-move law (0.001, 0.024, 0.195, 0.56, ...), not a rounding of it, and the spread of
    the count ahead is far below the binomial's."""
    belief, assets = _belief(n=100, propagation="stratified")
    start = assets.map.cell_center(assets.map.start)
    u = np.array([assets.map.cell_size, 0.0])
    counts = []
    for seed in range(600):
        belief.reset(start, np.random.default_rng(seed))
        for _ in range(3):
            belief.predict(u)
        counts.append(_lateral_counts(belief, start, reach=3))
    counts = np.array(counts)
    law = np.array([0.001, 0.024, 0.195, 0.56, 0.195, 0.024, 0.001])
    assert counts.mean(axis=0) == pytest.approx(100 * law, abs=0.25)
    assert counts[:, 3].std() < 0.5 * np.sqrt(100 * 0.56 * 0.44)


def test_stratified_propagation_is_refused_where_nothing_is_discrete():
    from uwloc.errors import UwlocError
    from uwloc.sim.env import make_config

    with pytest.raises(UwlocError, match="propagation must be one of independent, stratified"):
        FilterConfig(100, 0.5, "systematic")
    with pytest.raises(UwlocError, match="gaussian"):
        make_config(propagation="stratified", world_motion="gaussian")
    make_config(propagation="stratified", world_motion="gaussian", filter_motion="paper")


@pytest.mark.parametrize("propagation", ["independent", "stratified"])
def test_a_path_predicted_in_one_call_is_the_moves_predicted_one_by_one(propagation):
    """``predict_along``'s one compiled call over every move gives each belief what
    ``assess`` then ``advance`` give move after move, bit for bit: the p_hat of each move,
    the arrays after it (resampled on the long paths, recovered where every particle hit
    rock) and the generators' streams; paths of different lengths, a range that starts part
    way."""
    from uwloc.estimation.features import Goal
    from uwloc.estimation.particle_filter import _predict_each, predict_along

    def forks():
        beliefs, assets = _stepped_beliefs(4)
        return [b.fork(np.random.default_rng(10 + k), spread=2, propagation=propagation)
                for k, b in enumerate(beliefs)], assets

    fused, assets = forks()
    stepped, _ = forks()
    cs = assets.map.cell_size
    goal = Goal(assets.map.cell_center(assets.map.goal), 0.6 * cs)
    paths = []
    for k, b in enumerate(fused):
        step = np.array([cs, 0.1 * k * cs])
        paths.append(b.mean + np.arange(12 + 5 * k)[:, None] * step)
    paths[1] = fused[1].mean + np.arange(8)[:, None] * np.array([0.0, -3.0 * cs])  # into rock
    out_fused, out_stepped = np.full((4, 30), -1.0), np.full((4, 30), -1.0)
    for moves in (range(0, 6), range(6, 30)):
        predict_along(fused, paths, [goal] * 4, out_fused, moves)
        _predict_each(stepped, paths, [goal] * 4, out_stepped, moves)
    assert np.array_equal(out_fused, out_stepped)
    assert fused[1].recovered and out_fused[1, 0] == 1.0
    for a, b in zip(fused, stepped, strict=True):
        for name in ("positions", "weights", "ids", "collided", "reached", "mean"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.recovered == b.recovered and a._collapsed == b._collapsed
        assert a._rng.random() == b._rng.random()
    with pytest.raises(UwlocError, match="contiguous"):
        predict_along(fused, paths, [goal] * 4, out_fused, range(0, 6, 2))
