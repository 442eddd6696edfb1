"""nrm: N-repetition-maximum prediction from an isometric MVC measurement.

The musculoskeletal model is the LumbarExtensor FMU (FMI 2.0 co-simulation,
sources in ``fmu_src/``, with a TrainerDevice and an ActivationController
FMU for co-simulation); this package builds them, drives them through fmpy
and analyses the results. Subpackages by layer: ``nrm.fmi`` (sessions,
build, cache), ``nrm.formulas``, ``nrm.experiments``, ``nrm.frontends``.

The main API is offered here by name, each name loaded on first use
(PEP 562), so ``import nrm`` imports neither numpy nor the FMU stack::

    import nrm
    subject = nrm.Subject(M_max=119.82, T_fat=6.99, fit_min=0.58)
    nrm.predict(subject, 10).closed_form_kg          # kg
"""

__version__ = "0.1.0"

#: Name -> the module that defines it (imported when the name is first used).
API = {
    "Subject": "nrm.subject",
    "PERSON2": "nrm.subject",
    "predict": "nrm.prediction",
    "Prediction": "nrm.prediction",
    "closed_form_nrm": "nrm.formulas.analytic",
    "closed_form_nrm_array": "nrm.formulas.analytic",
    "fit_relation": "nrm.formulas.relation",
    "epley_fraction": "nrm.formulas.population",
    "brzycki_fraction": "nrm.formulas.population",
    "mayhew_fraction": "nrm.formulas.population",
    "population_loads": "nrm.formulas.population",
    "simulated_nrm": "nrm.experiments.repetition_maximum",
    "emulate_mvc": "nrm.experiments.mvc",
    "fit_mvc": "nrm.experiments.mvc",
    "MvcRecording": "nrm.experiments.mvc",
    "read_recording": "nrm.experiments.recording",
    "fit_recording": "nrm.experiments.recording",
    "invert": "nrm.experiments.inversion",
    "load_repetition_curve": "nrm.experiments.load_repetition",
    "virtual_test": "nrm.experiments.virtual_test",
    "virtual_nrm": "nrm.experiments.virtual_test",
    "device_study": "nrm.experiments.device_study",
    "read_package": "nrm.experiments.ssp",
    "run_package": "nrm.experiments.ssp",
    "export_parameter_set": "nrm.experiments.ssp",
    "prescribe": "nrm.frontends.prescribe",
    "run_batch": "nrm.frontends.batch",
}

__all__ = ["__version__", *API]


def __getattr__(name):
    module = API.get(name)
    if module is None:
        raise AttributeError(f"module 'nrm' has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value          # later uses find it without this hook
    return value


def __dir__():
    return sorted(set(globals()) | set(API))
