"""envs (walking_sim, contacts, pushes, runners): contact flags against MuJoCo, the push
impulse, walking in MJX, progress and chunk callbacks, and MJX against plain MuJoCo driving the
same controller.

One ChunkRunner (module fixture) is shared, so the controlled MJX step compiles once.
"""

import logging

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner, run_mujoco
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
from kangaroo_mjx.evaluation.metrics import summarize
from kangaroo_mjx.robot import load_model

V_REF = (0.3, 0.0)


@pytest.fixture(scope="module")
def sim():
    return WalkingSim(cfg=SimConfig(log_every=10))


@pytest.fixture(scope="module")
def runner(sim):
    return ChunkRunner(sim, chunk_s=0.5)


_CHUNK_CALLS = []  # (chunk, n_chunks, t_s) seen by ChunkRunner's on_chunk in walk_2s
_PROGRESS = []  # the runner's progress lines in walk_2s


class _ListHandler(logging.Handler):
    def emit(self, record):
        _PROGRESS.append(record.getMessage())


@pytest.fixture(scope="module")
def walk_2s(sim, runner):
    logger = logging.getLogger("kangaroo_mjx.envs.runners")
    handler, level = _ListHandler(), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        s, log, _ = runner.run(sim.reset(), 2.0, jnp.asarray(V_REF), Pushes.make([]),
                               label="walk", on_chunk=lambda i, n, st: _CHUNK_CALLS.append(
                                   (i, n, float(st.ctl.t_s))))
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    return s, log


def _crossed_legs_qpos(sim):
    """Keyframe with the legs rolled toward each other until the shanks interpenetrate."""
    q, _ = sim.keyframe_state()
    q = q.copy()
    q[2] += 0.3
    j = sim.info.joint_ids
    q[sim.m.jnt_qposadr[j["left_hip_roll"]]] = -0.25
    q[sim.m.jnt_qposadr[j["right_hip_roll"]]] = 0.25
    return q


@pytest.mark.parametrize("case", ["stance", "lifted", "crossed"])
def test_contact_flags_match_mujoco(sim, case):
    q, _ = sim.keyframe_state()
    q = q.copy()
    if case == "stance":  # the keyframe's soles touch the floor exactly: press them in 0.5 mm
        q[2] -= 5e-4
    if case == "lifted":
        q = q.copy()
        q[2] += 0.3
    elif case == "crossed":
        q = _crossed_legs_qpos(sim)
    d = mujoco.MjData(sim.m)
    d.qpos[:] = q
    mujoco.mj_forward(sim.m, d)
    ref = sim.sensor.from_mujoco(d)
    dx = jax.jit(mjx.forward)(sim.mx, mjx.make_data(sim.mx).replace(qpos=jnp.asarray(q)))
    got = sim.sensor(dx)
    np.testing.assert_array_equal(np.asarray(got.foot), np.asarray(ref.foot))
    assert bool(got.self_collision) == bool(ref.self_collision)
    assert bool(got.floor_nonfoot) == bool(ref.floor_nonfoot)
    expect_feet = case == "stance"
    assert np.asarray(ref.foot).tolist() == [expect_feet, expect_feet]
    assert bool(ref.self_collision) == (case == "crossed")


def test_push_impulse_free_floating(sim):
    """High above the floor, with zero torques, nothing but gravity and the push acts on the
    robot: the push (``WalkingSim.apply_push``, as every tick applies it) must change the
    horizontal CoM velocity by F * 0.1 s / m in the commanded direction of the heading frame.
    (Zero torques keep the joints still, so the rotor inertia (armature) of the joint model,
    which has no reaction on the base, plays no part.)"""
    q, v = sim.keyframe_state()
    q = q.copy()
    q[2] += 3.0
    F, direction, t0, yaw = 200.0, 30.0, 0.1, 0.4
    pushes = Pushes.make([(F, direction, t0)])
    s0 = sim.reset(q, v)

    def tick(d, i):
        t = i * sim.dt_s
        d, f = sim.apply_push(d, pushes, t, yaw)
        return mjx.step(sim.mx, d), jnp.linalg.norm(f)

    d1, mags = jax.jit(lambda d: jax.lax.scan(tick, d, jnp.arange(500)))(s0.data)
    mags = np.asarray(mags)
    assert int(np.sum(mags > 0)) == 100  # exactly 0.1 s of force
    np.testing.assert_allclose(mags[mags > 0], F, rtol=1e-6)
    assert np.flatnonzero(mags)[0] == 100  # onset at 0.1 s
    dyn = sim.ctl.dyn_model
    dv = (np.asarray(dyn(d1.qpos, d1.qvel).com_vel_W)
          - np.asarray(dyn(s0.data.qpos, s0.data.qvel).com_vel_W))
    m = sim.info.total_mass_kg
    a = np.deg2rad(direction) + yaw
    expect = F * 0.1 / m * np.array([np.cos(a), np.sin(a)])
    np.testing.assert_allclose(dv[:2], expect, atol=1e-3 * np.linalg.norm(expect))
    # and gravity alone acts vertically over the 0.5 s
    assert dv[2] == pytest.approx(sim.m.opt.gravity[2] * 0.5, rel=1e-3)


