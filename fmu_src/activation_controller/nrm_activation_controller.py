"""pythonfmu slave of the ActivationController FMU (FMI 2.0 co-simulation).

A thin layer: variables, validation and stepping live in
:mod:`nrm_controller_model`; the equations it shares with the
LumbarExtensor FMU in :mod:`nrm_lumbar_physics` (shipped with this FMU, the
physics lives once); the FMI plumbing in :mod:`nrm_fmi_common` and :mod:`nrm_fmi_slave`.
"""

from pythonfmu.default_experiment import DefaultExperiment

import nrm_controller_model
import nrm_limits
import nrm_lumbar_physics
from nrm_fmi_slave import ModelSlave
from nrm_controller_model import VARIABLES, ActivationControllerModel

#: The class the FMU's native bridge instantiates.
slave_class = "ActivationController"


class ActivationController(ModelSlave):

    author = "nrm project"
    description = ("Activation controller for the lumbar extensors: follows the "
                   "sinusoidal exercise motion with feed-forward from a nominal "
                   "fatigue model plus PD feedback on the measured angle; ends "
                   "the set by saturation or missed range of motion (SI units)")
    version = "1.0.0"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=40.0,
                                           step_size=0.01)
    variables = VARIABLES
    guid_modules = (nrm_controller_model, nrm_lumbar_physics, nrm_limits)

    def make_model(self):
        return ActivationControllerModel()
