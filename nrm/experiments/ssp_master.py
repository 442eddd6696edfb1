"""Our SSP master: run a checked package with :class:`nrm.experiments.cosim.System`.

:func:`run_package` applies the chosen parameter set
(:func:`choose_parameter_set`), the DefaultExperiment and the connections'
linear transformations, and steps the FMUs on a fixed grid; fmpy's own
``fmpy.ssp.simulate_ssp`` ignores all three (see :mod:`nrm.experiments.ssp`).
The run is written as CSV (:func:`csv_bytes`), atomically (:func:`write_atomic`).
"""

import math
import os
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nrm.experiments.ssp_checks import (
    check_experiment, check_parameter_set, read_package, read_parameter_set,
)
from nrm.experiments.ssp_model import OSP_ANNOTATION, SspError, one_line
from nrm.limits import limit

# --- choosing a parameter set -------------------------------------------------

def choose_parameter_set(package, name=None, file=None):
    """The parameter set to apply: the bound one, ``name`` (a ``.ssv`` of the
    package by file name without extension) or the external ``file``."""
    if name is not None and file is not None:
        raise SspError("give either a parameter set name or a parameter set file, not both")
    if file is not None:
        file = Path(file)
        try:
            data = file.read_bytes()
        except OSError as e:
            raise SspError(f"parameter set file {file}: {e.strerror or e}") from None
        pset = read_parameter_set(data, file.name)
    elif name is not None:
        if name not in package.parameter_sets:
            raise SspError(f"{package.path.name} has no parameter set {name!r}; it has "
                           f"{', '.join(package.parameter_sets)}")
        pset = package.parameter_sets[name]
    else:
        pset = package.default_set
    return pset, check_parameter_set(package, pset, complete=True)


# --- running -----------------------------------------------------------------

@dataclass
class SspRun:
    """Result of :func:`run_package`: ``time`` [s] and one column per output connector."""

    package: str
    parameter_set: str          # the .ssv used (file name)
    parameter_set_name: str     # its ssv:ParameterSet name
    start_time: float
    stop_time: float
    step: float
    time: np.ndarray
    columns: list               # [(component, connector, type, unit, values)]

    def __getitem__(self, key):
        comp, var = key.split(".", 1) if isinstance(key, str) else key
        for c, v, _, _, values in self.columns:
            if (c, v) == (comp, var):
                return values
        raise KeyError(key)

    def final(self):
        """``{"component.connector": last value}`` (int for Integer, bool for Boolean)."""
        return {f"{c}.{v}": _typed(t, values[-1]) for c, v, t, _, values in self.columns}


def _typed(t, x):
    if t == "Real" or not math.isfinite(x):
        return float(x)
    return int(round(x)) if t == "Integer" else bool(round(x))


def _grid(start, stop, step):
    check_experiment(start, stop if stop is not None and math.isfinite(stop) and stop > start
                      else None, None, "the experiment")
    if not (step is not None and math.isfinite(step) and step > 0):
        raise SspError(f"step = {step!r} s must be > 0")
    if not (stop is not None and math.isfinite(stop) and stop > start):
        raise SspError(f"stop time = {stop!r} s must be after the start time {start:g} s")
    longest = limit("ssp_stop_time").hi   # a run's simulated time: nrm.limits
    if stop - start > longest:
        raise SspError(f"stop time - start time = {stop - start:g} s; allowed: at most "
                       f"{longest:g} s (ssp_stop_time)")
    most = limit("ssp_steps").hi          # a run's rows: nrm.limits
    if (stop - start) / step > most:
        raise SspError(f"{stop - start:g} s in steps of {step:g} s are "
                       f"{(stop - start) / step:.6g} steps; allowed: at most {most} "
                       "(ssp_steps)")
    n = round((stop - start) / step)
    if n < 1 or abs(start + n * step - stop) > 1e-9 * max(1.0, abs(stop)):
        raise SspError(f"stop time - start time = {stop - start:g} s must be a whole multiple "
                       f"of the step {step:g} s")
    return n


