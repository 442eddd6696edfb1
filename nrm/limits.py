"""nrm's table of allowed values (see ``fmu_src/common/nrm_limits.py``).

The table lives with the FMU sources, which ship it, so that the FMUs and
``nrm`` read the same file; this module re-exports it for the package.
"""

from fmu_src.common.nrm_limits import (  # noqa: F401
    LIMITS, SUBJECT_FIELDS, T_REC_PER_T_FAT, Limit, check, default, effective_T_rec, fmu_range,
    is_number, is_whole, limit, shown, steps_per_repetition, table2_parameters, table2_r_load,
    table2_theta,
)
