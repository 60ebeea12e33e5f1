"""Two-link reacher: move a planar arm's fingertip to a random target.

State x = (q1, q2, g, q1_dot, q2_dot, g_dot): shoulder and elbow angles and
the target g = (g_x, g_y) on force-free slide joints (``goal_joints``, g_dot = 0).
The fingertip follows from exact planar kinematics of qpos,

    tip(q) = l1 (cos q1, sin q1) + l2 (cos(q1 + q2), sin(q1 + q2)),

with the link lengths l1 = 0.1 m, l2 = 0.11 m read from the MJCF.

Cost per control step (dt = 0.02 s, H = 100 steps = 2 s, discount 0.99):

    c(x, a) = 100 ||tip(q) - g||^2  +  0.01 ||a||^2

exact at the state. (The ``fingertip_pos`` sensor agrees with tip(q) but is
one physics substep stale after a step, so the cost does not use it.)
Initial state: q1 ~ U(-pi, pi), q2 ~ U(-2, 2), velocities ~ N(0, 0.1^2);
target at radius ~ U(0.05, 0.2) and angle ~ U(-pi, pi).
Observation: (cos q, sin q, g, tip(q) - g, q_dot), 10 numbers.
"""

import mujoco
import numpy as np

from mjrl.task import State, Task


class Reacher(Task):
    name = "reacher"
    xml = "reacher.xml"
    horizon = 100
    frame_skip = 2
    discount = 0.99
    description = "planar two-link arm: bring the fingertip to a random target"
    goal_joints = ("target_x", "target_y")

    def __init__(self):
        m = self.model
        self.l1 = float(m.body_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link2"), 0])
        self.l2 = float(m.site_pos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "fingertip"), 0])

    def fingertip(self, qpos: np.ndarray) -> np.ndarray:
        """tip(q), ``[N, 2]``."""
        q1, q12 = qpos[:, 0], qpos[:, 0] + qpos[:, 1]
        return np.stack([self.l1 * np.cos(q1) + self.l2 * np.cos(q12),
                         self.l1 * np.sin(q1) + self.l2 * np.sin(q12)], axis=1)

    def initial_state(self, rng: np.random.Generator, n: int):
        radius, angle = rng.uniform(0.05, 0.2, n), rng.uniform(-np.pi, np.pi, n)
        qpos = np.stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n),
                         radius * np.cos(angle), radius * np.sin(angle)], axis=1)
        qvel = np.concatenate([rng.normal(0.0, 0.1, size=(n, 2)), np.zeros((n, 2))], axis=1)
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        q, g = state.qpos[:, :2], state.qpos[:, 2:]
        return np.concatenate([np.cos(q), np.sin(q), g, self.fingertip(q) - g,
                               state.qvel[:, :2]], axis=1)

    def observation_names(self) -> list[str]:
        return ["cos qpos[shoulder]", "cos qpos[elbow]", "sin qpos[shoulder]",
                "sin qpos[elbow]", "qpos[target_x]", "qpos[target_y]", "fingertip x - target_x",
                "fingertip y - target_y", "qvel[shoulder]", "qvel[elbow]"]

    def cost(self, state: State, action: np.ndarray) -> np.ndarray:
        d = self.fingertip(state.qpos) - state.qpos[:, 2:]
        return 100.0 * np.sum(d**2, axis=1) + 0.01 * np.sum(action**2, axis=1)
