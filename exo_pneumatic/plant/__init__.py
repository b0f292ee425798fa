"""
The simulated plant: valves, chamber air and arm of every joint (no ROS; imports ``model``).

``valves`` is the ISO 6358 orifice model, ``physical_parameters`` the plant's physical
parameters (``ValveSupply``, ``JointPlantParams``, ``plant_params`` of a ``JointSpec``),
``hardware`` the figures of the valves' timing, the sensors and the command path
(``HardwareProfile``, ``IDEAL``, ``LAB``, ``SLOW_LAB``), ``integrator`` the integrator
(``PneumaticPlant``), which composes the ``patient``, the injected ``faults``, the
``orifice_bank`` and the hardware models of ``actuation`` and ``sensors``.  See docs/plant.md.
"""

from exo_pneumatic.plant.faults import SENSOR_FAULTS
from exo_pneumatic.plant.hardware import CommandTransport
from exo_pneumatic.plant.hardware import Encoder
from exo_pneumatic.plant.hardware import HardwareProfile
from exo_pneumatic.plant.hardware import IDEAL
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.plant.hardware import load_profile
from exo_pneumatic.plant.hardware import PressureSensor
from exo_pneumatic.plant.hardware import SLOW_LAB
from exo_pneumatic.plant.hardware import ValveTiming
from exo_pneumatic.plant.integrator import LINES
from exo_pneumatic.plant.integrator import PneumaticPlant
from exo_pneumatic.plant.physical_parameters import GravityTorque
from exo_pneumatic.plant.physical_parameters import JointPlantParams
from exo_pneumatic.plant.physical_parameters import plant_params
from exo_pneumatic.plant.physical_parameters import ValveSupply
from exo_pneumatic.plant.valves import flow_coefficient
from exo_pneumatic.plant.valves import LINEAR_RATIO
from exo_pneumatic.plant.valves import Orifice
from exo_pneumatic.plant.valves import RHO0_KG_M3
from exo_pneumatic.plant.valves import signed_flow_kg_s
from exo_pneumatic.plant.valves import T0_K

__all__ = [
    'CommandTransport', 'Encoder', 'flow_coefficient', 'GravityTorque', 'HardwareProfile',
    'IDEAL', 'JointPlantParams', 'LAB', 'LINEAR_RATIO', 'LINES', 'load_profile', 'Orifice',
    'plant_params', 'PneumaticPlant', 'PressureSensor', 'RHO0_KG_M3', 'SENSOR_FAULTS',
    'signed_flow_kg_s', 'SLOW_LAB', 'T0_K', 'ValveSupply', 'ValveTiming',
]
