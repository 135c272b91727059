"""The ``mgrs`` command line: argument parsing, progress bars and printing, no logic of its own
(what each command does is a library function in :mod:`mgrs_fmu.runs`)."""

from .commands import main

__all__ = ["main"]
