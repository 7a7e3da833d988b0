"""Forward kinematics and Jacobians of an arm description.

The hot path (``chain``) is plain float arithmetic: on 3-vectors numpy's per-call overhead costs
more than the arithmetic itself (figures in docs/reference/cpython-costs.md). The public
methods wrap it in numpy arrays.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hs_robot.arm.description import ArmDescription, Vec3
from hs_robot.arm.unrolled import unrolled_chain

FloatArray = npt.NDArray[np.float64]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]  # row-major


class Chain(NamedTuple):
    """Float-only FK result used by the controllers' hot paths (world frame, m)."""

    positions: list[Vec3]  # joint origins, one per chain joint
    axes: list[Vec3]  # joint axes (unit)
    rotation: Mat3  # rotation of the last chain joint's frame
    hand: Vec3  # grip anchor


class ArmPose(NamedTuple):
    """World pose of an arm at one joint configuration.

    Attributes:
        joint_positions: (n, 3) joint frame origins [m].
        joint_axes: (n, 3) unit joint axes.
        joint_rotations: (n, 3, 3) joint frame orientations.
        elbow: (3,) elbow point [m].
        hand: (3,) grip anchor point [m].
        palm_normal: (3,) unit vector leaving the palm.
        finger: (3,) unit finger direction.
        shoulder: (3,) shoulder point (origin of the second joint) [m].
    """

    joint_positions: FloatArray
    joint_axes: FloatArray
    joint_rotations: FloatArray
    elbow: FloatArray
    hand: FloatArray
    palm_normal: FloatArray
    finger: FloatArray
    shoulder: FloatArray


class BatchPose(NamedTuple):
    """World poses of one arm at B joint configurations (:meth:`ArmModel.fk_batch`).

    Attributes:
        joint_positions: (B, n, 3) joint frame origins [m].
        joint_axes: (B, n, 3) unit world joint axes.
        rotation: (B, 3, 3) rotation of the last chain joint's frame.
        hand: (B, 3) grip anchor points [m].
    """

    joint_positions: FloatArray
    joint_axes: FloatArray
    rotation: FloatArray
    hand: FloatArray


def _rot(axis: Vec3, angle: float) -> Mat3:
    x, y, z = axis
    c = math.cos(angle)
    s = math.sin(angle)
    t = 1.0 - c
    return (
        t * x * x + c, t * x * y - s * z, t * x * z + s * y,
        t * x * y + s * z, t * y * y + c, t * y * z - s * x,
        t * x * z - s * y, t * y * z + s * x, t * z * z + c,
    )


