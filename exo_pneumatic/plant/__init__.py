"""
The simulated plant: valves, chamber air and arm of every joint (no ROS; imports ``model``).

``valves`` is the ISO 6358 orifice model, ``params`` the plant's parameters (``ValveSupply``,
``JointPlantParams``, ``plant_params`` of a ``JointSpec``), ``plant_model`` the integrator
(``PneumaticPlant``).  See docs/plant.md.
"""

from exo_pneumatic.plant.params import GravityTorque
from exo_pneumatic.plant.params import JointPlantParams
from exo_pneumatic.plant.params import plant_params
from exo_pneumatic.plant.params import ValveSupply
from exo_pneumatic.plant.plant_model import LINES
from exo_pneumatic.plant.plant_model import PneumaticPlant
from exo_pneumatic.plant.plant_model import SENSOR_FAULTS
from exo_pneumatic.plant.valves import flow_coefficient
from exo_pneumatic.plant.valves import LINEAR_RATIO
from exo_pneumatic.plant.valves import Orifice
from exo_pneumatic.plant.valves import RHO0_KG_M3
from exo_pneumatic.plant.valves import signed_flow_kg_s
from exo_pneumatic.plant.valves import T0_K

__all__ = [
    'flow_coefficient', 'GravityTorque', 'JointPlantParams', 'LINEAR_RATIO', 'LINES', 'Orifice',
    'plant_params', 'PneumaticPlant', 'RHO0_KG_M3', 'SENSOR_FAULTS', 'signed_flow_kg_s', 'T0_K',
    'ValveSupply',
]
