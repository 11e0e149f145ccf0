"""MuJoCo's forward kinematics for the scene's moving bodies only.

A collision query moves free-joint bodies only (the vehicle and a sweep), yet
``mj_kinematics`` recomputes the pose of every geom, hundreds of static rocks included (about
9 us per query on ``chesapeake``'s 941 geoms, as much as ``mj_collision`` itself).
:class:`MovingKinematics` writes what ``mj_kinematics`` writes for the moving bodies and their
geoms (``xpos``, ``xquat``, ``xmat``, ``xipos``, ``ximat``, ``geom_xpos``, ``geom_xmat``) in one
compiled call, with MuJoCo's arithmetic in MuJoCo's order (``mj_kinematics``' free-joint
branch, ``mj_local2Global``, and ``mju_normalize4``, ``mju_mulQuat``, ``mju_quat2Mat`` as
MuJoCo 4's AVX build associates their sums); the static geoms keep the poses one full
``mj_kinematics`` gave them. So ``mj_collision`` reads the same state, bit for bit, and finds
the same contacts (``tests/test_kinematics.py``: random queries on several maps). Each
instance checks that on a few awkward poses first and falls back to ``mj_kinematics`` where a
MuJoCo build rounds differently. Not written: the joints' ``xanchor`` and ``xaxis`` (collision
reads neither) and sites (the scene has none).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numba import njit

from uwloc.errors import UwlocError

MINVAL = 1e-15  # mjMINVAL


class MovingKinematics:
    """Poses the free-joint bodies of ``model`` in ``data`` as ``mj_kinematics`` would.

    The bodies must hang from the world body, each by one free joint, as the scene's vehicle
    and sweeps do; every other geom must not move (world-body geoms).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        m = model
        bodies = list(range(1, m.nbody))
        for b in bodies:
            if (m.body_jntnum[b] != 1 or m.jnt_type[m.body_jntadr[b]] != mujoco.mjtJoint.mjJNT_FREE
                    or m.body_parentid[b] != 0):
                raise UwlocError(f"MovingKinematics: body {m.body(b).name!r} is not a free "
                                 "body of the world")
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
        # ints: per body (id, qpos address, sameframe), then per geom (id, body, sameframe)
        self._ints = np.array(
            [[b, m.jnt_qposadr[m.body_jntadr[b]], m.body_sameframe[b]] for b in bodies]
            + [[g, m.geom_bodyid[g], m.geom_sameframe[g]] for g in geoms], dtype=np.int64)
        # floats: the local frame (pos, quat) of each body's inertia, then of each geom
        self._local = np.array(
            [[*m.body_ipos[b], *m.body_iquat[b]] for b in bodies]
            + [[*m.geom_pos[g], *m.geom_quat[g]] for g in geoms], dtype=np.float64)
        self.n_bodies = len(bodies)
        self.model, self.data = model, data
        # flat views fetched once (each attribute access builds a new one)
        self._arrays = tuple(a.reshape(-1) for a in (data.qpos, *self._outputs(data)))
        self.exact = self._agrees()
        mujoco.mj_kinematics(model, data)  # the static geoms' poses, once

    def update(self) -> None:
        """Recompute the moving bodies' and geoms' poses from ``qpos``."""
        if self.exact:
            _update(*self._arrays, self._ints, self._local, self.n_bodies)
        else:
            mujoco.mj_kinematics(self.model, self.data)

    @staticmethod
    def _outputs(d: mujoco.MjData) -> tuple[np.ndarray, ...]:
        return d.xpos, d.xquat, d.xmat, d.xipos, d.ximat, d.geom_xpos, d.geom_xmat

    def _agrees(self, trials: int = 8) -> bool:
        """Does the compiled path give ``mj_kinematics``' state to the bit on this MuJoCo
        build? Random positions and quaternions, unnormalized ones included."""
        m, d = self.model, self.data
        reference = mujoco.MjData(m)
        saved = d.qpos.copy()
        rng = np.random.default_rng(0)
        agree = True
        for _ in range(trials):
            for adr in self._ints[: self.n_bodies, 1].tolist():
                d.qpos[adr : adr + 7] = (*rng.uniform(-100.0, 100.0, 3), *rng.normal(size=4))
            reference.qpos[:] = d.qpos
            mujoco.mj_kinematics(m, reference)
            mujoco.mj_kinematics(m, d)  # the static part as the reference has it
            _update(*self._arrays, self._ints, self._local, self.n_bodies)
            agree &= all(a.tobytes() == b.tobytes()
                         for a, b in zip(self._outputs(d), self._outputs(reference), strict=True))
        d.qpos[:] = saved
        return agree


# The helpers take and return scalars: a compiled helper that takes arrays pays a reference
# count on each of them per call, which here would cost more than the arithmetic.
@njit(cache=True)
def _normalized(q0: float, q1: float, q2: float, q3: float) -> tuple[float, float, float, float]:
    """``mju_normalize4`` (its sum of squares associated pairwise, as MuJoCo 4 does)."""
    norm = np.sqrt((q0 * q0 + q1 * q1) + (q2 * q2 + q3 * q3))
    if norm < MINVAL:
        return 1.0, 0.0, 0.0, 0.0
    if abs(norm - 1.0) > MINVAL:
        inv = 1.0 / norm
        return q0 * inv, q1 * inv, q2 * inv, q3 * inv
    return q0, q1, q2, q3


