"""Units of MVC recordings: the spellings a device export may use and their
factors to SI (time [s], moment [N.m]).

Standard library only, so that the command line can check ``--time-unit``
and ``--moment-unit`` without importing numpy or scipy.
"""

#: Time units a file may use, factor to s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3}
#: Moment units a file may use, factor to N.m.
MOMENT_UNITS = {"Nm": 1.0, "kNm": 1e3, "ftlb": 0.3048 * 4.4482216152605}

# Spellings in headers -> canonical unit.
TIME_SPELLINGS = {"s": "s", "sec": "s", "secs": "s", "second": "s", "seconds": "s",
                   "ms": "ms", "msec": "ms", "millisecond": "ms", "milliseconds": "ms"}
MOMENT_SPELLINGS = {"nm": "Nm", "n.m": "Nm", "n*m": "Nm", "n m": "Nm", "n·m": "Nm",
                     "n-m": "Nm", "newtonmeter": "Nm", "newton meter": "Nm",
                     "knm": "kNm", "kn.m": "kNm", "kn*m": "kNm", "kn m": "kNm",
                     "kn·m": "kNm", "kn-m": "kNm",
                     "ftlb": "ftlb", "ft.lb": "ftlb", "ft-lb": "ftlb", "ft lb": "ftlb",
                     "ft·lb": "ftlb", "ftlbf": "ftlb", "ft.lbf": "ftlb", "ft-lbf": "ftlb",
                     "ft·lbf": "ftlb", "lbft": "ftlb", "lb.ft": "ftlb", "lb-ft": "ftlb",
                     "lbf.ft": "ftlb", "lbf-ft": "ftlb", "lbf·ft": "ftlb", "lbfft": "ftlb"}


def canonical_spelling(text, spellings):
    """The unit ``text`` names in ``spellings`` (case and blanks ignored), or None."""
    key = text.strip().lower().replace(" ", " ")
    if key in spellings:
        return spellings[key]
    key = key.replace(" ", "")
    return spellings.get(key)


def canonical_unit(text, kind):
    """The canonical unit of a spelling, case-insensitive, or None.

    ``kind`` ``"time"``: s, sec, seconds, ms, msec, ...; ``"moment"``: Nm
    (also N.m, N*m, N m, N-m, N·m), kNm (kN.m, ...), ftlb (ft.lbf, ft-lb,
    ftlb, lbf.ft, lb-ft, ...).
    """
    spellings = TIME_SPELLINGS if kind == "time" else MOMENT_SPELLINGS
    return canonical_spelling(str(text), spellings)


#: Spellings accepted for a given unit (help texts and messages).
TIME_UNIT_HELP = "s, ms (also sec, msec; any case)"
MOMENT_UNIT_HELP = ("Nm (also N.m, N·m, N-m), kNm (kN.m), ftlb (ft.lbf, ft-lb, ft.lb, "
                    "lbf.ft, lb-ft); any case")
