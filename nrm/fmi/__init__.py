"""FMI layer: build the project's FMUs, find them, and drive one FMU instance
through fmpy (:mod:`nrm.fmi.session`)."""
