"""nrm: N-repetition-maximum prediction from an isometric MVC measurement.

The musculoskeletal model is the LumbarExtensor FMU (FMI 2.0 co-simulation,
sources in ``fmu_src/``); this package builds it, drives it through fmpy
and analyses the results.
"""

__version__ = "0.1.0"
