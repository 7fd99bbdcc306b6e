"""ODRL's 80 MuJoCo tasks by name: each builds the changed MjModel fields of ODRL's model file.

The values below were read off ODRL's files (github.com/OffDynamicsRL/off-dynamics-rl, envs/mujoco/assets/
<robot>_<family>_<level>.xml), compiled with MuJoCo (Hopper's and Walker2d's files converted from global to local
coordinates, as Gymnasium v5's model files are) and compared with ODRL's base model of the robot: every field of
:data:`FIELDS` that differs, by element name, to 10 significant digits. ODRL's files are not a dependency.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from typer.testing import CliRunner

import shiftrl.envs  # noqa: F401  (registers shiftrl/MuJoCo-v0)
from shiftrl.cli import app
from shiftrl.envs.mujoco import MUJOCO_ENV_ID, MuJoCoShift, parse_shifts
from shiftrl.envs.odrl import ODRL_TASKS, odrl_task
from shiftrl.experiments.mujoco import PRESETS, MuJoCoConfig, d4rl_normalised

FIELDS = ("geom_friction", "geom_size", "geom_pos", "jnt_range", "jnt_pos", "body_pos", "body_mass")
"""The MjModel fields compared per element (and ``opt.gravity``)."""

ODRL_FIELDS: dict[str, dict[str, dict[str, tuple[float, ...]]]] = {
    "ant-friction-0.1": {
        "geom_friction": {
            "floor": (0.1, 0.05, 0.05),
            "torso_geom": (0.1, 0.05, 0.05),
            "aux_1_geom": (0.1, 0.05, 0.05),
            "left_leg_geom": (0.1, 0.05, 0.05),
            "left_ankle_geom": (0.1, 0.05, 0.05),
            "aux_2_geom": (0.1, 0.05, 0.05),
            "right_leg_geom": (0.1, 0.05, 0.05),
            "right_ankle_geom": (0.1, 0.05, 0.05),
            "aux_3_geom": (0.1, 0.05, 0.05),
            "back_leg_geom": (0.1, 0.05, 0.05),
            "third_ankle_geom": (0.1, 0.05, 0.05),
            "aux_4_geom": (0.1, 0.05, 0.05),
            "rightback_leg_geom": (0.1, 0.05, 0.05),
            "fourth_ankle_geom": (0.1, 0.05, 0.05),
        }
    },
    "ant-friction-0.5": {
        "geom_friction": {
            "floor": (0.5, 0.25, 0.25),
            "torso_geom": (0.5, 0.25, 0.25),
            "aux_1_geom": (0.5, 0.25, 0.25),
            "left_leg_geom": (0.5, 0.25, 0.25),
            "left_ankle_geom": (0.5, 0.25, 0.25),
            "aux_2_geom": (0.5, 0.25, 0.25),
            "right_leg_geom": (0.5, 0.25, 0.25),
            "right_ankle_geom": (0.5, 0.25, 0.25),
            "aux_3_geom": (0.5, 0.25, 0.25),
            "back_leg_geom": (0.5, 0.25, 0.25),
            "third_ankle_geom": (0.5, 0.25, 0.25),
            "aux_4_geom": (0.5, 0.25, 0.25),
            "rightback_leg_geom": (0.5, 0.25, 0.25),
            "fourth_ankle_geom": (0.5, 0.25, 0.25),
        }
    },
    "ant-friction-2.0": {
        "geom_friction": {
            "floor": (2.0, 1.0, 1.0),
            "torso_geom": (2.0, 1.0, 1.0),
            "aux_1_geom": (2.0, 1.0, 1.0),
            "left_leg_geom": (2.0, 1.0, 1.0),
            "left_ankle_geom": (2.0, 1.0, 1.0),
            "aux_2_geom": (2.0, 1.0, 1.0),
            "right_leg_geom": (2.0, 1.0, 1.0),
            "right_ankle_geom": (2.0, 1.0, 1.0),
            "aux_3_geom": (2.0, 1.0, 1.0),
            "back_leg_geom": (2.0, 1.0, 1.0),
            "third_ankle_geom": (2.0, 1.0, 1.0),
            "aux_4_geom": (2.0, 1.0, 1.0),
            "rightback_leg_geom": (2.0, 1.0, 1.0),
            "fourth_ankle_geom": (2.0, 1.0, 1.0),
        }
    },
    "ant-friction-5.0": {
        "geom_friction": {
            "floor": (5.0, 2.5, 2.5),
            "torso_geom": (5.0, 2.5, 2.5),
            "aux_1_geom": (5.0, 2.5, 2.5),
            "left_leg_geom": (5.0, 2.5, 2.5),
            "left_ankle_geom": (5.0, 2.5, 2.5),
            "aux_2_geom": (5.0, 2.5, 2.5),
            "right_leg_geom": (5.0, 2.5, 2.5),
            "right_ankle_geom": (5.0, 2.5, 2.5),
            "aux_3_geom": (5.0, 2.5, 2.5),
            "back_leg_geom": (5.0, 2.5, 2.5),
            "third_ankle_geom": (5.0, 2.5, 2.5),
            "aux_4_geom": (5.0, 2.5, 2.5),
            "rightback_leg_geom": (5.0, 2.5, 2.5),
            "fourth_ankle_geom": (5.0, 2.5, 2.5),
        }
    },
    "ant-gravity-0.1": {"gravity": {"": (0.0, 0.0, -0.981)}},
    "ant-gravity-0.5": {"gravity": {"": (0.0, 0.0, -4.905)}},
    "ant-gravity-2.0": {"gravity": {"": (0.0, 0.0, -19.62)}},
    "ant-gravity-5.0": {"gravity": {"": (0.0, 0.0, -49.05)}},
    "ant-kinematic-anklejnt-easy": {
        "jnt_range": {
            "ankle_1": (0.5235987756, 1.082104136),
            "ankle_2": (-1.082104136, -0.5235987756),
            "ankle_3": (-1.082104136, -0.5235987756),
            "ankle_4": (0.5235987756, 1.082104136),
        }
    },
    "ant-kinematic-anklejnt-medium": {
        "jnt_range": {
            "ankle_1": (0.5235987756, 0.872664626),
            "ankle_2": (-0.872664626, -0.5235987756),
            "ankle_3": (-0.872664626, -0.5235987756),
            "ankle_4": (0.5235987756, 0.872664626),
        }
    },
    "ant-kinematic-anklejnt-hard": {
        "jnt_range": {
            "ankle_1": (0.5235987756, 0.6632251158),
            "ankle_2": (-0.6632251158, -0.5235987756),
            "ankle_3": (-0.6632251158, -0.5235987756),
            "ankle_4": (0.5235987756, 0.6632251158),
        }
    },
    "ant-kinematic-hipjnt-easy": {
        "jnt_range": {
            "hip_1": (-0.4188790205, 0.4188790205),
            "hip_2": (-0.4188790205, 0.4188790205),
            "hip_3": (-0.4188790205, 0.4188790205),
            "hip_4": (-0.4188790205, 0.4188790205),
        }
    },
    "ant-kinematic-hipjnt-medium": {
        "jnt_range": {
            "hip_1": (-0.2617993878, 0.2617993878),
            "hip_2": (-0.2617993878, 0.2617993878),
            "hip_3": (-0.2617993878, 0.2617993878),
            "hip_4": (-0.2617993878, 0.2617993878),
        }
    },
    "ant-kinematic-hipjnt-hard": {
        "jnt_range": {
            "hip_1": (-0.1047197551, 0.1047197551),
            "hip_2": (-0.1047197551, 0.1047197551),
            "hip_3": (-0.1047197551, 0.1047197551),
            "hip_4": (-0.1047197551, 0.1047197551),
        }
    },
    "ant-morph-alllegs-easy": {
        "geom_size": {
            "left_ankle_geom": (0.08, 0.22627417, 0.0),
            "right_ankle_geom": (0.08, 0.22627417, 0.0),
            "third_ankle_geom": (0.08, 0.22627417, 0.0),
            "fourth_ankle_geom": (0.08, 0.22627417, 0.0),
        },
        "geom_pos": {
            "left_ankle_geom": (0.16, 0.16, 0.0),
            "right_ankle_geom": (-0.16, 0.16, 0.0),
            "third_ankle_geom": (-0.16, -0.16, 0.0),
            "fourth_ankle_geom": (0.16, -0.16, 0.0),
        },
        "body_mass": {"#4": (0.05621842421,), "#7": (0.05621842421,), "#10": (0.05621842421,), "#13": (0.05621842421,)},
    },
    "ant-morph-alllegs-medium": {
        "geom_size": {
            "left_ankle_geom": (0.08, 0.1414213562, 0.0),
            "right_ankle_geom": (0.08, 0.1414213562, 0.0),
            "third_ankle_geom": (0.08, 0.1414213562, 0.0),
            "fourth_ankle_geom": (0.08, 0.1414213562, 0.0),
        },
        "geom_pos": {
            "left_ankle_geom": (0.1, 0.1, 0.0),
            "right_ankle_geom": (-0.1, 0.1, 0.0),
            "third_ankle_geom": (-0.1, -0.1, 0.0),
            "fourth_ankle_geom": (0.1, -0.1, 0.0),
        },
        "body_mass": {"#4": (0.03915775373,), "#7": (0.03915775373,), "#10": (0.03915775373,), "#13": (0.03915775373,)},
    },
    "ant-morph-alllegs-hard": {
        "geom_size": {
            "left_ankle_geom": (0.08, 0.05656854249, 0.0),
            "right_ankle_geom": (0.08, 0.05656854249, 0.0),
            "third_ankle_geom": (0.08, 0.05656854249, 0.0),
            "fourth_ankle_geom": (0.08, 0.05656854249, 0.0),
        },
        "geom_pos": {
            "left_ankle_geom": (0.04, 0.04, 0.0),
            "right_ankle_geom": (-0.04, 0.04, 0.0),
            "third_ankle_geom": (-0.04, -0.04, 0.0),
            "fourth_ankle_geom": (0.04, -0.04, 0.0),
        },
        "body_mass": {"#4": (0.02209708325,), "#7": (0.02209708325,), "#10": (0.02209708325,), "#13": (0.02209708325,)},
    },
    "ant-morph-halflegs-easy": {
        "geom_size": {"left_ankle_geom": (0.08, 0.22627417, 0.0), "right_ankle_geom": (0.08, 0.22627417, 0.0)},
        "geom_pos": {"left_ankle_geom": (0.16, 0.16, 0.0), "right_ankle_geom": (-0.16, 0.16, 0.0)},
        "body_mass": {"#4": (0.05621842421,), "#7": (0.05621842421,)},
    },
    "ant-morph-halflegs-medium": {
        "geom_size": {"left_ankle_geom": (0.08, 0.1414213562, 0.0), "right_ankle_geom": (0.08, 0.1414213562, 0.0)},
        "geom_pos": {"left_ankle_geom": (0.1, 0.1, 0.0), "right_ankle_geom": (-0.1, 0.1, 0.0)},
        "body_mass": {"#4": (0.03915775373,), "#7": (0.03915775373,)},
    },
    "ant-morph-halflegs-hard": {
        "geom_size": {"left_ankle_geom": (0.08, 0.05656854249, 0.0), "right_ankle_geom": (0.08, 0.05656854249, 0.0)},
        "geom_pos": {"left_ankle_geom": (0.04, 0.04, 0.0), "right_ankle_geom": (-0.04, 0.04, 0.0)},
        "body_mass": {"#4": (0.02209708325,), "#7": (0.02209708325,)},
    },
    "halfcheetah-friction-0.1": {
        "geom_friction": {
            "floor": (0.04, 0.01, 0.01),
            "torso": (0.04, 0.01, 0.01),
            "head": (0.04, 0.01, 0.01),
            "bthigh": (0.04, 0.01, 0.01),
            "bshin": (0.04, 0.01, 0.01),
            "bfoot": (0.04, 0.01, 0.01),
            "fthigh": (0.04, 0.01, 0.01),
            "fshin": (0.04, 0.01, 0.01),
            "ffoot": (0.04, 0.01, 0.01),
        }
    },
    "halfcheetah-friction-0.5": {
        "geom_friction": {
            "floor": (0.2, 0.05, 0.05),
            "torso": (0.2, 0.05, 0.05),
            "head": (0.2, 0.05, 0.05),
            "bthigh": (0.2, 0.05, 0.05),
            "bshin": (0.2, 0.05, 0.05),
            "bfoot": (0.2, 0.05, 0.05),
            "fthigh": (0.2, 0.05, 0.05),
            "fshin": (0.2, 0.05, 0.05),
            "ffoot": (0.2, 0.05, 0.05),
        }
    },
    "halfcheetah-friction-2.0": {
        "geom_friction": {
            "floor": (0.8, 0.2, 0.2),
            "torso": (0.8, 0.2, 0.2),
            "head": (0.8, 0.2, 0.2),
            "bthigh": (0.8, 0.2, 0.2),
            "bshin": (0.8, 0.2, 0.2),
            "bfoot": (0.8, 0.2, 0.2),
            "fthigh": (0.8, 0.2, 0.2),
            "fshin": (0.8, 0.2, 0.2),
            "ffoot": (0.8, 0.2, 0.2),
        }
    },
    "halfcheetah-friction-5.0": {
        "geom_friction": {
            "floor": (2.0, 0.5, 0.5),
            "torso": (2.0, 0.5, 0.5),
            "head": (2.0, 0.5, 0.5),
            "bthigh": (2.0, 0.5, 0.5),
            "bshin": (2.0, 0.5, 0.5),
            "bfoot": (2.0, 0.5, 0.5),
            "fthigh": (2.0, 0.5, 0.5),
            "fshin": (2.0, 0.5, 0.5),
            "ffoot": (2.0, 0.5, 0.5),
        }
    },
    "halfcheetah-gravity-0.1": {"gravity": {"": (0.0, 0.0, -0.981)}},
    "halfcheetah-gravity-0.5": {"gravity": {"": (0.0, 0.0, -4.905)}},
    "halfcheetah-gravity-2.0": {"gravity": {"": (0.0, 0.0, -19.62)}},
    "halfcheetah-gravity-5.0": {"gravity": {"": (0.0, 0.0, -49.05)}},
    "halfcheetah-kinematic-footjnt-easy": {"jnt_range": {"bfoot": (-0.32, 0.628), "ffoot": (-0.4, 0.4)}},
    "halfcheetah-kinematic-footjnt-medium": {"jnt_range": {"bfoot": (-0.2, 0.3925), "ffoot": (-0.25, 0.25)}},
    "halfcheetah-kinematic-footjnt-hard": {"jnt_range": {"bfoot": (-0.08, 0.157), "ffoot": (-0.1, 0.1)}},
    "halfcheetah-kinematic-thighjnt-easy": {"jnt_range": {"bthigh": (-0.416, 0.84), "fthigh": (-0.8, 0.56)}},
    "halfcheetah-kinematic-thighjnt-medium": {"jnt_range": {"bthigh": (-0.26, 0.525), "fthigh": (-0.5, 0.35)}},
    "halfcheetah-kinematic-thighjnt-hard": {"jnt_range": {"bthigh": (-0.104, 0.21), "fthigh": (-0.2, 0.14)}},
    "halfcheetah-morph-thigh-easy": {
        "geom_size": {
            "bthigh": (0.046, 0.07778174593, 0.0),
            "bshin": (0.046, 0.09924716621, 0.0),
            "fthigh": (0.046, 0.06726812024, 0.0),
            "fshin": (0.046, 0.08514693183, 0.0),
        },
        "geom_pos": {
            "bthigh": (0.055, 0.0, -0.055),
            "bshin": (-0.065, 0.0, -0.075),
            "fthigh": (-0.045, 0.0, -0.05),
            "fshin": (0.055, 0.0, -0.065),
        },
        "body_pos": {
            "bshin": (0.11, 0.0, -0.11),
            "bfoot": (-0.13, 0.0, -0.15),
            "fshin": (-0.09, 0.0, -0.1),
            "ffoot": (0.11, 0.0, -0.13),
        },
        "body_mass": {
            "torso": (7.170816145,),
            "bthigh": (1.093247837,),
            "bshin": (1.309636659,),
            "bfoot": (1.256740974,),
            "fthigh": (0.9872619743,),
            "fshin": (1.167494876,),
            "ffoot": (1.014801535,),
        },
    },
    "halfcheetah-morph-thigh-medium": {
        "geom_size": {
            "bthigh": (0.046, 0.05656854249, 0.0),
            "bshin": (0.046, 0.09924716621, 0.0),
            "fthigh": (0.046, 0.05315072906, 0.0),
            "fshin": (0.046, 0.08514693183, 0.0),
        },
        "geom_pos": {
            "bthigh": (0.04, 0.0, -0.04),
            "bshin": (-0.065, 0.0, -0.075),
            "fthigh": (-0.035, 0.0, -0.04),
            "fshin": (0.055, 0.0, -0.065),
        },
        "body_pos": {
            "bshin": (0.08, 0.0, -0.08),
            "bfoot": (-0.13, 0.0, -0.15),
            "fshin": (-0.07, 0.0, -0.08),
            "ffoot": (0.11, 0.0, -0.13),
        },
        "body_mass": {
            "torso": (7.358004305,),
            "bthigh": (0.9023576072,),
            "bshin": (1.343823629,),
            "bfoot": (1.289547146,),
            "fthigh": (0.8670038781,),
            "fshin": (1.197971354,),
            "ffoot": (1.041292081,),
        },
    },
    "halfcheetah-morph-thigh-hard": {
        "geom_size": {
            "bthigh": (0.046, 0.01414213562, 0.0),
            "bshin": (0.046, 0.09924716621, 0.0),
            "fthigh": (0.046, 0.03201562119, 0.0),
            "fshin": (0.046, 0.08514693183, 0.0),
        },
        "geom_pos": {
            "bthigh": (0.01, 0.0, -0.01),
            "bshin": (-0.065, 0.0, -0.075),
            "fthigh": (-0.02, 0.0, -0.025),
            "fshin": (0.055, 0.0, -0.065),
        },
        "body_pos": {
            "bshin": (0.02, 0.0, -0.02),
            "bfoot": (-0.13, 0.0, -0.15),
            "fshin": (-0.04, 0.0, -0.05),
            "ffoot": (0.11, 0.0, -0.13),
        },
        "body_mass": {
            "torso": (7.720583784,),
            "bthigh": (0.4863403641,),
            "bshin": (1.410043062,),
            "bfoot": (1.353092003,),
            "fthigh": (0.6803334421,),
            "fshin": (1.257003642,),
            "ffoot": (1.092603703,),
        },
    },
    "halfcheetah-morph-torso-easy": {
        "geom_size": {"torso": (0.046, 0.4, 0.0)},
        "geom_pos": {"head": (0.5, 0.0, 0.1)},
        "body_pos": {"bthigh": (-0.4, 0.0, 0.0), "fthigh": (0.4, 0.0, 0.0)},
        "body_mass": {
            "torso": (5.73125,),
            "bthigh": (1.646875,),
            "bshin": (1.69375,),
            "bfoot": (1.16875,),
            "fthigh": (1.534375,),
            "fshin": (1.28125,),
            "ffoot": (0.94375,),
        },
    },
    "halfcheetah-morph-torso-medium": {
        "geom_size": {"torso": (0.046, 0.25, 0.0)},
        "geom_pos": {"head": (0.35, 0.0, 0.1)},
        "body_pos": {"bthigh": (-0.25, 0.0, 0.0), "fthigh": (0.25, 0.0, 0.0)},
        "body_mass": {
            "torso": (4.807940447,),
            "bthigh": (1.830769231,),
            "bshin": (1.882878412,),
            "bfoot": (1.299255583,),
            "fthigh": (1.705707196,),
            "fshin": (1.424317618,),
            "ffoot": (1.049131514,),
        },
    },
    "halfcheetah-morph-torso-hard": {
        "geom_size": {"torso": (0.046, 0.1, 0.0)},
        "geom_pos": {"head": (0.2, 0.0, 0.1)},
        "body_pos": {"bthigh": (-0.1, 0.0, 0.0), "fthigh": (0.1, 0.0, 0.0)},
        "body_mass": {
            "torso": (3.652513966,),
            "bthigh": (2.060893855,),
            "bshin": (2.119553073,),
            "bfoot": (1.462569832,),
            "fthigh": (1.920111732,),
            "fshin": (1.603351955,),
            "ffoot": (1.181005587,),
        },
    },
    "hopper-friction-0.1": {
        "geom_friction": {
            "torso_geom": (0.09, 0.005, 0.0001),
            "thigh_geom": (0.09, 0.005, 0.0001),
            "leg_geom": (0.09, 0.005, 0.0001),
            "foot_geom": (0.2, 0.005, 0.0001),
        }
    },
    "hopper-friction-0.5": {
        "geom_friction": {
            "torso_geom": (0.45, 0.005, 0.0001),
            "thigh_geom": (0.45, 0.005, 0.0001),
            "leg_geom": (0.45, 0.005, 0.0001),
            "foot_geom": (1.0, 0.005, 0.0001),
        }
    },
    "hopper-friction-2.0": {
        "geom_friction": {
            "torso_geom": (1.8, 0.005, 0.0001),
            "thigh_geom": (1.8, 0.005, 0.0001),
            "leg_geom": (1.8, 0.005, 0.0001),
            "foot_geom": (4.0, 0.005, 0.0001),
        }
    },
    "hopper-friction-5.0": {
        "geom_friction": {
            "torso_geom": (4.5, 0.005, 0.0001),
            "thigh_geom": (4.5, 0.005, 0.0001),
            "leg_geom": (4.5, 0.005, 0.0001),
            "foot_geom": (10.0, 0.005, 0.0001),
        }
    },
    "hopper-gravity-0.1": {"gravity": {"": (0.0, 0.0, -0.981)}},
    "hopper-gravity-0.5": {"gravity": {"": (0.0, 0.0, -4.905)}},
    "hopper-gravity-2.0": {"gravity": {"": (0.0, 0.0, -19.62)}},
    "hopper-gravity-5.0": {"gravity": {"": (0.0, 0.0, -49.05)}},
    "hopper-kinematic-footjnt-easy": {"jnt_range": {"foot_joint": (-0.6283185307, 0.6283185307)}},
    "hopper-kinematic-footjnt-medium": {"jnt_range": {"foot_joint": (-0.3926990817, 0.3926990817)}},
    "hopper-kinematic-footjnt-hard": {"jnt_range": {"foot_joint": (-0.1570796327, 0.1570796327)}},
    "hopper-kinematic-legjnt-easy": {"jnt_range": {"leg_joint": (-2.094395102, 0.0)}},
    "hopper-kinematic-legjnt-medium": {"jnt_range": {"leg_joint": (-1.308996939, 0.0)}},
    "hopper-kinematic-legjnt-hard": {"jnt_range": {"leg_joint": (-0.5235987756, 0.0)}},
    "hopper-morph-foot-easy": {
        "geom_size": {"foot_geom": (0.048, 0.156, 0.0)},
        "geom_pos": {"foot_geom": (-0.078, 0.0, 0.1)},
        "body_mass": {"foot": (2.721574282,)},
    },
    "hopper-morph-foot-medium": {
        "geom_size": {"foot_geom": (0.036, 0.117, 0.0)},
        "geom_pos": {"foot_geom": (-0.091, 0.0, 0.1)},
        "body_mass": {"foot": (1.14816415,)},
    },
    "hopper-morph-foot-hard": {
        "geom_size": {"foot_geom": (0.024, 0.078, 0.0)},
        "geom_pos": {"foot_geom": (-0.104, 0.0, 0.1)},
        "body_mass": {"foot": (0.3401967853,)},
    },
    "hopper-morph-torso-easy": {
        "geom_size": {"torso_geom": (0.075, 0.24, 0.0)},
        "geom_pos": {"torso_geom": (0.0, 0.0, 0.04)},
        "body_mass": {"torso": (10.24944603,)},
    },
    "hopper-morph-torso-medium": {
        "geom_size": {"torso_geom": (0.1, 0.32, 0.0)},
        "geom_pos": {"torso_geom": (0.0, 0.0, 0.12)},
        "body_mass": {"torso": (24.29498319,)},
    },
    "hopper-morph-torso-hard": {
        "geom_size": {"torso_geom": (0.125, 0.4, 0.0)},
        "geom_pos": {"torso_geom": (0.0, 0.0, 0.2)},
        "body_mass": {"torso": (47.45113904,)},
    },
    "walker2d-friction-0.1": {
        "geom_friction": {
            "floor": (0.07, 0.01, 0.01),
            "torso_geom": (0.09, 0.01, 0.01),
            "thigh_geom": (0.09, 0.01, 0.01),
            "leg_geom": (0.09, 0.01, 0.01),
            "foot_geom": (0.09, 0.01, 0.01),
            "thigh_left_geom": (0.09, 0.01, 0.01),
            "leg_left_geom": (0.09, 0.01, 0.01),
            "foot_left_geom": (0.19, 0.01, 0.01),
        }
    },
    "walker2d-friction-0.5": {
        "geom_friction": {
            "floor": (0.35, 0.05, 0.05),
            "torso_geom": (0.45, 0.05, 0.05),
            "thigh_geom": (0.45, 0.05, 0.05),
            "leg_geom": (0.45, 0.05, 0.05),
            "foot_geom": (0.45, 0.05, 0.05),
            "thigh_left_geom": (0.45, 0.05, 0.05),
            "leg_left_geom": (0.45, 0.05, 0.05),
            "foot_left_geom": (0.95, 0.05, 0.05),
        }
    },
    "walker2d-friction-2.0": {
        "geom_friction": {
            "floor": (1.4, 0.2, 0.2),
            "torso_geom": (1.8, 0.2, 0.2),
            "thigh_geom": (1.8, 0.2, 0.2),
            "leg_geom": (1.8, 0.2, 0.2),
            "foot_geom": (1.8, 0.2, 0.2),
            "thigh_left_geom": (1.8, 0.2, 0.2),
            "leg_left_geom": (1.8, 0.2, 0.2),
            "foot_left_geom": (3.8, 0.2, 0.2),
        }
    },
    "walker2d-friction-5.0": {
        "geom_friction": {
            "floor": (3.5, 0.5, 0.5),
            "torso_geom": (4.5, 0.5, 0.5),
            "thigh_geom": (4.5, 0.5, 0.5),
            "leg_geom": (4.5, 0.5, 0.5),
            "foot_geom": (4.5, 0.5, 0.5),
            "thigh_left_geom": (4.5, 0.5, 0.5),
            "leg_left_geom": (4.5, 0.5, 0.5),
            "foot_left_geom": (9.5, 0.5, 0.5),
        }
    },
    "walker2d-gravity-0.1": {"gravity": {"": (0.0, 0.0, -0.981)}},
    "walker2d-gravity-0.5": {"gravity": {"": (0.0, 0.0, -4.905)}},
    "walker2d-gravity-2.0": {"gravity": {"": (0.0, 0.0, -19.62)}},
    "walker2d-gravity-5.0": {"gravity": {"": (0.0, 0.0, -49.05)}},
    "walker2d-kinematic-footjnt-easy": {
        "jnt_range": {"foot_joint": (-0.6283185307, 0.6283185307), "foot_left_joint": (-0.6283185307, 0.6283185307)}
    },
    "walker2d-kinematic-footjnt-medium": {
        "jnt_range": {"foot_joint": (-0.3926990817, 0.3926990817), "foot_left_joint": (-0.3926990817, 0.3926990817)}
    },
    "walker2d-kinematic-footjnt-hard": {
        "jnt_range": {"foot_joint": (-0.1570796327, 0.1570796327), "foot_left_joint": (-0.1570796327, 0.1570796327)}
    },
    "walker2d-kinematic-thighjnt-easy": {
        "jnt_range": {"thigh_joint": (-2.094395102, 0.0), "thigh_left_joint": (-2.094395102, 0.0)}
    },
    "walker2d-kinematic-thighjnt-medium": {
        "jnt_range": {"thigh_joint": (-1.308996939, 0.0), "thigh_left_joint": (-1.308996939, 0.0)}
    },
    "walker2d-kinematic-thighjnt-hard": {
        "jnt_range": {"thigh_joint": (-0.5235987756, 0.0), "thigh_left_joint": (-0.5235987756, 0.0)}
    },
    "walker2d-morph-leg-easy": {
        "geom_size": {
            "thigh_geom": (0.05, 0.275, 0.0),
            "leg_geom": (0.04, 0.2, 0.0),
            "thigh_left_geom": (0.05, 0.275, 0.0),
            "leg_left_geom": (0.04, 0.2, 0.0),
        },
        "geom_pos": {
            "thigh_geom": (0.0, 0.0, -0.275),
            "leg_geom": (0.0, 0.0, -0.05),
            "thigh_left_geom": (0.0, 0.0, -0.275),
            "leg_left_geom": (0.0, 0.0, -0.05),
        },
        "jnt_pos": {"leg_joint": (0.0, 0.0, 0.15), "leg_left_joint": (0.0, 0.0, 0.15)},
        "body_mass": {
            "thigh": (4.843288674,),
            "leg": (2.278701871,),
            "thigh_left": (4.843288674,),
            "leg_left": (2.278701871,),
        },
    },
    "walker2d-morph-leg-medium": {
        "geom_size": {
            "thigh_geom": (0.05, 0.35, 0.0),
            "leg_geom": (0.04, 0.125, 0.0),
            "thigh_left_geom": (0.05, 0.35, 0.0),
            "leg_left_geom": (0.04, 0.125, 0.0),
        },
        "geom_pos": {
            "thigh_geom": (0.0, 0.0, -0.35),
            "leg_geom": (0.0, 0.0, -0.125),
            "thigh_left_geom": (0.0, 0.0, -0.35),
            "leg_left_geom": (0.0, 0.0, -0.125),
        },
        "jnt_pos": {"leg_joint": (0.0, 0.0, 0.0), "leg_left_joint": (0.0, 0.0, 0.0)},
        "body_mass": {
            "thigh": (6.021385919,),
            "leg": (1.524719635,),
            "thigh_left": (6.021385919,),
            "leg_left": (1.524719635,),
        },
    },
    "walker2d-morph-leg-hard": {
        "geom_size": {
            "thigh_geom": (0.05, 0.425, 0.0),
            "leg_geom": (0.04, 0.05, 0.0),
            "thigh_left_geom": (0.05, 0.425, 0.0),
            "leg_left_geom": (0.04, 0.05, 0.0),
        },
        "geom_pos": {
            "thigh_geom": (0.0, 0.0, -0.425),
            "leg_geom": (0.0, 0.0, -0.2),
            "thigh_left_geom": (0.0, 0.0, -0.425),
            "leg_left_geom": (0.0, 0.0, -0.2),
        },
        "jnt_pos": {"leg_joint": (0.0, 0.0, -0.15), "leg_left_joint": (0.0, 0.0, -0.15)},
        "body_mass": {
            "thigh": (7.199483164,),
            "leg": (0.7707373977,),
            "thigh_left": (7.199483164,),
            "leg_left": (0.7707373977,),
        },
    },
    "walker2d-morph-torso-easy": {
        "geom_size": {"torso_geom": (0.075, 0.24, 0.0)},
        "geom_pos": {"torso_geom": (0.0, 0.0, 0.04)},
        "body_mass": {"torso": (10.24944603,)},
    },
    "walker2d-morph-torso-medium": {
        "geom_size": {"torso_geom": (0.1, 0.32, 0.0)},
        "geom_pos": {"torso_geom": (0.0, 0.0, 0.12)},
        "body_mass": {"torso": (24.29498319,)},
    },
    "walker2d-morph-torso-hard": {
        "geom_size": {"torso_geom": (0.125, 0.4, 0.0)},
        "geom_pos": {"torso_geom": (0.0, 0.0, 0.2)},
        "body_mass": {"torso": (47.45113904,)},
    },
}
"""ODRL's compiled values of the fields its task's file changes (``gravity``: ``opt.gravity``)."""

_OBJ = {"geom": "mjOBJ_GEOM", "jnt": "mjOBJ_JOINT", "body": "mjOBJ_BODY"}


def _model(name: str, base_model: str = "odrl", shift: MuJoCoShift | None = None) -> Any:
    task = odrl_task(name)
    kwargs = (task.shift if shift is None else shift).to_kwargs()
    env = gym.make(MUJOCO_ENV_ID, env_id=task.env_id, base_model=base_model, **kwargs)
    unwrapped: Any = env.unwrapped  # a MujocoEnv
    model = unwrapped.model
    env.close()
    return model


def _rows(model: Any, field: str) -> dict[str, np.ndarray]:
    import mujoco

    obj = getattr(mujoco.mjtObj, _OBJ[field.split("_")[0]])
    values = np.asarray(getattr(model, field))
    return {mujoco.mj_id2name(model, obj, i) or f"#{i}": np.atleast_1d(values[i]) for i in range(len(values))}


@pytest.fixture(scope="module")
def bases() -> dict[str, Any]:
    """ODRL's base model of each robot (no shift), to check that nothing else changes."""
    return {
        task.env_id: _model(name, shift=MuJoCoShift()) for name, task in ODRL_TASKS.items() if "gravity-0.1" in name
    }


