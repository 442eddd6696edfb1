"""pythonfmu slave of the LumbarExtensor FMU (FMI 2.0 co-simulation).

A thin layer: the variables, validation and time stepping live in
:mod:`nrm_lumbar_model` (with the equations in :mod:`nrm_lumbar_physics`);
the FMI plumbing shared by all nrm FMUs in :mod:`nrm_fmi_common` and :mod:`nrm_fmi_slave`.

The module name is unique on purpose: two FMUs whose scripts share a module
name in one process would run the first one's code.
"""

from pythonfmu.default_experiment import DefaultExperiment

import nrm_lumbar_model
import nrm_limits
import nrm_lumbar_physics
import nrm_lumbar_states
from nrm_fmi_slave import ModelSlave
from nrm_lumbar_model import VARIABLES, LumbarExtensorModel

#: The class the FMU's native bridge instantiates.
slave_class = "LumbarExtensor"


class LumbarExtensor(ModelSlave):

    author = "nrm project"
    description = ("Lumbar-extensor musculoskeletal model with muscle fatigue "
                   "for N-repetition-maximum prediction: dynamic, isometric "
                   "MVC and inverse modes (SI units)")
    version = "1.0.0"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=40.0,
                                           step_size=0.01)
    variables = VARIABLES
    guid_modules = (nrm_lumbar_model, nrm_lumbar_states, nrm_lumbar_physics, nrm_limits)

    def make_model(self):
        return LumbarExtensorModel()
