"""Batch kinematics and the vectorised planner: fk_batch, solve_reach_batch, plan_batch."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hs_robot.arm import ArmDescription, ArmModel
from hs_robot.arm.batch_ik import BatchIKConfig, solve_reach_batch
from hs_robot.errors import ConfigError, InteractionError
from hs_robot.handshake.character import Character, facing_pair
from hs_robot.handshake.model import grip_target, plan_batch, plan_handshake

ARM = ArmModel.default()


def tilted_arm() -> ArmModel:
    """The default arm with a wrist axis that is no coordinate axis, mounted and scaled."""
    d = ArmDescription.default()
    joints = list(d.joints)
    joints[3] = replace(joints[3], axis=(0.0, 0.6, 0.8))
    d = replace(d, joints=tuple(joints))
    return ArmModel(d.with_mounting((0.3, -0.2, 0.05), 0.7).with_scale(1.3))


def random_q(arm: ArmModel, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(arm.limits[:, 0], arm.limits[:, 1], (n, arm.n))


@pytest.mark.parametrize("arm", [ARM, tilted_arm()], ids=["default", "tilted"])
def test_fk_batch_matches_fk_row_by_row(arm: ArmModel) -> None:
    """Every output of fk_batch equals ArmModel.fk at 64 random configurations."""
    q = random_q(arm, 64, 3)
    b = arm.fk_batch(q)
    for i in range(len(q)):
        p = arm.fk(q[i])
        np.testing.assert_allclose(b.hand[i], p.hand, atol=1e-12)
        np.testing.assert_allclose(b.joint_positions[i], p.joint_positions, atol=1e-12)
        np.testing.assert_allclose(b.joint_axes[i], p.joint_axes, atol=1e-12)
        np.testing.assert_allclose(b.rotation[i], p.joint_rotations[-1], atol=1e-12)


def test_fk_batch_rejects_wrong_shape() -> None:
    """q must be (B, n)."""
    with pytest.raises(ValueError, match=r"shape \(B, 5\)"):
        ARM.fk_batch(np.zeros(5))


def _fk_targets(arm: ArmModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    b = arm.fk_batch(q)
    hand = arm.description.hand
    return (b.hand, b.rotation @ np.array(hand.palm_normal),
            b.rotation @ np.array(hand.finger_axis))


def test_solve_reach_batch_reaches_targets_that_an_arm_pose_produced() -> None:
    """Hand positions made by forward kinematics from random angles are reached within the
    tolerance, inside the joint limits; asking for the palm direction too turns the palms
    closer to it than a position-only solve does."""
    q_true = random_q(ARM, 40, 5)
    pos, normal, finger = _fk_targets(ARM, q_true)
    # Poses a local method can reach from home: in front of the arm, not panned far round.
    front = (pos[:, 0] > 0.08) & (np.abs(q_true[:, 0]) < 1.2)
    pos, normal, finger = pos[front], normal[front], finger[front]
    oriented = solve_reach_batch(ARM, pos, normal, finger)
    plain = solve_reach_batch(ARM, pos)
    for res in (oriented, plain):
        assert np.mean(res.error_m <= 1e-4) > 0.8, res.error_m
        assert np.all(res.q >= ARM.limits[:, 0]) and np.all(res.q <= ARM.limits[:, 1])

    def normal_error(q: np.ndarray) -> float:
        return float(np.mean([np.linalg.norm(ARM.fk(x).palm_normal - n)
                              for x, n in zip(q, normal)]))

    assert normal_error(oriented.q) < 0.5 * normal_error(plain.q)


def test_solve_reach_batch_rows_do_not_depend_on_the_batch() -> None:
    """A row's angles and error are the same, bit for bit, alone or among other rows."""
    q_true = random_q(ARM, 12, 11)
    pos, normal, finger = _fk_targets(ARM, q_true)
    whole = solve_reach_batch(ARM, pos, normal, finger)
    for i in range(len(pos)):
        one = solve_reach_batch(ARM, pos[i:i + 1], normal[i:i + 1], finger[i:i + 1])
        assert np.array_equal(one.q[0], whole.q[i])
        assert one.error_m[0] == whole.error_m[i]


