"""Servo and mass parameters of the MuJoCo twin, loaded from ``sim/actuators.toml``.

The file documents each value and its source; this module validates it and derives the MuJoCo
quantities (position gain, joint damping) from the servo data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hs_robot.arm import JOINT_NAMES
from hs_robot.config import get_float, get_str, get_vector, load_toml
from hs_robot.errors import ConfigError
from hs_robot.resources import sim_dir

#: Pulses per radian of an X-series encoder (4096 per turn).
PULSES_PER_RAD = 4096.0 / (2.0 * math.pi)
#: PWM units at 100 % duty (X-series "PWM Limit" maximum).
PWM_FULL = 885.0
#: The firmware divides Position P Gain by 128.
P_GAIN_DIVISOR = 128.0

INTEGRATORS = ("Euler", "implicit", "implicitfast", "RK4")
GRIPPER = "gripper"


def actuator_file() -> Path:
    """The committed actuator file, ``sim/actuators.toml``."""
    return sim_dir() / "actuators.toml"


@dataclass(frozen=True)
class ServoSpec:
    """One servo model.

    Attributes:
        name: key in the file, e.g. ``xl330_m288``.
        stall_torque: [N·m] at the supply voltage; the actuator's force limit.
        no_load_speed: [rad/s].
        gear_ratio: [-] (documentation; ``armature`` already includes it).
        mass: [kg].
        size: (3,) housing W × H × D [m].
        armature: reflected rotor and gear inertia [kg·m²].
        friction_loss: Coulomb friction [N·m].
        viscous_friction: [N·m·s/rad], on top of the back-EMF damping.
        position_p_gain: firmware Position P Gain [firmware units].
        velocity_lag: how far [s] the joint trails a goal moving at constant speed; it sets the
            derivative gain (see :attr:`kv`). One lag for every joint keeps a lagging hand on its
            path instead of cutting corners.
    """

    name: str
    stall_torque: float
    no_load_speed: float
    gear_ratio: float
    mass: float
    size: tuple[float, float, float]
    armature: float
    friction_loss: float
    viscous_friction: float
    position_p_gain: float
    velocity_lag: float

    def __post_init__(self) -> None:
        if self.kv < 0.0:
            raise ConfigError(f"servo {self.name}", "velocity_lag",
                              f"must be at least damping / kp = {self.damping / self.kp:.4g} s, "
                              f"got {self.velocity_lag:g}")

    @property
    def kp(self) -> float:
        """Position gain [N·m/rad] equivalent to the firmware P gain."""
        duty_per_rad = self.position_p_gain / P_GAIN_DIVISOR * PULSES_PER_RAD / PWM_FULL
        return duty_per_rad * self.stall_torque

    @property
    def damping(self) -> float:
        """Joint damping [N·m·s/rad]: back-EMF slope of the torque-speed line plus viscous."""
        return self.stall_torque / self.no_load_speed + self.viscous_friction

    @property
    def kv(self) -> float:
        """Derivative gain [N·m·s/rad] (the firmware's D term, acting on the joint velocity).

        At constant goal speed v the servo trails by e with kp e = (kv + damping) v, so
        kv = velocity_lag × kp − damping gives a lag of ``velocity_lag`` seconds.
        """
        return self.velocity_lag * self.kp - self.damping


@dataclass(frozen=True)
class PalmContact:
    """How a hand's surfaces meet the partner's (MuJoCo's direct contact softness).

    ``solref = (-stiffness, -damping)``: a contact pressed in by r [m] at v [m/s] is pushed back
    toward the reference acceleration -stiffness * r - damping * v (MuJoCo's soft-constraint
    model, independent of the bodies' masses).

    Attributes:
        touch_tolerance: half a palm's thickness less this (at scale 1 [m]) bounds the wrist
            links' radius, so that in a grip the partner's palm stays clear of them.
        stiffness: [1/s²].
        damping: [1/s].
    """

    touch_tolerance: float
    stiffness: float
    damping: float


@dataclass(frozen=True)
class TwinConfig:
    """Everything the scene generator needs besides the arm descriptions.

    Attributes:
        timestep: largest physics step [s].
        integrator: MuJoCo integrator name.
        gravcomp: compensate gravity on every arm body (False: gravity sag is real).
        joint_servos: joint name (the five chain joints and ``gripper``) -> servo name.
        servos: servo name -> spec.
        link_masses: joint name -> mass [kg] of the printed link moved by that joint, scale 1.
        gripper_hold: gripper angle at connect (and in videos without gripper data) [rad].
        palm: how the palms meet the partner's hand.
        jaw: how the jaw's pad meets the partner's hand (frictionless: it rolls).
    """

    timestep: float
    integrator: str
    gravcomp: bool
    joint_servos: Mapping[str, str]
    servos: Mapping[str, ServoSpec]
    link_masses: Mapping[str, float]
    gripper_hold: float
    palm: PalmContact
    jaw: PalmContact

    def servo_for(self, joint: str) -> ServoSpec:
        """The servo model that drives ``joint``."""
        return self.servos[self.joint_servos[joint]]

    @classmethod
    def default(cls) -> TwinConfig:
        """The committed ``sim/actuators.toml``."""
        return load_twin_config(actuator_file())


def _servo(raw: Any, src: str, name: str) -> ServoSpec:
    if not isinstance(raw, Mapping):
        raise ConfigError(src, f"servo.{name}", "must be a table")
    p = f"servo.{name}."
    size = get_vector(raw, "size", src, p)
    for i, v in enumerate(size):
        if not 0.0 < v < 1.0:
            raise ConfigError(src, f"{p}size[{i}]", f"must be in (0, 1) m, got {v:g}")
    return ServoSpec(
        name=name,
        stall_torque=get_float(raw, "stall_torque", src, p, lo=0.0, hi=1000.0, lo_open=True),
        no_load_speed=get_float(raw, "no_load_speed", src, p, lo=0.0, hi=1000.0, lo_open=True),
        gear_ratio=get_float(raw, "gear_ratio", src, p, lo=1.0, hi=10000.0),
        mass=get_float(raw, "mass", src, p, lo=0.0, hi=100.0, lo_open=True),
        size=(size[0], size[1], size[2]),
        armature=get_float(raw, "armature", src, p, lo=0.0, hi=10.0),
        friction_loss=get_float(raw, "friction_loss", src, p, lo=0.0, hi=100.0),
        viscous_friction=get_float(raw, "viscous_friction", src, p, lo=0.0, hi=100.0),
        position_p_gain=get_float(raw, "position_p_gain", src, p, lo=0.0, hi=16383.0,
                                  lo_open=True),
        velocity_lag=get_float(raw, "velocity_lag", src, p, lo=0.0, hi=1.0, lo_open=True),
    )


def load_twin_config(path: str | Path) -> TwinConfig:
    """Load and validate an actuator file; errors name the file and the field."""
    src = str(path)
    data = load_toml(path)
    phys = data.get("physics", {})
    if not isinstance(phys, Mapping):
        raise ConfigError(src, "physics", "must be a table")
    integrator = get_str(phys, "integrator", src, "physics.", default="implicitfast")
    if integrator not in INTEGRATORS:
        raise ConfigError(src, "physics.integrator", f"must be one of {list(INTEGRATORS)}, "
                          f"got {integrator!r}")
    gravcomp = phys.get("gravcomp", False)
    if not isinstance(gravcomp, bool):
        raise ConfigError(src, "physics.gravcomp", f"must be true or false, got {gravcomp!r}")
    raw_servos = data.get("servo")
    if not isinstance(raw_servos, Mapping) or not raw_servos:
        raise ConfigError(src, "servo", "must hold one [servo.NAME] table per servo model")
    servos = {name: _servo(raw, src, name) for name, raw in raw_servos.items()}
    js = data.get("joint_servos")
    if not isinstance(js, Mapping):
        raise ConfigError(src, "joint_servos", "must be a table joint -> servo name")
    joint_servos: dict[str, str] = {}
    for joint in (*JOINT_NAMES, GRIPPER):
        name = get_str(js, joint, src, "joint_servos.")
        if name not in servos:
            raise ConfigError(src, f"joint_servos.{joint}",
                              f"must name one of {sorted(servos)}, got {name!r}")
        joint_servos[joint] = name
    links = data.get("links")
    if not isinstance(links, Mapping):
        raise ConfigError(src, "links", "must be a table of link masses")
    link_masses = {
        joint: get_float(links, joint, src, "links.", lo=0.0, hi=100.0, lo_open=True)
        for joint in (*JOINT_NAMES, GRIPPER)
    }
    palm = _contact(data, src, "palm")
    jaw = _contact(data, src, "jaw")
    return TwinConfig(
        timestep=get_float(phys, "timestep", src, "physics.", lo=1e-5, hi=0.002),
        integrator=integrator,
        gravcomp=gravcomp,
        joint_servos=joint_servos,
        servos=servos,
        link_masses=link_masses,
        gripper_hold=get_float(links, "gripper_hold", src, "links.", lo=-2 * math.pi,
                               hi=2 * math.pi),
        palm=palm,
        jaw=jaw,
    )


def _contact(data: Mapping[str, Any], src: str, name: str) -> PalmContact:
    raw = data.get(name)
    if not isinstance(raw, Mapping):
        raise ConfigError(src, name, "must be a table")
    p = f"{name}."
    return PalmContact(
        touch_tolerance=get_float(raw, "touch_tolerance", src, p, lo=0.0, hi=0.05, default=0.0),
        stiffness=get_float(raw, "stiffness", src, p, lo=0.0, hi=1e7, lo_open=True),
        damping=get_float(raw, "damping", src, p, lo=0.0, hi=1e5, lo_open=True),
    )
