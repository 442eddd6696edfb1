"""pythonfmu slave of the TrainerDevice FMU (FMI 2.0 co-simulation).

A thin layer: variables, validation and outputs live in
:mod:`nrm_trainer_model` (equations in :mod:`nrm_trainer_physics`), the FMI
plumbing shared by all nrm FMUs in :mod:`nrm_fmi_common` and :mod:`nrm_fmi_slave`. Module names are
unique across the project's FMUs on purpose (one process may load several).
"""

from pythonfmu.default_experiment import DefaultExperiment

import nrm_trainer_model
import nrm_limits
import nrm_trainer_physics
from nrm_fmi_slave import ModelSlave
from nrm_trainer_model import VARIABLES, TrainerDeviceModel

#: The class the FMU's native bridge instantiates.
slave_class = "TrainerDevice"


class TrainerDevice(ModelSlave):

    author = "nrm project"
    description = ("Weight-stack back-extension trainer: stack on a cable over "
                   "a cam on the lever, friction, stack and lever inertia; the "
                   "load moment on the trunk from its angle, velocity and "
                   "acceleration (memoryless, SI units)")
    version = "1.0.0"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=40.0,
                                           step_size=0.01)
    variables = VARIABLES
    guid_modules = (nrm_trainer_model, nrm_trainer_physics, nrm_limits)

    def make_model(self):
        return TrainerDeviceModel()
