"""The one user-error class of the ``nrm`` command line.

Its own module so that every front-end module raises the class that
:func:`nrm.frontends.cli.main` catches, also under ``python -m
nrm.frontends.cli`` (where the CLI module runs as ``__main__`` and a
module importing ``nrm.frontends.cli`` gets a second copy of it).
"""


class CliError(Exception):
    """A user error: printed as one line, exit code 2."""
