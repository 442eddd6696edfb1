"""The kinds of FMU nrm runs (no imports: the command-line parser reads it).

``native``: C, needs nothing but the C runtime; for Simulink, Dymola,
OpenModelica, dSPACE, real-time and locked-down hosts, and the fast default.
``python``: pythonfmu, the readable reference, for reading and changing the
model. The same modelDescription and the same answers (see the FMU docs).
"""

#: The kinds of FMU, the default first.
FMU_KINDS = ("native", "python")


def check_kind(kind, what="fmu_kind"):
    """``kind`` if it is one of :data:`FMU_KINDS`; ValueError naming them."""
    if kind not in FMU_KINDS:
        raise ValueError(f"{what} = {kind!r} is unknown; allowed: {', '.join(FMU_KINDS)}")
    return kind
