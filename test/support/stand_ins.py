"""Stand-ins of the ROS-free tests: a linear field for a learned model, demonstrations of one,
and a controller stepped in lock-step with a simulated arm."""
import numpy as np

from stable_ds_ros.learning import Demonstration


class LinearDS:
    """Stand-in for a learned model: x' = -k (x - x*), L = |x - x*|^2 (k = 2: converges inside
    the 3 s of a stale-state schedule)."""

    def __init__(self, target, gain=2.0):
        self.target = np.asarray(target, dtype=float)
        self.gain = gain

    def velocity(self, X):
        return -self.gain * (np.atleast_2d(X) - self.target)

    def lyapunov(self, X):
        return np.sum((np.atleast_2d(X) - self.target) ** 2, axis=1)


def linear_demos():
    """Four 2-D demonstrations of x' = -x from 10 m away (angles 0.3 to 2.5 rad), 200 samples."""
    demos = []
    for angle in np.linspace(0.3, 2.5, 4):
        t = np.linspace(0.0, 5.0, 200)
        P = 10.0 * np.array([np.cos(angle), np.sin(angle)])[None, :] * np.exp(-t)[:, None]
        demos.append(Demonstration(t, P, -P))
    return demos


def step_together(ctrl, sim, seconds, t0=0.0):
    """Step controller and simulated arm together at the controller rate; return the outputs."""
    dt = 1.0 / ctrl.config.rate
    outs = []
    for k in range(int(round(seconds / dt))):
        now = t0 + k * dt
        ctrl.update_state(sim.names, sim.positions, now)
        out = ctrl.step(now)
        if out.command:
            sim.command(ctrl.kinematics.joints, out.q_target)
        sim.step(dt)
        outs.append(out)
    return outs