def test_the_table_holds_odrls_80_names() -> None:
    robots, scales, levels = (
        ("ant", "halfcheetah", "hopper", "walker2d"),
        ("0.1", "0.5", "2.0", "5.0"),
        ("easy", "medium", "hard"),
    )
    expected = {f"{r}-{f}-{k}" for r in robots for f in ("friction", "gravity") for k in scales}
    parts = {
        "ant": (("kinematic", "anklejnt"), ("kinematic", "hipjnt"), ("morph", "alllegs"), ("morph", "halflegs")),
        "halfcheetah": (("kinematic", "footjnt"), ("kinematic", "thighjnt"), ("morph", "thigh"), ("morph", "torso")),
        "hopper": (("kinematic", "footjnt"), ("kinematic", "legjnt"), ("morph", "foot"), ("morph", "torso")),
        "walker2d": (("kinematic", "footjnt"), ("kinematic", "thighjnt"), ("morph", "leg"), ("morph", "torso")),
    }
    expected |= {f"{r}-{f}-{p}-{lv}" for r, ps in parts.items() for f, p in ps for lv in levels}
    assert set(ODRL_TASKS) == expected == set(ODRL_FIELDS)
    assert len(ODRL_TASKS) == 80


@pytest.mark.parametrize("name", sorted(ODRL_FIELDS))
def test_each_task_builds_odrls_changed_fields(name: str, bases: dict[str, Any]) -> None:
    model = _model(name)
    base = bases[odrl_task(name).env_id]
    expected = ODRL_FIELDS[name]
    gravity = expected.get("gravity", {}).get("", tuple(base.opt.gravity))
    np.testing.assert_allclose(model.opt.gravity, gravity, rtol=1e-9, atol=1e-12)
    for field in FIELDS:
        rows, base_rows = _rows(model, field), _rows(base, field)
        for element, value in rows.items():
            # A changed element has ODRL's value; every other element is the base model's.
            want = expected.get(field, {}).get(element, base_rows[element])
            np.testing.assert_allclose(value, want, rtol=1e-9, atol=1e-12, err_msg=f"{name}: {field}[{element}]")


