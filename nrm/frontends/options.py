"""The options shared by the ``nrm`` commands, in one place.

The parser classes (one-line errors; a command's options added on first
use), the argparse type of a quantity of the table of allowed values
(:func:`limit_type`), the MVC parameters theta and the anthropometrics
(:func:`add_theta`, :func:`add_body`, :func:`subject_from_args`) and the
JSON output (:func:`print_json`). The options of MVC recordings and their
fit: :mod:`nrm.frontends.mvc_options`. SI units in every help text.
"""

import argparse
import json
import math
import sys

from nrm.frontends.errors import CliError


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (a CliError: exit code 2)."""

    def error(self, message):
        # One line: which command, what is wrong and what is allowed.
        raise CliError(f"{self.prog}: {message} (see '{self.prog} --help')")


class LazyParser(Parser):
    """A sub-command's parser whose options are added when it is first used
    (parsed or asked for help), by its ``builder``: ``nrm --help`` and the
    other commands then never import that command's modules (numpy, scipy)."""

    builder = None

    def _build(self):
        builder, self.builder = self.builder, None
        if builder is not None:
            builder(self)

    def parse_known_args(self, *args, **kwargs):
        self._build()
        return super().parse_known_args(*args, **kwargs)

    def format_help(self):
        self._build()
        return super().format_help()

    def format_usage(self):
        self._build()
        return super().format_usage()


def limit_type(name):
    """An argparse type for the quantity ``name`` of the table of allowed
    values: its range, its message ("allowed: ...")."""
    from nrm.limits import limit
    return _parse_with(limit(name))


def _parse_with(entry):
    allowed = entry.allowed()

    def parse(text):
        try:
            value = int(text) if entry.integer else float(text)
        except ValueError:
            try:
                value = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{text!r} is not a number; allowed: {allowed}") from None
        if entry.integer and isinstance(value, float):
            if not math.isfinite(value):
                raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: {allowed}")
            if not value.is_integer():   # 1e3 is 1000; 2.5 is no count
                raise argparse.ArgumentTypeError(
                    f"{text} is not a whole number; allowed: {allowed}")
            value = int(value)
        if not entry.contains(value):
            raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: {allowed}")
        return value
    return parse


POSITIVE_REPS = limit_type("reps")


def add_theta(p, required=True):
    """The MVC parameters theta (eq. 13): --m-max [N.m], --t-fat [s], --fit-min, --t-s [s]."""
    g = p.add_argument_group("MVC parameters (theta of eq. 13)")
    g.add_argument("--m-max", type=limit_type("M_max"), required=required,
                   help="maximum isometric moment M_max [N.m]")
    g.add_argument("--t-fat", type=limit_type("T_fat"), required=required,
                   help="fatigue time constant T_fat [s]")
    g.add_argument("--fit-min", type=limit_type("fit_min"), required=required,
                   help="minimal fitness fit_min, in (0, 1)")
    g.add_argument("--t-s", type=limit_type("T_s"), default=0.11,
                   help="sensor time constant T_s [s] (default 0.11)")


def add_body(p):
    """The anthropometrics of Table 2: --shoulder-height [m], --body-mass [kg]."""
    g = p.add_argument_group("anthropometrics (Table 2)")
    g.add_argument("--shoulder-height", type=limit_type("h_S"), required=True,
                   help="sitting shoulder height h_S, seat to shoulder [m]")
    g.add_argument("--body-mass", type=limit_type("m_P"), required=True,
                   help="body mass m_P [kg]")


def subject_from_args(args, theta=None):
    """The :class:`~nrm.subject.Subject` of the theta and body options (``theta``:
    ``(M_max, T_s, fit_min, T_fat)`` from a fit instead of the options)."""
    from nrm.subject import Subject
    if theta is None:
        theta = (args.m_max, args.t_s, args.fit_min, args.t_fat)
    M_max, T_s, fit_min, T_fat = theta
    return Subject(M_max=M_max, T_fat=T_fat, fit_min=fit_min, T_s=T_s,
                   shoulder_height=args.shoulder_height, body_mass=args.body_mass)


def print_json(obj):
    """Print ``obj`` as indented JSON (numpy numbers and arrays as plain ones)."""
    print(json.dumps(obj, indent=2, default=_jsonable))


def _jsonable(x):
    np = sys.modules.get("numpy")     # not imported: x is no numpy object
    if np is not None and isinstance(x, (np.floating, np.integer)):
        return x.item()
    if np is not None and isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


FMU_KIND_HELP = (
    "the kind of FMU to run (the LumbarExtensor's, and the trainer's and controller's "
    "where the command couples them): native (C, needs only the C runtime; built on "
    "first use with the system C compiler) or python (pythonfmu, the readable "
    "reference); the same answers, the native one several times faster. Default: "
    "NRM_FMU_KIND, else native; beats NRM_FMU when that file is of the other kind")


def add_fmu_kind_option(parser):
    """Add ``--fmu-kind native|python`` (see :func:`nrm.fmi.cache.requested_kind`);
    the CLI's main applies it with :func:`nrm.fmi.cache.select_kind`."""
    from nrm.fmi.kinds import FMU_KINDS
    parser.add_argument("--fmu-kind", choices=FMU_KINDS, default=None,
                        help=FMU_KIND_HELP)
