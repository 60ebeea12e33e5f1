"""Mirrors of every task in dm_control's benchmarking suite, one module per domain.

``dmc-<domain>-<task>`` with dm_control's names (underscores kept):
acrobot (swingup, swingup_sparse), ball_in_cup (catch), cartpole (balance,
balance_sparse, swingup, swingup_sparse), cheetah (run), finger (spin,
turn_easy, turn_hard), fish (upright, swim), hopper (stand, hop), humanoid
(stand, walk, run), manipulator (bring_ball), pendulum (swingup), point_mass
(easy), reacher (easy, hard), swimmer (swimmer6, swimmer15) and walker (stand,
walk, run). What they share (MJCF, time step and limit, observations,
cost = 1 - reward, dm_control's initial states) is in `mjrl.tasks.dmc.base`; each
domain's module gives its reward equations.
"""

import importlib

from mjrl.tasks.dmc.base import DmcMirror, dm_control_generator
from mjrl.tasks.dmc.cartpole import DmcCartpoleSwingup
from mjrl.tasks.dmc.pendulum import DmcPendulumSwingup

# The domains, each a module with its MIRRORS, in the order of dm_control.suite.BENCHMARKING.
DOMAINS = ("acrobot", "ball_in_cup", "cartpole", "cheetah", "finger", "fish", "hopper", "humanoid",
           "manipulator", "pendulum", "point_mass", "reacher", "swimmer", "walker")
DMC_MIRRORS = [cls for domain in DOMAINS
               for cls in importlib.import_module(f"{__name__}.{domain}").MIRRORS]

__all__ = ["DMC_MIRRORS", "DOMAINS", "DmcCartpoleSwingup", "DmcMirror", "DmcPendulumSwingup",
           "dm_control_generator"]