def test_walker2d_base_model_differs_from_gymnasium_only_in_the_right_foot() -> None:
    gym_model = _model("walker2d-friction-0.5", base_model="gymnasium")
    odrl_model = _model("walker2d-friction-0.5")
    friction = _rows(gym_model, "geom_friction")
    assert friction["foot_geom"][0] == pytest.approx(1.9 * 0.5)  # Gymnasium v5's 1.9, scaled
    assert _rows(odrl_model, "geom_friction")["foot_geom"][0] == pytest.approx(0.9 * 0.5)  # ODRL's 0.9, scaled
    diff = np.argwhere(np.asarray(gym_model.geom_friction) != np.asarray(odrl_model.geom_friction))
    assert [tuple(i) for i in diff] == [(4, 0)]  # foot_geom's sliding coefficient, nothing else


def test_hopper_friction_is_body_friction_and_differs_from_friction() -> None:
    # ODRL's Hopper file keeps the floor at 1.0 (body_friction); --shift friction=K scales the floor too.
    task = odrl_task("hopper-friction-0.5")
    assert task.shift == parse_shifts(["body_friction=0.5"])
    floor = _rows(_model("hopper-friction-0.5", shift=parse_shifts(["friction=0.5"])), "geom_friction")["floor"]
    assert floor[0] == pytest.approx(0.5)
    assert _rows(_model("hopper-friction-0.5"), "geom_friction")["floor"][0] == 1.0
    for robot in ("ant", "halfcheetah", "walker2d"):  # their files scale the floor too: that is friction=K
        assert odrl_task(f"{robot}-friction-0.5").shift == MuJoCoShift(friction=0.5)