def _rot_batch(axis: FloatArray, angles: FloatArray) -> FloatArray:
    """(B, 3, 3) rotations about one unit ``axis`` by B ``angles`` [rad] (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    c = np.cos(angles)[:, None, None]
    s = np.sin(angles)[:, None, None]
    out: FloatArray = np.eye(3) + s * k + (1.0 - c) * (k @ k)
    return out


def _mul(a: Mat3, b: Mat3) -> Mat3:
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (
        a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8,
    )


def _apply(r: Mat3, v: Vec3) -> Vec3:
    return (
        r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
        r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
        r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
    )


#: fk_batch of at most this many rows runs through the generated chain (see fk_batch).
SMALL_BATCH = 8


@functools.cache
def trig_agrees() -> bool:
    """True if numpy's float64 cos and sin give math's floats (here: the same libm).

    :meth:`ArmModel.fk_batch` takes numpy's, the generated :attr:`ArmModel.chain` math's; only
    where they agree do the two compute the same floats for a
    :attr:`ArmModel.coordinate_chain` arm. Checked once, on 4097 angles over [-7, 7] rad.
    """
    x = np.linspace(-7.0, 7.0, 4097)
    xs = x.tolist()
    same: bool = (np.cos(x).tolist() == [math.cos(v) for v in xs]
                  and np.sin(x).tolist() == [math.sin(v) for v in xs])
    return same


def _axis_kind(axis: Vec3) -> tuple[int, float]:
    """(1, 2 or 3, sign) if ``axis`` is +-x, +-y or +-z exactly, else (0, 1.0)."""
    for i in range(3):
        if abs(axis[i]) == 1.0 and all(axis[j] == 0.0 for j in range(3) if j != i):
            return i + 1, axis[i]
    return 0, 1.0


def _offset_kind(o: Vec3) -> int:
    """1 or 3 if offset ``o`` lies along x or z only (the default arm's links), else 0."""
    if o[1] == 0.0 and o[2] == 0.0:
        return 1
    if o[0] == 0.0 and o[1] == 0.0:
        return 3
    return 0


class ArmModel:
    """Kinematics of one mounted, scaled arm.

    Joint angles ``q`` are for the n positioning joints (the gripper is separate), in [rad].

    Attributes:
        chain: forward kinematics in plain floats (world frame): ``chain(q)`` for exactly n
            joint angles (a sequence or a (n,) array) -> :class:`Chain`. It is the controllers'
            hot path, so it is generated for this arm at load time (:mod:`hs_robot.arm.unrolled`:
            the joint loop unrolled, each joint's offset and axis as constants, a joint about a
            coordinate axis updating only the two rotation columns it mixes). Same floats as
            the loop over the joints it replaces.
        hand_at: ``chain(q).hand`` alone, generated the same way without the joints' frames.
    """

    chain: Callable[[Sequence[float] | FloatArray], Chain]
    hand_at: Callable[[Sequence[float] | FloatArray], Vec3]

    def __init__(self, description: ArmDescription) -> None:
        self.description = description
        s = description.scale
        self._origins: list[Vec3] = [
            (j.origin[0] * s, j.origin[1] * s, j.origin[2] * s) for j in description.joints
        ]
        self._axes: list[Vec3] = [j.axis for j in description.joints]
        # (origin, axis, kind, sign) per joint for chain(): kind 1/2/3 = axis along x/y/z.
        self._chain_spec = [(o, a, *_axis_kind(a), _offset_kind(o))
                            for o, a in zip(self._origins, self._axes)]
        h = description.hand
        self._anchor: Vec3 = (h.grip_anchor[0] * s, h.grip_anchor[1] * s, h.grip_anchor[2] * s)
        yaw = description.mounting.yaw
        self._base_rot: Mat3 = _rot((0.0, 0.0, 1.0), yaw)
        self._base_pos: Vec3 = description.mounting.position
        self._elbow_index = description.joint_names.index(description.elbow_joint)
        self.joint_names: tuple[str, ...] = description.joint_names
        self.n: int = len(description.joints)
        lim = np.array([[j.lower, j.upper] for j in description.joints], dtype=np.float64)
        lim.setflags(write=False)
        self.limits: FloatArray = lim  # (n, 2) [rad]
        spd = np.array([j.max_speed for j in description.joints], dtype=np.float64)
        spd.setflags(write=False)
        self.max_speed: FloatArray = spd  # (n,) [rad/s]
        home = np.array(description.home, dtype=np.float64)
        home.setflags(write=False)
        self.home: FloatArray = home  # (n,) [rad]
        # Reach: the longest distance from the shoulder to the hand, links stretched.
        lengths = [math.dist((0, 0, 0), o) for o in self._origins[2:]]
        lengths.append(math.dist((0, 0, 0), self._anchor))
        self.reach: float = float(sum(lengths))  # [m]
        self._build_chain()

    @classmethod
    def default(cls) -> ArmModel:
        """The embedded Koch v1.1-class arm at the origin, facing +x."""
        return cls(ArmDescription.default())

    @property
    def scale(self) -> float:
        """The factor on every length of the arm (its description's ``scale``)."""
        return self.description.scale

    @property
    def palm_thickness(self) -> float:
        """Scaled palm thickness [m]."""
        return self.description.hand.palm_thickness * self.description.scale

    @property
    def base_position(self) -> FloatArray:
        """World position of the base [m]."""
        return np.array(self._base_pos, dtype=np.float64)

    @property
    def yaw(self) -> float:
        """The base's yaw about +z [rad]."""
        return self.description.mounting.yaw

    @property
    def shoulder(self) -> FloatArray:
        """World position of the shoulder (second joint's origin) at zero pan [m]."""
        return np.array(self.chain([0.0] * self.n).positions[1], dtype=np.float64)

    def forward_dir(self) -> FloatArray:
        """Unit vector the arm faces at zero pan (world, horizontal)."""
        return np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0])

    @property
    def coordinate_chain(self) -> bool:
        """True if every joint turns about a coordinate axis and every link lies along one.

        :attr:`chain` and :meth:`fk_batch` then compute the same floats (the same operations
        in the same order), so a row of a batch may be solved with either.
        """
        return all(kind != 0 and okind != 0 for _, _, kind, _, okind in self._chain_spec)

    # --- hot path -------------------------------------------------------------------------
    def _build_chain(self) -> None:
        """Generate this arm's :attr:`chain` and :attr:`hand_at` (:mod:`hs_robot.arm.unrolled`)."""
        helpers = {"_Chain": Chain, "_mul": _mul, "_rot": _rot, "_ndarray": np.ndarray}
        self.chain = unrolled_chain(self._base_rot, self._base_pos, self._chain_spec,
                                    self._anchor, helpers)
        self.hand_at = unrolled_chain(self._base_rot, self._base_pos, self._chain_spec,
                                      self._anchor, helpers, hand_only=True)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the generated :attr:`chain` and :attr:`hand_at` (made at run time)."""
        state = dict(self.__dict__)
        state.pop("chain", None)
        state.pop("hand_at", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled arm and generate its :attr:`chain` again."""
        self.__dict__.update(state)
        self._build_chain()

    def hand_rotation_axes(self, rotation: Mat3) -> tuple[Vec3, Vec3]:
        """World palm normal and finger direction for a last-frame rotation."""
        h = self.description.hand
        return _apply(rotation, h.palm_normal), _apply(rotation, h.finger_axis)

    # --- public numpy API -------------------------------------------------------------------
    def fk(self, q: npt.ArrayLike) -> ArmPose:
        """World pose of every joint frame, the elbow, the hand and the palm directions."""
        qa = np.asarray(q, dtype=np.float64).reshape(self.n)
        r = self._base_rot
        p: Vec3 = self._base_pos
        pos = np.empty((self.n, 3))
        ax = np.empty((self.n, 3))
        rots = np.empty((self.n, 3, 3))
        for i, (origin, axis, angle) in enumerate(zip(self._origins, self._axes, qa)):
            o = _apply(r, origin)
            p = (p[0] + o[0], p[1] + o[1], p[2] + o[2])
            pos[i] = p
            ax[i] = _apply(r, axis)
            r = _mul(r, _rot(axis, float(angle)))
            rots[i] = np.array(r).reshape(3, 3)
        a = _apply(r, self._anchor)
        hand = np.array([p[0] + a[0], p[1] + a[1], p[2] + a[2]])
        normal, finger = self.hand_rotation_axes(r)
        return ArmPose(
            joint_positions=pos,
            joint_axes=ax,
            joint_rotations=rots,
            elbow=pos[self._elbow_index].copy(),
            hand=hand,
            palm_normal=np.array(normal),
            finger=np.array(finger),
            shoulder=pos[1].copy(),
        )

    def fk_batch(self, q: npt.ArrayLike) -> BatchPose:
        """Forward kinematics of B configurations at once, ``q`` (B, n) [rad].

        Vectorised over B, the rotation kept as its three columns (B, 3): a joint about a
        coordinate axis mixes two of them, as in :meth:`chain`; other axes take a batched
        Rodrigues product. Per pose it costs a fraction of :meth:`chain` once B is in the
        hundreds, which is what batch planning (:mod:`hs_robot.arm.batch_ik`) needs.
        """
        qa = np.asarray(q, dtype=np.float64)
        if qa.ndim != 2 or qa.shape[1] != self.n:
            raise ValueError(f"fk_batch: q must have shape (B, {self.n}), got {qa.shape}")
        b = qa.shape[0]
        if b <= SMALL_BATCH and self.coordinate_chain and trig_agrees():
            # A few rows cost less through the generated chain, which computes these floats.
            chains = [self.chain(row) for row in qa.tolist()]
            rot = np.array([c.rotation for c in chains]).reshape(b, 3, 3)
            return BatchPose(np.array([c.positions for c in chains]).reshape(b, self.n, 3),
                             np.array([c.axes for c in chains]).reshape(b, self.n, 3), rot,
                             np.array([c.hand for c in chains]).reshape(b, 3))
        base = np.array(self._base_rot).reshape(3, 3)
        cols = [np.tile(base[:, j], (b, 1)) for j in range(3)]  # R's columns, (B, 3) each
        p = np.tile(np.array(self._base_pos, dtype=np.float64), (b, 1))
        pos = np.empty((b, self.n, 3))
        axes = np.empty((b, self.n, 3))
        for i, ((ox, oy, oz), axis, kind, sg, okind) in enumerate(self._chain_spec):
            if okind == 1:
                p = p + cols[0] * ox
            elif okind == 3:
                p = p + cols[2] * oz
            else:
                p = p + cols[0] * ox + cols[1] * oy + cols[2] * oz
            pos[:, i] = p
            angle = qa[:, i]
            if kind:
                k = kind - 1
                axes[:, i] = sg * cols[k]
                a, bb = ((1, 2), (2, 0), (0, 1))[k]  # R_k(t) mixes these columns
                c = np.cos(angle)[:, None]
                s = (sg * np.sin(angle))[:, None]
                cols[a], cols[bb] = cols[a] * c + cols[bb] * s, cols[bb] * c - cols[a] * s
            else:
                x, y, z = axis
                axes[:, i] = cols[0] * x + cols[1] * y + cols[2] * z
                rot = _rot_batch(np.array(axis), angle)  # (B, 3, 3)
                cols = [cols[0] * rot[:, 0, j, None] + cols[1] * rot[:, 1, j, None]
                        + cols[2] * rot[:, 2, j, None] for j in range(3)]
        ax, ay, az = self._anchor
        hand = p + cols[0] * ax + cols[1] * ay + cols[2] * az
        return BatchPose(pos, axes, np.stack(cols, axis=2), hand)

    def jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """(3, n) geometric Jacobian of the hand point: d hand / d q [m/rad]."""
        c = self.chain(np.asarray(q, dtype=np.float64).reshape(self.n))
        hx, hy, hz = c.hand
        jac = np.empty((3, self.n))
        for i, ((px, py, pz), (wx, wy, wz)) in enumerate(zip(c.positions, c.axes)):
            dx, dy, dz = hx - px, hy - py, hz - pz
            jac[0, i] = wy * dz - wz * dy
            jac[1, i] = wz * dx - wx * dz
            jac[2, i] = wx * dy - wy * dx
        return jac

    def angular_jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """(3, n) angular-velocity Jacobian of the hand frame: columns are world joint axes."""
        c = self.chain(np.asarray(q, dtype=np.float64).reshape(self.n))
        out: FloatArray = np.array(c.axes, dtype=np.float64).T.copy()
        return out

    def palm_normal_jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """(3, n) Jacobian of the palm normal: d n / d q = axis_i x n."""
        qa = np.asarray(q, dtype=np.float64).reshape(self.n)
        c = self.chain(qa)
        n, _ = self.hand_rotation_axes(c.rotation)
        w = np.array(c.axes)  # (n, 3)
        out: FloatArray = np.cross(w, np.array(n, dtype=np.float64)).T.copy()
        return out

    def clip(self, q: npt.ArrayLike) -> FloatArray:
        """Joint angles clipped into the limits."""
        return np.clip(np.asarray(q, dtype=np.float64), self.limits[:, 0], self.limits[:, 1])

    def within_limits(self, q: npt.ArrayLike, tol: float = 1e-9) -> bool:
        """Whether every joint of ``q`` [rad] lies within its limits (``tol`` slack)."""
        qa = np.asarray(q, dtype=np.float64)
        return bool(np.all(qa >= self.limits[:, 0] - tol) and np.all(qa <= self.limits[:, 1] + tol))

    def neutral_hand(self) -> FloatArray:
        """Hand position at the home pose [m]."""
        return np.array(self.chain(self.home).hand, dtype=np.float64)