def test_out_of_reach_target_is_approached_and_reported() -> None:
    """A target twice the reach away stops short (error > 0.3 m) inside the limits."""
    far = ARM.shoulder + np.array([0.7, 0.0, 0.0])
    res = solve_reach_batch(ARM, far[None])
    assert res.error_m[0] > 0.3
    assert ARM.within_limits(res.q[0])


def test_solve_reach_batch_validates_inputs() -> None:
    """Non-finite or mis-shaped targets raise ValueError; a bad config names its field."""
    with pytest.raises(ValueError, match="finite"):
        solve_reach_batch(ARM, np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="normals"):
        solve_reach_batch(ARM, np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="iterations"):
        BatchIKConfig(iterations=0)


def _pairs() -> list[tuple[Character, Character]]:
    """Feasible and infeasible scenes: default, shifted, turned, scaled, dominant, too far."""
    out = []
    for sep, h, yaw, scales, dom in ((0.40, 0.0, 0.0, (1.0, 1.0), (0.5, 0.5)),
                                     (0.30, 0.0, 0.0, (1.0, 1.0), (0.5, 0.5)),
                                     (0.45, 0.05, 20.0, (0.9, 1.1), (0.8, 0.2)),
                                     (0.50, -0.08, -40.0, (1.2, 0.8), (0.3, 0.9)),
                                     (1.00, 0.0, 0.0, (1.0, 1.0), (0.5, 0.5))):
        left = Character.build("left", (-sep / 2, 0.0, 0.0), 0.0, scale=scales[0],
                               dominance=dom[0])
        right = Character.build("right", (sep / 2, 0.02, h), math.pi + math.radians(yaw),
                                scale=scales[1], dominance=dom[1])
        out.append((left, right))
    return out


def test_plan_batch_equals_plan_handshake_pair_by_pair() -> None:
    """Planning many pairs at once gives each pair exactly its own plan or error."""
    pairs = _pairs()
    batch = plan_batch(pairs)
    kinds = []
    for (left, right), got in zip(pairs, batch):
        try:
            want = plan_handshake(left, right)
        except InteractionError as exc:
            assert isinstance(got, InteractionError) and str(got) == str(exc)
            kinds.append("infeasible")
            continue
        assert not isinstance(got, InteractionError)
        assert got.weight == want.weight
        np.testing.assert_array_equal(got.contact, want.contact)
        np.testing.assert_array_equal(got.shake, want.shake)
        for name in ("left", "right"):
            np.testing.assert_array_equal(got.q_contact[name], want.q_contact[name])
        kinds.append("feasible")
    assert "feasible" in kinds and "infeasible" in kinds


def test_planned_angles_reach_the_grip_targets_on_turned_and_scaled_arms() -> None:
    """For mounted, turned and scaled arms the plan's angles put each hand on its grip target
    (the batch solves in the unmounted, unscaled frame and must map back exactly)."""
    for left, right in _pairs()[2:4]:
        plan = plan_handshake(left, right)
        for ch in (left, right):
            pose = ch.arm.fk(plan.q_contact[ch.name])
            t = plan.targets[ch.name]
            assert np.linalg.norm(pose.hand - t.position) < 1e-3
            np.testing.assert_allclose(t.position, grip_target(ch.arm, plan.contact).position,
                                       atol=1e-12)


def test_plan_batch_start_angles_are_used() -> None:
    """q_start replaces the home pose as the IK start, and an empty batch plans nothing."""
    left, right = facing_pair()
    plan = plan_handshake(left, right)
    again = plan_batch([(left, right)], q_start=[dict(plan.q_contact)])[0]
    assert not isinstance(again, InteractionError)
    np.testing.assert_allclose(again.q_contact["left"], plan.q_contact["left"], atol=1e-6)
    assert plan_batch([]) == []


