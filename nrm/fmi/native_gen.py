"""C headers generated from the Python tables, so no bound is typed twice.

:func:`limits_header` writes ``nrm_limits.h`` from ``fmu_src/common/nrm_limits.py``
(every entry's bounds, default and flags, the table's module constants) and
the constants of ``nrm_fmi_common.py``; :func:`vars_files` writes a model's
``nrm_vars.h`` / ``nrm_vars.c`` from its ``VARIABLES`` (the table of the
Python twin, in its order: index = value reference), its GUID and the
numeric constants of its Python module. Doubles are written as Python's
``repr``, which a C compiler reads back exactly (``INFINITY`` for inf).

Imports the FMUs' Python modules: run it in a build process (see
:mod:`nrm.fmi.native_build`).
"""

import importlib
import importlib.util
import math
import numbers
import re
import sys

import fmu_src
from pathlib import Path

SOURCE_DIR = Path(fmu_src.__file__).resolve().parent
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _import(module):
    for folder in (SOURCE_DIR / "common", SOURCE_DIR / "lumbar_extensor",
                   SOURCE_DIR / "trainer_device", SOURCE_DIR / "activation_controller"):
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
    return importlib.import_module(module)


def c_double(x):
    """``x`` as a C double literal that reads back as exactly ``x``."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    text = repr(x)
    return f"({text})" if text.startswith("-") else text


def c_string(s):
    """``s`` as a C string literal."""
    out = s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{out}"'


def _constants(module, prefix, also=()):
    """``#define PREFIX_NAME value`` for the upper-case numbers and strings
    of the module (and of the modules ``also``, where the module has no
    such name)."""
    names = {}
    for m in (*also, module):
        names.update(vars(m))
    lines = []
    for name, value in sorted(names.items()):
        if not name.isupper() or name.startswith("_") or not _NAME.match(name):
            continue
        if isinstance(value, bool):
            continue
        if isinstance(value, numbers.Integral) and abs(value) < 2 ** 63:
            lines.append(f"#define {prefix}_{name} {int(value)}LL")
        elif isinstance(value, numbers.Real):
            lines.append(f"#define {prefix}_{name} {c_double(value)}")
        elif isinstance(value, str) and prefix == "COMMON":
            lines.append(f"#define {prefix}_{name} {c_string(value)}")
    return lines


def limits_header():
    """The text of ``nrm_limits.h``."""
    limits = _import("nrm_limits")
    common = _import("nrm_fmi_common")
    lines = ["/* nrm_limits.h -- GENERATED from fmu_src/common/nrm_limits.py and",
             " * nrm_fmi_common.py by nrm/fmi/native_gen.py; do not edit. */",
             "#ifndef NRM_LIMITS_H", "#define NRM_LIMITS_H", "#include <math.h>", ""]
    lines.append(f"#define NRM_PI {c_double(math.pi)}  /* math.pi */")
    lines.append(f"#define NRM_E {c_double(math.e)}  /* math.e */")
    lines += _constants(limits, "NRM")
    lines.append("")
    for name, e in limits.LIMITS.items():
        p = f"LIM_{name}"
        lines.append(f"#define {p}_LO {c_double(e.lo)}")
        lines.append(f"#define {p}_HI {c_double(e.hi)}")
        if e.default is not None:
            lines.append(f"#define {p}_DEFAULT {c_double(e.default)}")
        lines.append(f"#define {p}_OPEN_LO {int(e.open_lo)}")
        lines.append(f"#define {p}_OPEN_HI {int(e.open_hi)}")
        lines.append(f"#define {p}_ZERO_OK {int(e.zero_ok)}")
    lines.append("")
    lines += [line for line in _constants(common, "COMMON")
              if not line.startswith("#define COMMON_STATE_MAGIC")]
    lines += ["", "#endif", ""]
    return "\n".join(lines)


_KINDS = {"parameter": "NRM_PARAMETER", "calculated": "NRM_CALCULATED",
          "input": "NRM_INPUT", "output": "NRM_OUTPUT"}
_TYPES = {"Real": "NRM_REAL", "Integer": "NRM_INTEGER", "Boolean": "NRM_BOOLEAN"}


def vars_files(name, model_module, guid):
    """``(nrm_vars.h, nrm_vars.c)`` texts of FMU ``name`` whose table is
    ``model_module.VARIABLES``; ``guid`` is the Python twin's."""
    module = _import(model_module)
    variables = module.VARIABLES
    head = [f"/* nrm_vars.h -- GENERATED for {name} from {model_module}.VARIABLES by",
            " * nrm/fmi/native_gen.py; do not edit. */",
            "#ifndef NRM_VARS_H", "#define NRM_VARS_H", '#include "nrm_model.h"', "",
            f"#define NRM_MODEL_NAME {c_string(name)}", f"#define NRM_GUID {c_string(guid)}",
            "", "enum {"]
    head += [f"    V_{v.name} = {i}," for i, v in enumerate(variables)]
    head += [f"    NRM_N_VARS = {len(variables)}", "};", "",
             "extern const nrm_var nrm_vars[NRM_N_VARS];", ""]
    # A model's state checks may live in a module of their own
    # (nrm_lumbar_states beside nrm_lumbar_model): their constants too.
    states = model_module.replace("_model", "_states")
    also = ()
    if states != model_module and importlib.util.find_spec(states) is not None:
        also = (_import(states),)
    head += _constants(module, "MODEL", also)
    head += ["", "#endif", ""]
    body = [f"/* nrm_vars.c -- GENERATED for {name} from {model_module}.VARIABLES; "
            "do not edit. */", '#include "nrm_vars.h"', "#include <math.h>", ""]
    rows = []
    for i, v in enumerate(variables):
        choices = "0, NULL, NULL"
        if v.choices:
            keys = sorted(v.choices)
            body.append(f"static const int choice_values_{i}[] = "
                        f"{{{', '.join(str(k) for k in keys)}}};")
            body.append(f"static const char *const choice_names_{i}[] = "
                        f"{{{', '.join(c_string(v.choices[k]) for k in keys)}}};")
            choices = f"{len(keys)}, choice_values_{i}, choice_names_{i}"
        start = float(v.default) if v.type != "Boolean" else float(bool(v.default))
        rows.append(f"    {{{c_string(v.name)}, {_KINDS[v.kind]}, {_TYPES[v.type]}, "
                    f"{c_double(start)}, {c_string(v.unit)}, {c_double(v.lo)}, "
                    f"{c_double(v.hi)}, {int(v.open_lo)}, {int(v.open_hi)}, "
                    f"{int(v.zero_ok)}, {choices}}},")
    body += ["", "const nrm_var nrm_vars[NRM_N_VARS] = {"] + rows + ["};", ""]
    return "\n".join(head), "\n".join(body)