@njit(cache=True)
def _mul_quat(a0: float, a1: float, a2: float, a3: float, b0: float, b1: float, b2: float,
              b3: float) -> tuple[float, float, float, float]:
    """``mju_mulQuat`` with the association of MuJoCo's AVX build (``mju_mulQuat_avx``)."""
    return ((a0 * b0 - a1 * b1) + (-a2 * b2 + -a3 * b3),
            (a0 * b1 + a1 * b0) + (a2 * b3 + -a3 * b2),
            (a0 * b2 - a1 * b3) + (a2 * b0 + a3 * b1),
            (a0 * b3 + a1 * b2) + (-a2 * b1 + a3 * b0))


@njit(cache=True)
def _quat2mat(q0: float, q1: float, q2: float, q3: float) -> tuple[float, ...]:
    """``mju_quat2Mat`` (row-major), with the association of MuJoCo's AVX build
    (``mju_quat2Mat_avx``: the diagonal as (q00 - q22) +/- (q11 - q33))."""
    if q0 == 1 and q1 == 0 and q2 == 0 and q3 == 0:
        return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    q00, q11, q22, q33 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    return ((q00 - q22) + (q11 - q33), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2),
            2 * (q1 * q2 + q0 * q3), (q00 + q22) - (q11 + q33), 2 * (q2 * q3 - q0 * q1),
            2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), (q00 - q22) - (q11 - q33))


@njit(cache=True)
def _update(qpos, xpos, xquat, xmat, xipos, ximat, geom_xpos, geom_xmat, ints, local,
            n_bodies):  # pragma: no cover - compiled
    """All arrays flat (MjData's rows concatenated); rows of ``ints``/``local`` as built by
    :class:`MovingKinematics`: the bodies, then the geoms. One function body throughout."""
    for i in range(n_bodies):  # the bodies, as mj_kinematics' free-joint branch
        b, adr = ints[i, 0], ints[i, 1]
        q0, q1, q2, q3 = _normalized(qpos[adr + 3], qpos[adr + 4], qpos[adr + 5],
                                     qpos[adr + 6])
        xquat[4 * b], xquat[4 * b + 1], xquat[4 * b + 2], xquat[4 * b + 3] = q0, q1, q2, q3
        for r in range(3):
            xpos[3 * b + r] = qpos[adr + r]
        mat = _quat2mat(q0, q1, q2, q3)
        for k in range(9):
            xmat[9 * b + k] = mat[k]
    # mj_local2Global of each body's inertial frame, then of each geom: position ...
    for i in range(ints.shape[0]):
        b = ints[i, 0] if i < n_bodies else ints[i, 1]
        frame = ints[i, 2]
        if frame == 0 or frame == 3 or frame == 4:  # NONE, BODYROT, INERTIAROT
            px, py, pz = local[i, 0], local[i, 1], local[i, 2]
            k = 9 * b  # mju_mulMatVec3, then mju_addTo3
            x = (xmat[k] * px + xmat[k + 1] * py + xmat[k + 2] * pz) + xpos[3 * b]
            y = (xmat[k + 3] * px + xmat[k + 4] * py + xmat[k + 5] * pz) + xpos[3 * b + 1]
            z = (xmat[k + 6] * px + xmat[k + 7] * py + xmat[k + 8] * pz) + xpos[3 * b + 2]
        elif frame == 1:  # BODY
            x, y, z = xpos[3 * b], xpos[3 * b + 1], xpos[3 * b + 2]
        else:  # INERTIA
            x, y, z = xipos[3 * b], xipos[3 * b + 1], xipos[3 * b + 2]
        # ... and orientation
        if frame == 0:
            q0, q1, q2, q3 = _mul_quat(xquat[4 * b], xquat[4 * b + 1], xquat[4 * b + 2],
                                       xquat[4 * b + 3], local[i, 3], local[i, 4],
                                       local[i, 5], local[i, 6])
            mat = _quat2mat(q0, q1, q2, q3)
        elif frame == 1 or frame == 3:
            k = 9 * b
            mat = (xmat[k], xmat[k + 1], xmat[k + 2], xmat[k + 3], xmat[k + 4], xmat[k + 5],
                   xmat[k + 6], xmat[k + 7], xmat[k + 8])
        else:
            k = 9 * b
            mat = (ximat[k], ximat[k + 1], ximat[k + 2], ximat[k + 3], ximat[k + 4],
                   ximat[k + 5], ximat[k + 6], ximat[k + 7], ximat[k + 8])
        if i < n_bodies:
            xipos[3 * b], xipos[3 * b + 1], xipos[3 * b + 2] = x, y, z
            for k in range(9):
                ximat[9 * b + k] = mat[k]
        else:
            g = ints[i, 0]
            geom_xpos[3 * g], geom_xpos[3 * g + 1], geom_xpos[3 * g + 2] = x, y, z
            for k in range(9):
                geom_xmat[9 * g + k] = mat[k]
