"""nrm: N-repetition-maximum prediction from an isometric MVC measurement.

The musculoskeletal model is the LumbarExtensor FMU (FMI 2.0 co-simulation,
sources in ``fmu_src/``, with a TrainerDevice and an ActivationController
FMU for co-simulation); this package builds them, drives them through fmpy
and analyses the results. Subpackages by layer: ``nrm.fmi`` (sessions,
build, cache), ``nrm.experiments``, ``nrm.formulas``, ``nrm.frontends``.
"""

__version__ = "0.1.0"
