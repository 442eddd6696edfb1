"""SIGTERM for the ``nrm`` commands: turned into :class:`Terminated`, so that
the FMU sessions' clean-up runs as on Ctrl-C (exit code 143)."""


class Terminated(BaseException):
    """SIGTERM, turned into an exception so that the FMU sessions' clean-up
    (instances freed, extraction folders deleted) runs as on Ctrl-C. A
    command may raise it again with a text saying what was kept (printed
    after "nrm: terminated; ")."""


#: The SIGTERMs received while a command runs (cleared as it starts).
TERMINATED = []


def on_sigterm(signum, frame):
    """The SIGTERM handler the command line installs."""
    TERMINATED.append(signum)
    raise Terminated()


def check_terminated():
    """A SIGTERM that landed inside an FMU call comes back as that call's
    error: report it as the termination it is."""
    if TERMINATED:
        raise Terminated()