def _random_reach_problems(arm: ArmModel, b: int, seed: int) -> tuple[np.ndarray, ...]:
    """Targets near random poses (directions perturbed) and random start angles."""
    rng = np.random.default_rng(seed)
    pose = arm.fk_batch(random_q(arm, b, seed))
    hand = arm.description.hand
    dirs = []
    for axis in (hand.palm_normal, hand.finger_axis):
        d = pose.rotation @ np.array(axis) + rng.normal(0.0, 0.1, (b, 3))
        dirs.append(d / np.linalg.norm(d, axis=1)[:, None])
    pos = pose.hand + rng.normal(0.0, 0.02, (b, 3))
    return pos, dirs[0], dirs[1], random_q(arm, b, seed + 1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_float_rows_give_the_numpy_path_floats(monkeypatch: pytest.MonkeyPatch, seed: int) -> None:
    """Small batches solved row by row in plain floats equal the numpy path bit for bit, with
    both palm directions, one, or none; the problems press joints on their limits, damp near
    singularities and hand rows to numpy where the projector needs it."""
    import hs_robot.arm.batch_ik as batch_ik
    from hs_robot.handshake.model import _planning_model

    arm = _planning_model(ArmDescription.default(), 0.05)  # what the planner solves on
    assert batch_ik.float_path_exact(arm)
    cfg = BatchIKConfig(iterations=60, direction_tolerance=0.005)
    for trial in range(6):
        pos, normal, finger, q0 = _random_reach_problems(arm, 6, 100 * seed + trial)
        for args in ((pos, normal, finger), (pos, normal, None), (pos, None, None)):
            monkeypatch.setattr(batch_ik, "FLOAT_ROWS", 0)
            ref = solve_reach_batch(arm, *args, q0, config=cfg)
            monkeypatch.setattr(batch_ik, "FLOAT_ROWS", 8)
            rows = solve_reach_batch(arm, *args, q0, config=cfg)
            for a, b in zip(ref, rows):
                assert np.array_equal(a, b)


def test_small_fk_batch_through_the_chain_gives_the_numpy_floats(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """fk_batch of a few rows (the generated chain) equals its numpy loop bit for bit."""
    import hs_robot.arm.model as arm_model

    arm = ArmModel(ArmDescription.default().with_mounting((0.3, -0.2, 0.05), 0.7)
                   .with_scale(1.3))
    assert arm.coordinate_chain and not tilted_arm().coordinate_chain
    q = random_q(arm, 5, 9)
    small = arm.fk_batch(q)
    monkeypatch.setattr(arm_model, "SMALL_BATCH", 0)
    for a, b in zip(small, arm.fk_batch(q)):
        assert a.shape == b.shape and np.array_equal(a, b)


def test_arms_off_the_coordinate_axes_take_the_numpy_path() -> None:
    """An arm with a tilted wrist axis is not solved in floats (its chain computes other
    floats than fk_batch), and its small batches still reach their targets."""
    import hs_robot.arm.batch_ik as batch_ik

    arm = tilted_arm()
    assert not batch_ik.float_path_exact(arm)
    q_true = random_q(arm, 4, 21)
    res = solve_reach_batch(arm, arm.fk_batch(q_true).hand, q0=q_true + 0.05)
    assert np.all(res.error_m <= 1e-4)


@pytest.mark.parametrize("n", [1, 3, 5, 7])
@pytest.mark.parametrize("k", [1, 3, 6])
def test_written_out_damped_solve_is_the_loops(n: int, k: int) -> None:
    """The damped null-space solve generated for n joints and k rows gives the floats of its
    loops: J2 N and its Gram summed term by term, then cholesky_solve."""
    import math as m

    from hs_robot.arm.floatmath import cholesky_solve
    from hs_robot.arm.unrolled_ik import damped_solve

    rng = np.random.default_rng(10 * n + k)
    for _ in range(20):
        rows = rng.normal(size=(k, n)).tolist()
        nul = rng.normal(size=(n, n)).tolist()
        err = rng.normal(size=k).tolist()
        j2n = []
        for r in rows:
            line = [r[0] * x for x in nul[0]]
            for rm, nrow in zip(r[1:], nul[1:]):
                line = [acc + rm * x for acc, x in zip(line, nrow)]
            j2n.append(line)
        g = [[j2n[0][i] * j2n[0][j] for j in range(i + 1)] for i in range(n)]
        rhs = [x * err[0] for x in j2n[0]]
        for line, e in zip(j2n[1:], err[1:]):
            for i in range(n):
                for j in range(i + 1):
                    g[i][j] += line[i] * line[j]
                rhs[i] += line[i] * e
        for i in range(n):
            for j in range(i):
                g[i][j] += 0.0
            g[i][i] += 0.01
        assert damped_solve(n, k)(rows, nul, err, 0.01) == cholesky_solve(g, rhs, m.sqrt)