def run_package(path, parameter_set=None, parameter_set_file=None, stop_time=None, step=None):
    """Run the package with our master (:class:`nrm.experiments.cosim.System`).

    ``parameter_set``: a ``.ssv`` of the package by file name without
    extension (default: the one the bindings name); ``parameter_set_file``:
    a ``.ssv`` from outside instead. ``stop_time`` and ``step`` [s] default
    to the DefaultExperiment's stopTime and its fixed-step annotation.
    """
    from nrm.experiments.cosim import Connection, System
    from nrm.fmi.session import FmuError

    package = read_package(path)
    pset, values = choose_parameter_set(package, parameter_set, parameter_set_file)
    start = package.start_time
    stop = package.stop_time if stop_time is None else float(stop_time)
    if stop is None:
        raise SspError(f"{package.path.name} has no DefaultExperiment stopTime: give the stop time")
    h = package.step if step is None else float(step)
    if h is None:
        raise SspError(f"{package.path.name} gives no step size (DefaultExperiment annotation "
                       f"{OSP_ANNOTATION}): give the step")
    _grid(start, stop, h)
    connections = [Connection(link.src, link.dst, link.factor, link.offset)
                   for link in package.links]
    outputs = package.outputs()
    with tempfile.TemporaryDirectory(prefix="nrm_ssp_") as tmp:
        paths = {}
        for i, c in enumerate(package.components.values()):
            paths[c.name] = Path(tmp) / f"component{i}.fmu"
            paths[c.name].write_bytes(package.entries[c.source])
        system = None
        try:
            system = System(paths, connections, values)
            result = system.run(stop, h, outputs, start_time=start)
        except (FmuError, RuntimeError, OSError) as e:
            culprit = next((n for n, s in (system.sessions.items() if system else ())
                            if any(str(e) in m for _, _, m in s.messages)), None)
            raise SspError(f"{package.path.name} with parameter set {pset.stem!r}: "
                           f"{culprit + ': ' if culprit else ''}{one_line(e)}") from None
        finally:
            if system is not None:
                system.close()
    columns = []
    for comp, var in outputs:
        k = package.connector((comp, var))
        unit = (k.unit if k.unit is not None else "") if k.type == "Real" else "1"
        columns.append((comp, var, k.type, unit,   # "": the FMU declares no unit
                        np.asarray(result[(comp, var)])))
    return SspRun(package.path.name, pset.file, pset.name, start, stop, h,
                  np.asarray(result.time), columns)


def _formatted(t, values):
    """The CSV text of each of ``values`` (a float array, a column of type
    ``t``): a Real as ``repr``, an Integer or Boolean as a whole number,
    ``nan`` where not finite; a column at a time."""
    values = values.tolist()
    if t == "Real":
        return list(map(repr, values))
    return [str(int(round(x))) if math.isfinite(x) else "nan" for x in values]


def csv_header(run):
    return ["time [s]"] + [f"{c}.{v} [{u}]" for c, v, _, u, _ in run.columns]


def csv_bytes(run):
    """``run`` as CSV bytes (``name [unit]`` header; Booleans as 0/1)."""
    columns = [_formatted("Real", np.asarray(run.time, dtype=float))]
    columns += [_formatted(t, np.asarray(values, dtype=float)) for _, _, t, _, values in run.columns]
    lines = [",".join(csv_header(run))]
    lines += map(",".join, zip(*columns))
    return ("\n".join(lines) + "\n").encode()

def write_atomic(output, data):
    """Write bytes to ``output`` through a temporary file in the same folder
    and :func:`os.replace`: a failure leaves no partial file and an existing
    file untouched."""
    output = Path(output)
    folder = output.parent if str(output.parent) else Path(".")
    if not folder.is_dir():
        raise SspError(f"cannot write {output}: folder {folder} does not exist")
    partial = folder / f".{output.name}.{uuid.uuid4().hex}.tmp"
    try:
        with open(partial, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, output)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