def test_references_are_odrls_per_task() -> None:
    task = odrl_task("halfcheetah-gravity-0.5")
    assert (task.ref_min, task.ref_max) == (-280.178953, 9509.15)
    assert task.normalised(-280.178953) == 0.0
    assert task.normalised(9509.15) == pytest.approx(100.0)
    walker = odrl_task("walker2d-kinematic-footjnt-hard")
    assert (walker.ref_min, walker.ref_max) == (10.079455055289959, 4592.3)
    cfg = MuJoCoConfig(env_id=task.env_id, shift=task.shift, task=task.name)
    assert cfg.normalised(4614.485523) == pytest.approx(100.0 * (4614.485523 + 280.178953) / (9509.15 + 280.178953))
    plain = MuJoCoConfig(env_id=task.env_id, shift=task.shift)  # no task: D4RL's references, as before
    assert plain.normalised(1000.0) == d4rl_normalised("HalfCheetah-v5", 1000.0)


def test_a_task_config_must_be_its_own_env_and_shift() -> None:
    with pytest.raises(
        ValueError, match=r"^task: 'halfcheetah-gravity-0\.5' is HalfCheetah-v5 with shift gravity=0\.5"
    ):
        MuJoCoConfig(env_id="HalfCheetah-v5", shift=MuJoCoShift(gravity=2.0), task="halfcheetah-gravity-0.5")


