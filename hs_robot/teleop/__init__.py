"""Teleoperation: operator sources and the logic that turns their commands into safe targets.

The operator sources are a leader arm, a pose stream and a synthetic person; the logic that makes
follower targets of their commands is pure.

- :mod:`~hs_robot.teleop.command`: :class:`OperatorCommand`, the :class:`OperatorSource` interface.
- :mod:`~hs_robot.teleop.address`, :mod:`~hs_robot.teleop.wire`, :mod:`~hs_robot.teleop.keyfile`,
  :mod:`~hs_robot.teleop.listener`, :mod:`~hs_robot.teleop.sender`: the UDP pose stream,
  authenticated with HMAC-SHA256 off loopback.
- :mod:`~hs_robot.teleop.watchdog`: stale input -> hold -> safe stop.
- :mod:`~hs_robot.teleop.workspace`, :mod:`~hs_robot.teleop.cartesian`: the workspace box and the
  clutched, relative Cartesian mapping.
- :mod:`~hs_robot.teleop.engage`: the bumpless joint-space engage slew.
- :mod:`~hs_robot.teleop.leader`, :mod:`~hs_robot.teleop.grip`: leader-arm joint and grip mapping.
- :mod:`~hs_robot.teleop.patterns`, :mod:`~hs_robot.teleop.synthetic`: operator motions (the
  synthetic person) and a source that plays them.
- :mod:`~hs_robot.teleop.motion`: leader motions (joint angles over time), incl. hand patterns
  solved into joints; :mod:`~hs_robot.teleop.leader_source`: the leader arm on its bus.
- :mod:`~hs_robot.teleop.follower`: engaged commands -> a follower's joint commands (joint slew and
  mirror; Cartesian and IK); :mod:`~hs_robot.teleop.source`: the frame runner's command source
  (watchdog, clutch, engage, latency); :mod:`~hs_robot.teleop.run`: one run end to end, its
  report (``hs_robot.teleop/1``) and recording.
- :mod:`~hs_robot.teleop.latency`: input-to-command percentiles, motion latency.

See docs/teleop.md for the wire format, authentication, key files, the watchdog and the engage
contract.
"""

from hs_robot.teleop.address import Endpoint, parse_address
from hs_robot.teleop.cartesian import CartesianMapping, CartesianStep
from hs_robot.teleop.command import OperatorCommand, OperatorSource
from hs_robot.teleop.engage import (
    EngageConfig,
    EngageRefusedError,
    SlewPlan,
    SlewStep,
    joint_gap,
    plan_slew,
    slew_step,
)
from hs_robot.teleop.follower import CartesianFollower, FollowerMapping, JointFollower
from hs_robot.teleop.grip import GripRange
from hs_robot.teleop.keyfile import load_key, write_key_file
from hs_robot.teleop.latency import latency_summary_ms, motion_latency_ms
from hs_robot.teleop.leader import LeaderMapping, load_leader_mapping
from hs_robot.teleop.listener import PoseListener
from hs_robot.teleop.motion import JointMotion, parse_motion
from hs_robot.teleop.patterns import HumanShake, Pattern, PatternSample, parse_pattern
from hs_robot.teleop.run import TeleopRun, TeleopSettings, run_teleop
from hs_robot.teleop.sender import PoseSender
from hs_robot.teleop.source import LoopClock, TeleopConfig, TeleopSource
from hs_robot.teleop.synthetic import JointMotionSource, PatternSource
from hs_robot.teleop.watchdog import InputWatchdog, WatchdogConfig, WatchdogState
from hs_robot.teleop.wire import DropReason, PacketError, decode_packet, encode_packet
from hs_robot.teleop.workspace import WorkspaceBox

__all__ = [
    "CartesianFollower",
    "CartesianMapping",
    "CartesianStep",
    "DropReason",
    "Endpoint",
    "EngageConfig",
    "EngageRefusedError",
    "FollowerMapping",
    "GripRange",
    "HumanShake",
    "InputWatchdog",
    "JointFollower",
    "JointMotion",
    "JointMotionSource",
    "LeaderMapping",
    "LoopClock",
    "OperatorCommand",
    "OperatorSource",
    "PacketError",
    "Pattern",
    "PatternSample",
    "PatternSource",
    "PoseListener",
    "PoseSender",
    "SlewPlan",
    "SlewStep",
    "TeleopConfig",
    "TeleopRun",
    "TeleopSettings",
    "TeleopSource",
    "WatchdogConfig",
    "WatchdogState",
    "WorkspaceBox",
    "decode_packet",
    "encode_packet",
    "joint_gap",
    "latency_summary_ms",
    "load_key",
    "load_leader_mapping",
    "motion_latency_ms",
    "parse_address",
    "parse_motion",
    "parse_pattern",
    "plan_slew",
    "run_teleop",
    "slew_step",
    "write_key_file",
]
