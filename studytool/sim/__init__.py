"""The embedded buzz-wire simulator: world, sensors, robot model and synthetic operator.

See docs/simulator.md for every model parameter (meaning, unit, value, source). The backend
that drives it through the runtime is :class:`studytool.backends.sim.SimBackend`.
"""

from __future__ import annotations

from studytool.core.testbed import CameraSpec, Testbed, load_testbed, testbed_from_dict
from studytool.sim.operator import (
    ContactCue,
    OperatorModel,
    OperatorProfile,
    Practice,
    Skill,
    SyntheticOperator,
    profile_from_mapping,
    skill,
)
from studytool.sim.policies import FactorEditingPolicy, SurveyPolicy
from studytool.sim.robot import RobotModel, RobotParams
from studytool.sim.sensors import DepthCameraRig
from studytool.sim.world import BuzzWireWorld, ContactResult, SimParams, start_pose

__all__ = [
    "BuzzWireWorld",
    "CameraSpec",
    "ContactCue",
    "ContactResult",
    "DepthCameraRig",
    "FactorEditingPolicy",
    "OperatorModel",
    "OperatorProfile",
    "Practice",
    "RobotModel",
    "RobotParams",
    "SimParams",
    "Skill",
    "SurveyPolicy",
    "SyntheticOperator",
    "Testbed",
    "load_testbed",
    "profile_from_mapping",
    "skill",
    "start_pose",
    "testbed_from_dict",
]
