"""The ``granmod`` console script: signals handled from the first instant, then the app.

While the commands are imported, SIGINT or SIGTERM end the process with one line (nothing has
been written yet). Afterwards SIGINT raises KeyboardInterrupt and SIGTERM ``errors.Terminated``,
which the commands turn into one line and exit code 130 or 143, the pipeline first saying in
which stage and at which step it stopped. A signal that arrives while Python runs a finaliser
or a callback from C (both swallow exceptions) is sent again, and is remembered: it still ends
the process with 130 / 143 and a line.
SIGXFSZ (a file-size limit) is ignored, so that a write past the limit fails with an error the
commands report, instead of killing the process.
"""

import sys

# Before anything else: a KeyboardInterrupt that reaches the top ends with one line, no
# traceback (the window before the handlers below are installed).
sys.excepthook = (lambda kind, value, tb: (sys.stderr.write("error: interrupted\n"), sys.exit(130))
                  if issubclass(kind, KeyboardInterrupt) else sys.__excepthook__(kind, value, tb))

import os  # noqa: E402
import signal  # noqa: E402

_received: list[int] = []


def _interrupted_at_start(signum, frame):
    sys.stderr.write("error: interrupted while starting; nothing was written\n")
    sys.stderr.flush()
    os._exit(143 if signum == signal.SIGTERM else 130)


def _interrupt(signum, frame):
    _received.append(signum)
    raise KeyboardInterrupt()


def _terminate(signum, frame):
    from ..errors import Terminated

    _received.append(signum)
    raise Terminated()


def _handle_signals():
    """SIGINT and SIGTERM as exceptions from now on."""
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _terminate)
    sys.unraisablehook = _unraisable


def _unraisable(info):
    """An exception that Python cannot raise where it happened. One of ours, from a signal taken
    inside a callback from C (numba's compiler, via llvmlite) or a finaliser, is raised again a
    millisecond later, from a timer, once Python code runs outside it (raised at once, it would
    be swallowed again); anything else as before."""
    import threading

    from ..errors import Terminated

    ours = isinstance(info.exc_value, (KeyboardInterrupt, Terminated))
    if not ours or threading.current_thread() is not threading.main_thread():
        sys.__unraisablehook__(info)
        return
    term = isinstance(info.exc_value, Terminated)
    again = _terminate if term else _interrupt
    signum = signal.SIGTERM if term else signal.SIGINT
    signal.signal(signal.SIGALRM, lambda _signum, frame: again(signum, frame))
    signal.setitimer(signal.ITIMER_REAL, 0.001)


def main():
    signal.signal(signal.SIGINT, _interrupted_at_start)
    signal.signal(signal.SIGTERM, _interrupted_at_start)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    from .main import _build

    app = _build()
    _handle_signals()
    try:
        app(standalone_mode=True)
    except SystemExit as exc:
        if _received and exc.code in (0, None):
            _late(_received[0])
        raise
    if _received:
        _late(_received[0])


def _late(signum: int):
    """A signal swallowed by a finaliser after the command's work was done."""
    sys.stderr.write("error: interrupted as the command finished; what it wrote is complete\n")
    sys.exit(143 if signum == signal.SIGTERM else 130)


if __name__ == "__main__":
    main()