def test_walks_in_mjx(sim, walk_2s):
    """2 s of walking at 0.3 m/s in MJX: no fall, no self-collision, forward progress, the
    stance switches and the solvers solve."""
    s, log = walk_2s
    sm = summarize(log, [], sim.cfg, v_ref_W=V_REF)
    print(sm)
    assert not sm["fell"] and not sm["self_collision"]
    assert 0.2 <= sm["mean_speed_mps"] <= 0.4, sm["mean_speed_mps"]
    n_switch = int(s.ctl.n_touchdowns) + int(s.ctl.n_planned_switches)
    assert n_switch >= 2, n_switch
    assert sm["planner_qp_failures"] == 0
    assert np.mean(np.asarray(log.wbc_ok)) >= 0.98


def test_chunk_callback_and_progress_see_every_chunk(walk_2s):
    """on_chunk is called once per 0.5 s chunk with the state at the chunk's end, and one
    progress line per chunk goes to the runner's logger (nothing to stdout)."""
    s, _ = walk_2s
    assert [(i, n) for i, n, _ in _CHUNK_CALLS] == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert len(_PROGRESS) == 4 and all(p.startswith("[walk] t =") for p in _PROGRESS)
    assert "chunk 4/4" in _PROGRESS[-1] and "fallen 0/1" in _PROGRESS[-1]
    np.testing.assert_allclose([t for *_, t in _CHUNK_CALLS], [0.5, 1.0, 1.5, 2.0], atol=2e-3)
    assert _CHUNK_CALLS[-1][2] == pytest.approx(float(s.ctl.t_s))


def test_progress_every_thins_the_progress_lines(sim, runner, walk_2s):
    """``progress_every=3`` over 5 chunks: lines after the first, the third and the last chunk
    only (the runner compiled by walk_2s); a bad value names the argument."""
    lines = []

    class _Local(logging.Handler):
        def emit(self, record):
            lines.append(record.getMessage())

    logger = logging.getLogger("kangaroo_mjx.envs.runners")
    handler, level = _Local(), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        runner.run(walk_2s[0], 2.5, jnp.asarray(V_REF), Pushes.make([]), label="thin",
                   progress_every=3)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    assert [line.split("chunk ")[1].split()[0] for line in lines] == ["1/5", "3/5", "5/5"]
    with pytest.raises(ValueError, match="progress_every must be an int"):
        runner.run(walk_2s[0], 0.5, jnp.asarray(V_REF), Pushes.make([]), progress_every=0)


def test_mjx_matches_mujoco_for_1s(sim, walk_2s):
    """The same controller driven by plain MuJoCo and by MJX for 1 s: base trajectories within
    5 mm and the same stance phases (see docs/benchmarks.md for the measured difference)."""
    _, log = walk_2s
    ref = run_mujoco(sim, 1.0, jnp.asarray(V_REF), Pushes.make([]))
    n = ref.t_s.size
    np.testing.assert_allclose(np.asarray(log.t_s)[:n], ref.t_s, atol=1e-6)
    err = np.abs(np.asarray(log.base_W)[:n] - ref.qpos[:, :3]).max()
    print(f"max base position difference MJX vs MuJoCo over 1 s: {err * 1e3:.3f} mm")
    assert err < 5e-3, err
    same_phase = np.mean(np.asarray(log.in_ss)[:n] == ref.in_ss)
    assert same_phase >= 0.97, same_phase
    assert not ref.fell[-1]


def test_shared_forward_refuses_a_model_it_cannot_share():
    """The shared step (``SimConfig.shared_forward``) is mjx.step's Euler path without
    sensors; another integrator is refused, naming the setting, and runs unshared."""
    m = load_model()
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="shared_forward"):
        WalkingSim(m, cfg=SimConfig(shared_forward=True))
    assert not WalkingSim(m).cfg.shared_forward


def test_shared_forward_walks_as_the_unshared_step(sim, walk_2s):
    """``SimConfig.shared_forward`` (the controller reading MJX's own forward stages) against
    the default step (the controller's own dynamics, then ``mjx.step``; checked against plain
    MuJoCo above): the same 0.5 s of walking, within float64 rounding."""
    shared = WalkingSim(sim.m, sim.ctl, SimConfig(log_every=10, shared_forward=True))
    n = 500
    _, log = jax.jit(lambda s: shared.rollout(s, n, jnp.asarray(V_REF), Pushes.make([])))(
        shared.reset())
    ref = walk_2s[1]
    k = n // 10
    np.testing.assert_allclose(np.asarray(log.t_s), np.asarray(ref.t_s)[:k], atol=1e-9)
    np.testing.assert_allclose(np.asarray(log.qpos), np.asarray(ref.qpos)[:k], atol=1e-8)
    np.testing.assert_array_equal(np.asarray(log.in_ss), np.asarray(ref.in_ss)[:k])
