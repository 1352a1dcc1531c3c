"""The Crazyflie 2.x quadcopter (cf2x, X configuration) as a PyBullet body, built in code.

The constants are those of the Bitcraze Crazyflie 2.x as used by gym-pybullet-drones
(``cf2x.urdf``): mass 0.027 kg, arm 0.0397 m, thrust coefficient ``kf`` 3.16e-10 N/rpm^2,
torque coefficient ``km`` 7.94e-12 N m/rpm^2, thrust-to-weight ratio 2.25, inertia
``ixx = iyy = 1.4e-5`` and ``izz = 2.17e-5`` kg m^2.

Motor layout, seen from above with the body x axis forward (X configuration, the motors on
the diagonals at ``d = arm / sqrt(2)`` from both axes)::

        3 (+d, +d)      0 (+d, -d)      <- front (+x)
        2 (-d, +d)      1 (-d, -d)

Motor ``i`` pushes with ``kf * rpm_i**2`` along the body z axis at its position, and its
rotor drags the body about z with ``km * rpm_i**2``, alternating in sign
(``-0 +1 -2 +3``, the gym-pybullet-drones convention). The thrusts are applied as four
external forces in the body frame, the yaw drag as one body-frame torque, at every physics
substep (PyBullet clears external forces after each ``stepSimulation``).

Example:
    >>> import pybullet as p
    >>> client = p.connect(p.DIRECT)
    >>> body = build_drone(client, CF2X, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 1.0))
    >>> round(CF2X.hover_rpm)
    14468
    >>> p.disconnect(client)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import pybullet as p

#: One drone's motor command for one control step, in the form the physics loop applies:
#: ``((0, 0, f0), (0, 0, f1), (0, 0, f2), (0, 0, f3), (0, 0, yaw_torque))`` in the body frame.
MotorCommand = tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class Quadrotor:
    """Physical constants of an X-configuration quadrotor.

    Attributes:
        mass: kg.
        arm: distance from the centre to each motor, m.
        kf: thrust coefficient, N per rpm^2.
        km: rotor drag torque coefficient, N m per rpm^2.
        thrust2weight: maximum total thrust over weight; fixes ``max_rpm``.
        ixx: roll inertia, kg m^2.
        iyy: pitch inertia, kg m^2.
        izz: yaw inertia, kg m^2.
        gravity: m/s^2.
        radius: collision cylinder radius, m (the propeller guards' reach).
        height: collision cylinder height, m.
        weight: gravity force on the drone, N (derived).
        hover_rpm: rotor speed at which the four thrusts sum to the weight, about 14468 rpm
            (derived).
        max_rpm: rotor speed of full thrust, ``thrust2weight`` times the weight, about
            21703 rpm (derived).
        max_thrust: thrust of one motor at ``max_rpm``, N (derived).
        yaw_ratio: rotor drag torque per newton of thrust, ``km / kf``, m (derived).
        motor_positions: the four motor positions in the body frame, m (derived).
    """

    mass: float = 0.027
    arm: float = 0.0397
    kf: float = 3.16e-10
    km: float = 7.94e-12
    thrust2weight: float = 2.25
    ixx: float = 1.4e-5
    iyy: float = 1.4e-5
    izz: float = 2.17e-5
    gravity: float = 9.8
    radius: float = 0.06
    height: float = 0.025
    weight: float = field(init=False)
    hover_rpm: float = field(init=False)
    max_rpm: float = field(init=False)
    max_thrust: float = field(init=False)
    yaw_ratio: float = field(init=False)
    motor_positions: tuple[tuple[float, float, float], ...] = field(init=False)

    def __post_init__(self) -> None:
        # Derived constants, computed once: the controller reads them at every step.
        d = self.arm / math.sqrt(2.0)
        weight = self.mass * self.gravity
        derived = {
            "weight": weight,
            "hover_rpm": math.sqrt(weight / (4.0 * self.kf)),
            "max_rpm": math.sqrt(self.thrust2weight * weight / (4.0 * self.kf)),
            "max_thrust": self.thrust2weight * weight / 4.0,
            "yaw_ratio": self.km / self.kf,
            "motor_positions": ((d, -d, 0.0), (-d, -d, 0.0), (-d, d, 0.0), (d, d, 0.0)),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    def thrusts(self, rpms: Sequence[float]) -> tuple[float, float, float, float]:
        """The four motor thrusts (N) at ``rpms``."""
        kf = self.kf
        return (kf * rpms[0] ** 2, kf * rpms[1] ** 2, kf * rpms[2] ** 2, kf * rpms[3] ** 2)

    def command_from_rpm(self, rpms: Sequence[float]) -> MotorCommand:
        """The body-frame forces and yaw torque that four rotor speeds produce."""
        return self.command_from_thrusts(self.thrusts(rpms))

    def command_from_thrusts(self, f: Sequence[float]) -> MotorCommand:
        """The body-frame forces and yaw torque of four motor thrusts ``f`` (N, >= 0)."""
        yaw = self.yaw_ratio * (-f[0] + f[1] - f[2] + f[3])
        return (
            (0.0, 0.0, f[0]),
            (0.0, 0.0, f[1]),
            (0.0, 0.0, f[2]),
            (0.0, 0.0, f[3]),
            (0.0, 0.0, yaw),
        )

    def mix(
        self, thrust: float, tau_x: float, tau_y: float, tau_z: float
    ) -> tuple[float, float, float, float]:
        """Invert the X mixer: motor thrusts (N, clipped to ``[0, max_thrust]``) that give a
        collective ``thrust`` (N) and body torques ``tau_*`` (N m).

        The forward map is ``thrust = f0 + f1 + f2 + f3``, ``tau_x = d (-f0 - f1 + f2 + f3)``,
        ``tau_y = d (-f0 + f1 + f2 - f3)``, ``tau_z = (km / kf) (-f0 + f1 - f2 + f3)``.
        """
        d4 = 4.0 * self.motor_positions[0][0]
        t = 0.25 * thrust
        x = tau_x / d4
        y = tau_y / d4
        z = tau_z / (4.0 * self.yaw_ratio)
        fmax = self.max_thrust
        f0 = t - x - y - z
        f1 = t - x + y + z
        f2 = t + x + y - z
        f3 = t + x - y + z
        return (
            0.0 if f0 < 0.0 else (fmax if f0 > fmax else f0),
            0.0 if f1 < 0.0 else (fmax if f1 > fmax else f1),
            0.0 if f2 < 0.0 else (fmax if f2 > fmax else f2),
            0.0 if f3 < 0.0 else (fmax if f3 > fmax else f3),
        )


#: The Crazyflie 2.x in X configuration.
CF2X = Quadrotor()


def build_drone(
    client: int,
    model: Quadrotor,
    position: Sequence[float],
    color: Sequence[float] | None = None,
) -> int:
    """Create one drone body in ``client`` and return its body id.

    The body is a single rigid cylinder (the collision shape) with the model's mass and
    diagonal inertia, centre of mass at its origin, no damping.

    Args:
        client: PyBullet physics client id.
        model: the quadrotor's constants.
        position: start position of the centre of mass, m.
        color: RGBA of the visual shape; ``None`` for no visual shape.
    """
    collision = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=model.radius, height=model.height, physicsClientId=client
    )
    visual = -1
    if color is not None:
        visual = p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=(model.radius, model.radius, model.height / 2),
            rgbaColor=list(color),
            physicsClientId=client,
        )
    body = p.createMultiBody(
        baseMass=model.mass,
        baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual,
        basePosition=list(position),
        physicsClientId=client,
    )
    p.changeDynamics(
        body,
        -1,
        localInertiaDiagonal=(model.ixx, model.iyy, model.izz),
        linearDamping=0.0,
        angularDamping=0.0,
        physicsClientId=client,
    )
    return body


def step_physics(
    client: int,
    bodies: Sequence[int],
    commands: Sequence[MotorCommand],
    motor_positions: Sequence[tuple[float, float, float]],
    substeps: int,
) -> None:
    """Hold each drone's motor command for ``substeps`` physics steps.

    At every substep each body gets its four thrusts at the motor positions and its yaw
    torque, all in the body frame, then the world steps once.

    Args:
        client: PyBullet physics client id.
        bodies: drone body ids.
        commands: one :data:`MotorCommand` per body.
        motor_positions: the four motor positions in the body frame.
        substeps: physics steps per control step.
    """
    force = p.applyExternalForce
    torque = p.applyExternalTorque
    frame = p.LINK_FRAME
    step = p.stepSimulation
    m0, m1, m2, m3 = motor_positions
    pairs = list(zip(bodies, commands))
    for _ in range(substeps):
        for body, (f0, f1, f2, f3, tz) in pairs:
            force(body, -1, f0, m0, frame, physicsClientId=client)
            force(body, -1, f1, m1, frame, physicsClientId=client)
            force(body, -1, f2, m2, frame, physicsClientId=client)
            force(body, -1, f3, m3, frame, physicsClientId=client)
            torque(body, -1, tz, frame, physicsClientId=client)
        step(physicsClientId=client)
