"""Experiments on the FMUs: the MVC emulation and fit, the inversion, the
iterative N-RM search and (in :mod:`nrm.experiments.cosim`) co-simulation."""
