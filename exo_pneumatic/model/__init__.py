"""
The drive model of the paper (numpy and the standard library only, no ROS).

The geometry of a drive unit, the chambers' torque and stiffness, gravity, the pressure
profiles, the inverse model (the solver), the twelve joints and the valve codes; the modules are
``geometry``, ``chamber``, ``gravity``, ``profiles``, ``solver``, ``joints``, ``valve_codes``
and ``checks`` (the finite-number check of every settings dataclass).  See docs/model.md.
"""

from exo_pneumatic.model.chamber import closed_pressure_a_pa
from exo_pneumatic.model.chamber import closed_pressure_b_pa
from exo_pneumatic.model.chamber import line_pressures_pa
from exo_pneumatic.model.chamber import stiffness_at_pressures_nm_per_rad
from exo_pneumatic.model.chamber import stiffness_nm_per_rad
from exo_pneumatic.model.chamber import torque_at_pressures_nm
from exo_pneumatic.model.chamber import torque_nm
from exo_pneumatic.model.chamber import trapped_pressures_pa
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import P_ATM_PA
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.gravity import DEFAULT_GRAVITY
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.gravity import interaction_torque_nm
from exo_pneumatic.model.gravity import transparency
from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import ARMS
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.model.profiles import all_profiles
from exo_pneumatic.model.profiles import profile
from exo_pneumatic.model.profiles import PROFILE_NAMES
from exo_pneumatic.model.profiles import ProfilePoint
from exo_pneumatic.model.solver import ChamberConfig
from exo_pneumatic.model.solver import envelope
from exo_pneumatic.model.solver import InfeasibleTorqueError
from exo_pneumatic.model.solver import solve
from exo_pneumatic.model.solver import stiffness_range_nm_per_rad
from exo_pneumatic.model.solver import torque_range_nm
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.model.valve_codes import validate_code
from exo_pneumatic.model.valve_codes import VALVE_NAMES

__all__ = [
    'all_profiles', 'arm_joints', 'ARMS', 'ATMOSPHERE', 'ChamberConfig', 'CLOSED',
    'closed_pressure_a_pa', 'closed_pressure_b_pa', 'DEFAULT_GRAVITY', 'default_spec',
    'DriveGeometry', 'envelope', 'GravityModel', 'InfeasibleTorqueError',
    'interaction_torque_nm', 'JOINT_NAMES', 'JointSpec', 'line_pressures_pa', 'P_ATM_PA',
    'PAPER_GEOMETRY', 'profile', 'PROFILE_NAMES', 'ProfilePoint', 'solve',
    'stiffness_at_pressures_nm_per_rad', 'stiffness_nm_per_rad', 'stiffness_range_nm_per_rad',
    'SUPPLY', 'torque_at_pressures_nm', 'torque_nm', 'torque_range_nm', 'transparency',
    'trapped_pressures_pa', 'VACUUM', 'validate_code', 'validate_joint_name', 'VALVE_NAMES',
]