def test_new_fields_at_their_defaults_keep_config_ids() -> None:
    from shiftrl.config import to_dict

    written = to_dict(PRESETS["paper"])
    assert "task" not in written and "base_model" not in written
    assert set(written["shift"]) == {"gravity", "friction", "joint_range", "geom_size"}
    assert to_dict(MuJoCoConfig(base_model="odrl"))["base_model"] == "odrl"


runner = CliRunner()


def _invoke(*args: str) -> tuple[int, str]:
    res = runner.invoke(app, list(args))
    return res.exit_code, res.stderr


def test_cli_unknown_task_is_one_line_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, err = _invoke("mujoco", "--task", "halfcheetah-gravity-0.3", "--preset", "smoke", "--out", str(out))
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    for word in (
        "ant",
        "halfcheetah",
        "hopper",
        "walker2d",
        "friction",
        "gravity",
        "kinematic",
        "morph",
        "easy",
        "hard",
    ):
        assert word in err
    assert not out.exists()


@pytest.mark.parametrize("extra", [("--env", "HalfCheetah-v5"), ("--shift", "gravity=0.5")])
def test_cli_task_with_env_or_shift_is_one_line_exit_2(tmp_path: Path, extra: tuple[str, str]) -> None:
    out = tmp_path / "out"
    code, err = _invoke("mujoco", "--task", "halfcheetah-gravity-0.5", *extra, "--preset", "smoke", "--out", str(out))
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and extra[0] in err
    assert not out.exists()


def test_cli_bad_base_model_is_one_line_exit_2(tmp_path: Path) -> None:
    code, err = _invoke("mujoco", "--env", "Humanoid-v5", "--base-model", "odrl", "--out", str(tmp_path / "o"))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "base_model" in err


def test_friction_scale_is_recorded_exactly() -> None:
    # body_friction scales the sliding coefficient only: the torsional and rolling ones stay (as in ODRL's file).
    model = _model("hopper-friction-2.0")
    assert math.isclose(_rows(model, "geom_friction")["foot_geom"][0], 4.0)
    assert tuple(_rows(model, "geom_friction")["foot_geom"][1:]) == (0.005, 0.0001)
