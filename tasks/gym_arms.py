"""Mirrors of gymnasium's v5 Reacher and Pusher.

``gym-reacher`` and ``pusher`` reproduce Reacher-v5 and Pusher-v5 with
gymnasium's default arguments: the same MJCF (gymnasium's ``reacher.xml``,
copied verbatim as ``gym_reacher.xml`` because the built-in ``reacher`` task
has a ``reacher.xml`` of its own, and ``pusher_v5.xml``), frame skip (2 and 5:
control dt = 0.02 s and 0.05 s), reset distribution, observation, reward and
its terms, and TimeLimit (50 and 100 steps). Neither terminates. A test steps
each mirror and gymnasium's env from the same states and compares them.

Body positions are read as gymnasium reads them (``get_body_com`` is
``data.body(name).xpos``) after ``do_simulation``: the task's ``data_fields =
("xpos",)`` at ``data_stage = "last_substep"`` (`mjrl.physics_data`), from the
last substep's forward passes (Reacher's RK4: its last stage), not from the new
``qpos``; after a reset, ``mj_forward``'s at the reset state.

Reacher-v5 (``gym-reacher``: a two-link arm, joints q = qpos[:2]; the target
on two slide joints, g = qpos[2:4]; tip and target the bodies ``fingertip``
and ``target``)::

    reward  = -|xpos_tip - xpos_target| - |a_h|^2             (3D distance)
    obs     = (cos q, sin q, g, qvel[:2], (xpos_tip - xpos_target)[:2])   10 entries
    reset   qpos = qpos0 + U(-0.1, 0.1); g ~ U(-0.2, 0.2)^2 drawn again until
            |g| < 0.2; qvel = U(-0.005, 0.005), the target's 0

Pusher-v5 (``pusher``: a 7-joint arm, a cylinder ``object`` on two slide
joints and a fixed ``goal``; tips = the body ``tips_arm``)::

    reward  = -|xpos_object - xpos_goal| - 0.1 |a_h|^2 - 0.5 |xpos_object - xpos_tips|
    obs     = (qpos[:7], qvel[:7], xpos_tips, xpos_object, xpos_goal)     23 entries
    reset   qpos = qpos0 but qpos[7:9] = (U(-0.3, 0), U(-0.2, 0.2)) drawn again
            until that point is more than 0.17 from the goal (0, 0), qpos[9:] = 0;
            qvel = U(-0.005, 0.005), the object's and goal's 0

a_h is the action as given (MuJoCo clamps the applied control to the
ctrlrange). Each reward term gymnasium reports in ``info`` is
``reward_terms``; the cost is the reward negated, summed in gymnasium's order.
Discount 0.99; benchmark score = gymnasium's return = -(episode cost).
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjrl.model import coordinate_names
from mjrl.task import State
from mjrl.tasks.gym_locomotion import GymMirror


def _body(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def _distance(v: np.ndarray) -> np.ndarray:
    """Euclidean length of each row, ``[N]``."""
    return np.linalg.norm(v, axis=1)


class GymReacher(GymMirror):
    name = "gym-reacher"
    xml = "gym_reacher.xml"
    horizon = 50
    frame_skip = 2
    benchmark = "gymnasium Reacher-v5"
    description = "gymnasium Reacher-v5 mirror: bring a two-link arm's tip to a target"
    goal_joints = ("target_x", "target_y")
    data_fields = ("xpos",)
    data_stage = "last_substep"
    dist_weight = 1.0
    ctrl_weight = 1.0

    def __init__(self):
        self.tip, self.target = _body(self.model, "fingertip"), _body(self.model, "target")

    def initial_state(self, rng: np.random.Generator, n: int):
        m = self.model
        qpos = rng.uniform(low=-0.1, high=0.1, size=(n, m.nq)) + m.qpos0
        goal = rng.uniform(low=-0.2, high=0.2, size=(n, 2))
        redraw = ~(np.linalg.norm(goal, axis=1) < 0.2)
        while redraw.any():  # each episode draws until it accepts, as gymnasium's loop
            goal[redraw] = rng.uniform(low=-0.2, high=0.2, size=(int(redraw.sum()), 2))
            redraw = ~(np.linalg.norm(goal, axis=1) < 0.2)
        qpos[:, -2:] = goal
        qvel = np.zeros(m.nv) + rng.uniform(low=-0.005, high=0.005, size=(n, m.nv))
        qvel[:, -2:] = 0
        return qpos, qvel

    def tip_to_target(self, state: State) -> np.ndarray:
        xpos = state.data("xpos")
        return xpos[:, self.tip] - xpos[:, self.target]

    def observe(self, state: State) -> np.ndarray:
        theta = state.qpos[:, :2]
        return np.concatenate([np.cos(theta), np.sin(theta), state.qpos[:, 2:],
                               state.qvel[:, :2], self.tip_to_target(state)[:, :2]], axis=1)

    def observation_names(self) -> list[str]:
        qpos, qvel = coordinate_names(self.model)
        return ([f"cos qpos[{n}]" for n in qpos[:2]] + [f"sin qpos[{n}]" for n in qpos[:2]]
                + [f"qpos[{n}]" for n in qpos[2:]] + [f"qvel[{n}]" for n in qvel[:2]]
                + ["fingertip x - target x", "fingertip y - target y"])

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        return {"reward_dist": -_distance(self.tip_to_target(next_state)) * self.dist_weight,
                "reward_ctrl": -np.square(action).sum(axis=1) * self.ctrl_weight}

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        t = self.reward_terms(state, action, next_state)
        return -(t["reward_dist"] + t["reward_ctrl"])


class Pusher(GymMirror):
    name = "pusher"
    xml = "pusher_v5.xml"
    horizon = 100
    frame_skip = 5
    benchmark = "gymnasium Pusher-v5"
    description = "gymnasium Pusher-v5 mirror: push a cylinder to a goal with a 7-joint arm"
    goal_joints = ("goal_slidey", "goal_slidex")
    data_fields = ("xpos",)
    data_stage = "last_substep"
    near_weight = 0.5
    dist_weight = 1.0
    ctrl_weight = 0.1
    goal_position = (0.0, 0.0)

    def __init__(self):
        m = self.model
        self.tips, self.object, self.goal = (_body(m, b) for b in ("tips_arm", "object", "goal"))

    def initial_state(self, rng: np.random.Generator, n: int):
        m = self.model
        goal = np.asarray(self.goal_position)
        qpos = np.tile(m.qpos0, (n, 1))
        cylinder = np.zeros((n, 2))
        redraw = np.ones(n, dtype=bool)
        while redraw.any():  # each episode draws until it accepts, as gymnasium's loop
            k = int(redraw.sum())
            cylinder[redraw] = np.stack([rng.uniform(low=-0.3, high=0, size=k),
                                         rng.uniform(low=-0.2, high=0.2, size=k)], axis=1)
            redraw = ~(np.linalg.norm(cylinder - goal, axis=1) > 0.17)
        qpos[:, -4:-2] = cylinder
        qpos[:, -2:] = goal
        qvel = np.zeros(m.nv) + rng.uniform(low=-0.005, high=0.005, size=(n, m.nv))
        qvel[:, -4:] = 0
        return qpos, qvel

    def observe(self, state: State) -> np.ndarray:
        xpos = state.data("xpos")
        return np.concatenate([state.qpos[:, :7], state.qvel[:, :7], xpos[:, self.tips],
                               xpos[:, self.object], xpos[:, self.goal]], axis=1)

    def observation_names(self) -> list[str]:
        qpos, qvel = coordinate_names(self.model)
        return ([f"qpos[{n}]" for n in qpos[:7]] + [f"qvel[{n}]" for n in qvel[:7]]
                + [f"xpos[{b}].{c}" for b in ("tips_arm", "object", "goal") for c in "xyz"])

    def reward_terms(self, state: State, action: np.ndarray, next_state: State) -> dict:
        """gymnasium's ``info`` reward terms, ``[N]`` each."""
        xpos = next_state.data("xpos")
        near = xpos[:, self.object] - xpos[:, self.tips]
        dist = xpos[:, self.object] - xpos[:, self.goal]
        return {"reward_dist": -_distance(dist) * self.dist_weight,
                "reward_ctrl": -np.square(action).sum(axis=1) * self.ctrl_weight,
                "reward_near": -_distance(near) * self.near_weight}

    def transition_cost(self, state: State, action: np.ndarray, next_state: State) -> np.ndarray:
        t = self.reward_terms(state, action, next_state)
        return -(t["reward_dist"] + t["reward_ctrl"] + t["reward_near"])


GYM_ARM_MIRRORS = [GymReacher, Pusher]
