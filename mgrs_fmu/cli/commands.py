"""The ``mgrs`` command line: a thin shell over the library functions of :mod:`mgrs_fmu.runs`.

Commands
--------
``mgrs simulate SCENARIO.toml -o DATA.h5 [--duration S] [--seed N]``
    Run the plant over the scenario and write a sensor-data file with ``truth/``.
``mgrs estimate DATA.h5 -o EST.h5 [--method ls|kf] [--block-duration S] [--rate HZ]``
    Run an estimator over any sensor-data file and write an estimate file.
``mgrs compare DATA.h5 [-o DIR] [--methods ls,kf]``
    Run estimators over a file with truth and score them.
``mgrs systematics [SCENARIO.toml]``
    Print the systematic error budget of a scenario (default: the paper's).
``mgrs budget FILE.toml [-o DIR]``
    Tabulate and plot the MC error budget in the science band.
``mgrs sweep SCENARIO.toml -o RESULTS [--vary KEY=V1,V2 ...]``
    Monte Carlo over seeds and scenario parameters.
``mgrs dragfree DRAGFREE.toml [-o DIR] [--fmu]``
    Close the drag-free loop through an estimator.
``mgrs fmu build|check ...``, ``mgrs cosim SYSTEM.toml``
    Build or check FMUs; co-simulate a system of FMUs.
``mgrs bench plant|estimate|fmu``
    Time a component and print its real-time factors.

Every command that prints figures takes ``--json`` (one JSON line instead of text). The
parser is :mod:`.parser`, the commands' functions :mod:`.handlers`.

Exit status: 0 on success, 2 on a user error (bad arguments, a missing file, a scenario or
data file that does not validate, an output that would overwrite an input), printed as one
line ``mgrs: error: <message>`` on stderr; 130 on Ctrl-C or SIGTERM, leaving no partial
output file and an earlier output untouched.  A traceback means a bug; ``-vv`` shows the
traceback of user errors too.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator, Sequence
from typing import Final

from .interrupts import raise_if_signalled, signals_interrupt
from .parser import PAPER_SCENARIO, UsageError, build_parser

__all__ = ["EXIT_INTERRUPTED", "EXIT_USAGE", "PAPER_SCENARIO", "main"]

EXIT_USAGE: Final[int] = 2
EXIT_INTERRUPTED: Final[int] = 130  # 128 + SIGINT, as shells report Ctrl-C

_LOGGERS: Final[tuple[str, ...]] = ("mgrs_fmu", "models", "estimators")
"""The project's loggers, which ``-q``/``-v`` set; third-party loggers keep theirs."""

log = logging.getLogger(__name__)


def _one_line(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror and error.filename is not None:
        message = f"{error.filename}: {error.strerror}"
    else:
        message = str(error) or type(error).__name__
    return "; ".join(line.strip() for line in message.splitlines() if line.strip())


def _is_user_error(error: BaseException) -> bool:
    """A bad input (ValueError, its validation subclasses included), a file that cannot be
    read or written (OSError), or an FMU that fails (the host's FmuError, which can only
    have been raised if its module was imported)."""
    if isinstance(error, (ValueError, OSError)):
        return True
    master = sys.modules.get("mgrs_fmu.fmi.host.master")
    return master is not None and isinstance(error, master.FmuError)


@contextlib.contextmanager
def _logging(verbose: int, quiet: bool) -> Iterator[None]:
    """Log the project's loggers to stderr at the level ``-q``/``-v`` ask for, then put
    them back as they were (``main`` may run many times in one process)."""
    level = logging.ERROR if quiet else max(logging.DEBUG, logging.WARNING - 10 * verbose)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("mgrs: %(levelname)s: %(message)s"))
    loggers = [logging.getLogger(name) for name in _LOGGERS]
    previous = [logger.level for logger in loggers]
    for logger in loggers:
        logger.addHandler(handler)
        logger.setLevel(level)
    try:
        yield
    finally:
        for logger, old_level in zip(loggers, previous):
            logger.removeHandler(handler)
            logger.setLevel(old_level)


@contextlib.contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """Show each warning as one line ``mgrs: warning: …``; the project's DeprecationWarnings,
    which Python hides outside ``__main__``, are shown too, the other packages' filters are
    Python's defaults."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"mgrs: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.filterwarnings("always", category=DeprecationWarning, module=r"(mgrs_fmu|models|estimators)(\.|$)")
        warnings.showwarning = show
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``mgrs`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0 success, 2 user error, 130 interrupted (at any point, also while the
        command's modules are still being imported).
    """
    try:
        with signals_interrupt():  # from the start: a signal during the imports interrupts as well
            return _run(argv)
    except KeyboardInterrupt:  # raised before the command runs
        print("mgrs: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _run(argv: Sequence[str] | None) -> int:
    """:func:`main` but for a KeyboardInterrupt raised before the command runs."""
    try:
        args = build_parser().parse_args(argv)
    except UsageError as error:
        print(f"mgrs: error: {_one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as stop:  # --help, --version
        return stop.code if isinstance(stop.code, int) else 0
    args.quiet = getattr(args, "quiet", False)
    from . import handlers

    run = getattr(handlers, args.handler)
    with _logging(getattr(args, "verbose", 0), args.quiet), _warnings_as_lines():
        try:
            status = run(args)
            raise_if_signalled()  # a signal whose KeyboardInterrupt was lost on the way
            return status
        except KeyboardInterrupt:
            print("mgrs: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except Exception as error:
            if not _is_user_error(error):
                raise
            log.debug("traceback of the error below", exc_info=True)
            print(f"mgrs: error: {_one_line(error)}", file=sys.stderr)
            return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
