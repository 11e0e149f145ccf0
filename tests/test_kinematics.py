"""The moving bodies' kinematics give ``mj_kinematics``' state and contacts, to the bit."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from uwloc.errors import UwlocError
from uwloc.sim import kinematics
from uwloc.sim.assembly import load_assets
from uwloc.sim.kinematics import MovingKinematics

STATE = ("xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat")


def _queries(assets, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, nq) qpos of the vehicle and the sweeps as the world sets them (a yaw quaternion at
    cruise depth; a third of the hulls parked above), every fifth with arbitrary quaternions."""
    scene = assets.scene
    w, h = assets.map.size_m
    z = assets.map.cruise_depth
    q = np.zeros((n, scene.model.nq))
    for i in range(n):
        yaw = rng.uniform(-math.pi, math.pi)
        quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        hull = (rng.uniform(0, w), rng.uniform(0, h), z if i % 3 else 1010.0, *quat)
        if i % 5 == 0:
            hull = (*hull[:3], *rng.normal(size=4))
        q[i, scene.vehicle_qpos : scene.vehicle_qpos + 7] = hull
        for _, adr in scene.sweeps:
            sweep = (rng.uniform(0, w), rng.uniform(0, h), z, *quat)
            if i % 5 == 0:
                sweep = (*sweep[:3], *rng.normal(size=4))
            q[i, adr : adr + 7] = sweep
    return q


def _contacts(d: mujoco.MjData) -> bytes:
    c = d.contact
    n = d.ncon
    return b"".join(a[:n].tobytes() for a in (c.geom, c.dist, c.pos, c.frame))


@pytest.mark.parametrize("name", ["train", "chesapeake", "gen:1000"])
def test_moving_kinematics_match_mj_kinematics(name):
    assets = load_assets(name)
    model = assets.scene.model
    reference, fast = mujoco.MjData(model), mujoco.MjData(model)
    moving = MovingKinematics(model, fast)
    assert moving.exact  # this MuJoCo build takes the compiled path
    touching = 0
    for qpos in _queries(assets, 1500, np.random.default_rng(0)):
        reference.qpos[:] = qpos
        fast.qpos[:] = qpos
        mujoco.mj_kinematics(model, reference)
        moving.update()
        for key in STATE:
            assert getattr(fast, key).tobytes() == getattr(reference, key).tobytes(), key
        mujoco.mj_collision(model, reference)
        mujoco.mj_collision(model, fast)
        assert fast.ncon == reference.ncon
        assert _contacts(fast) == _contacts(reference)
        touching += reference.ncon > 0
    assert touching > 300  # contacts well sampled


def test_a_build_that_rounds_otherwise_falls_back_to_mj_kinematics(monkeypatch):
    assets = load_assets("train")
    model = assets.scene.model
    compiled = kinematics._update

    def off_by_an_ulp(*args):
        compiled(*args)
        args[1][3] = np.nextafter(args[1][3], np.inf)  # xpos of body 1, x

    monkeypatch.setattr(kinematics, "_update", off_by_an_ulp)
    data = mujoco.MjData(model)
    moving = MovingKinematics(model, data)
    assert not moving.exact
    data.qpos[:] = _queries(assets, 1, np.random.default_rng(1))[0]
    reference = mujoco.MjData(model)
    reference.qpos[:] = data.qpos
    mujoco.mj_kinematics(model, reference)
    moving.update()
    assert data.xpos.tobytes() == reference.xpos.tobytes()


def test_only_free_bodies_of_the_world_are_accepted():
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body()
    body.name = "pendulum"
    body.add_joint().type = mujoco.mjtJoint.mjJNT_HINGE
    geom = body.add_geom()
    geom.size = [0.1, 0, 0]
    model = spec.compile()
    with pytest.raises(UwlocError, match="pendulum"):
        MovingKinematics(model, mujoco.MjData(model))
