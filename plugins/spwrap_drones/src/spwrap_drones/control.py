"""Cascaded PID velocity controller of the drones: desired velocity -> motor thrusts.

Written after the DSL PID controller of gym-pybullet-drones, in plain Python floats (a few
microseconds per drone, no NumPy overhead in the env's hot path):

1. **Velocity loop (PI)**: the velocity error and its integral (clipped, and integrated only
   near the set point, against wind-up) give a desired acceleration; gravity is added to make
   the desired thrust vector. Its horizontal part is clipped so that the drone never asks for
   more than ``max_tilt`` of tilt.
2. **Thrust and attitude**: the collective thrust is the desired thrust vector projected on
   the current body z axis (times the mass); the desired roll and pitch are the angles that
   point the body z axis along the desired thrust vector, computed in the yaw frame; the
   desired yaw is 0.
3. **Attitude loop (PD)**: roll, pitch and yaw errors and the body rates give body torques
   (scaled by the inertia, so the gains are angular accelerations).
4. **Mixer**: collective thrust and torques -> the four motor thrusts (clipped to the
   motors' range), see :meth:`spwrap_drones.crazyflie.Quadrotor.mix`.

The controller is a model-based one: gravity and the mass are fed forward, so with a zero
command the drone hovers without waiting for the integral.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from spwrap_drones.crazyflie import CF2X, Quadrotor

PI = math.pi
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class PIDGains:
    """Gains of the cascaded controller (accelerations per unit error).

    Attributes:
        kp_xy: horizontal velocity gain, 1/s.
        ki_xy: horizontal velocity integral gain, 1/s^2.
        kp_z: vertical velocity gain, 1/s.
        ki_z: vertical velocity integral gain, 1/s^2.
        integral_band: an axis integrates its error only while it is smaller than this
            (m/s), so that a velocity step does not wind the integral up.
        integral_limit: bound of each velocity-error integral, m.
        max_tilt: largest commanded tilt of the thrust vector, rad.
        min_thrust: smallest collective thrust, a fraction of the weight.
        max_thrust: largest collective thrust, a fraction of the four motors' maximum.
        kp_att: roll and pitch gain, 1/s^2.
        kd_att: roll and pitch rate gain, 1/s.
        kp_yaw: yaw gain, 1/s^2.
        kd_yaw: yaw rate gain, 1/s.
    """

    kp_xy: float = 5.0
    ki_xy: float = 0.5
    kp_z: float = 6.0
    ki_z: float = 1.0
    integral_band: float = 0.2
    integral_limit: float = 0.5
    max_tilt: float = math.radians(30.0)
    min_thrust: float = 0.1
    max_thrust: float = 0.9
    kp_att: float = 250.0
    kd_att: float = 26.0
    kp_yaw: float = 40.0
    kd_yaw: float = 10.0


class VelocityPID:
    """Velocity controller for ``n`` drones; holds one velocity-error integral per drone.

    Args:
        n: number of drones.
        dt: control period, s.
        model: the quadrotor's constants.
        gains: controller gains.
        integral: keep the integral terms; ``False`` makes the controller stateless (a pure
            function of the state and the command, as a scripted bot needs).

    Example:
        >>> pid = VelocityPID(1, dt=1 / 48)
        >>> level = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        >>> f = pid.thrusts(0, (0.0, 0.0, 0.0), level, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, 0, 0)
        >>> abs(sum(f) - CF2X.weight) < 1e-9
        True
    """

    def __init__(
        self,
        n: int,
        dt: float,
        model: Quadrotor = CF2X,
        gains: PIDGains | None = None,
        integral: bool = True,
    ) -> None:
        self.n = n
        self.dt = dt
        self.model = model
        self.gains = gains or PIDGains()
        self.use_integral = integral
        self._integral = [[0.0, 0.0, 0.0] for _ in range(n)]
        g = self.gains
        self._k = (
            g.kp_xy,
            g.ki_xy,
            g.kp_z,
            g.ki_z,
            g.integral_band,
            g.integral_limit,
            g.kp_att,
            g.kd_att,
            g.kp_yaw,
            g.kd_yaw,
        )
        self._tan_tilt = math.tan(g.max_tilt)
        self._thrust_lo = g.min_thrust * model.weight
        self._thrust_hi = g.max_thrust * 4.0 * model.max_thrust

    def reset(self) -> None:
        """Zero every drone's integral."""
        for acc in self._integral:
            acc[0] = acc[1] = acc[2] = 0.0

    def thrusts(
        self,
        i: int,
        rpy: Sequence[float],
        rot: Sequence[float],
        vel: Sequence[float],
        rates: Sequence[float],
        vx: float,
        vy: float,
        vz: float,
    ) -> tuple[float, float, float, float]:
        """Motor thrusts (N) that steer drone ``i`` toward the velocity ``(vx, vy, vz)``.

        Args:
            i: drone index (selects its integral).
            rpy: roll, pitch, yaw, rad (PyBullet's ``getEulerFromQuaternion``).
            rot: body-to-world rotation matrix, row-major 9-tuple
                (PyBullet's ``getMatrixFromQuaternion``).
            vel: world-frame linear velocity, m/s.
            rates: world-frame angular velocity, rad/s.
            vx: desired world-frame velocity along x, m/s.
            vy: desired velocity along y, m/s.
            vz: desired velocity along z, m/s.
        """
        kp_xy, ki_xy, kp_z, ki_z, band, lim, kp_att, kd_att, kp_yaw, kd_yaw = self._k
        m = self.model
        ex = vx - vel[0]
        ey = vy - vel[1]
        ez = vz - vel[2]
        ax = kp_xy * ex
        ay = kp_xy * ey
        az = kp_z * ez
        if self.use_integral:
            acc = self._integral[i]
            dt = self.dt
            ix = acc[0] + ex * dt if -band < ex < band else acc[0]
            iy = acc[1] + ey * dt if -band < ey < band else acc[1]
            iz = acc[2] + ez * dt if -band < ez < band else acc[2]
            acc[0] = ix = -lim if ix < -lim else (lim if ix > lim else ix)
            acc[1] = iy = -lim if iy < -lim else (lim if iy > lim else iy)
            acc[2] = iz = -lim if iz < -lim else (lim if iz > lim else iz)
            ax += ki_xy * ix
            ay += ki_xy * iy
            az += ki_z * iz
        # Desired thrust vector per unit mass, tilt-limited.
        gravity = m.gravity
        fz = gravity + az
        if fz < 0.1 * gravity:
            fz = 0.1 * gravity
        horizontal = math.sqrt(ax * ax + ay * ay)
        reach = fz * self._tan_tilt
        if horizontal > reach:
            scale = reach / horizontal
            ax *= scale
            ay *= scale
        roll, pitch, yaw = rpy
        cy = math.cos(yaw)
        sy = math.sin(yaw)
        fx_yaw = cy * ax + sy * ay
        fy_yaw = cy * ay - sy * ax
        pitch_d = math.atan2(fx_yaw, fz)
        roll_d = math.atan2(-fy_yaw, math.sqrt(fx_yaw * fx_yaw + fz * fz))
        # Collective thrust along the current body z axis (third column of rot).
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = rot
        thrust = m.mass * (ax * r2 + ay * r5 + fz * r8)
        if thrust < self._thrust_lo:
            thrust = self._thrust_lo
        elif thrust > self._thrust_hi:
            thrust = self._thrust_hi
        # Body rates = rot^T @ world rates.
        wx, wy, wz = rates
        yaw_e = -yaw
        if yaw_e > PI:
            yaw_e -= TWO_PI
        elif yaw_e < -PI:
            yaw_e += TWO_PI
        tau_x = m.ixx * (kp_att * (roll_d - roll) - kd_att * (r0 * wx + r3 * wy + r6 * wz))
        tau_y = m.iyy * (kp_att * (pitch_d - pitch) - kd_att * (r1 * wx + r4 * wy + r7 * wz))
        tau_z = m.izz * (kp_yaw * yaw_e - kd_yaw * (r2 * wx + r5 * wy + r8 * wz))
        return m.mix(thrust, tau_x, tau_y, tau_z)
