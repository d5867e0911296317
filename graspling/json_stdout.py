"""``--json`` means JSON alone on stdout: what C libraries write to file descriptor 1 goes to stderr.

PyBullet's C code prints (``argv[0]=`` when it connects, ``b3Warning[…]`` when a URDF lacks inertia)
with printf, straight to file descriptor 1: past ``sys.stdout``, so ``contextlib.redirect_stdout`` does
not catch it. :func:`json_alone_on_stdout` points file descriptor 1 at stderr for the whole command and
gives Python's ``sys.stdout`` a private copy of the real stdout, so what the command prints is all that
reaches it. It is done once, around the command, rather than around PyBullet's connect and loadURDF
calls in icub-sim's world: the command is where it is known that stdout is for JSON, and this way any C
library's output, at any call, is caught, not only the calls known to print today. A service run as
such (``graspling run icub-sim``) keeps its chatter in its own log.

It also watches what is written, so the command can end in ``{"error": {"code": …, "message": …}}`` when
it failed without printing anything (an argparse usage error, a ``SystemExit("…")``, a
:class:`CommandFailed`): stdout parses as JSON either way.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
from collections.abc import Iterator
from typing import Any, TextIO, cast

from graspling.shared.errors import error_document


class CommandFailed(Exception):
    """A tool verb's failure, said once: its line on stderr and, under ``--json``, :meth:`as_json` on stdout.

    ``code`` is a short word a script can test (``unknown_key``, ``no_router``, ``no_answer``, ``timeout``,
    ``bad_request``, ``usage``, or a service's own error code); ``exit_code`` is the verb's, as the README
    states it (bus verbs: 1 no answer or nothing received, 2 an error reply, a usage error, no bus).
    ``details`` go into the JSON beside the code and message.
    """

    def __init__(self, code: str, message: str, exit_code: int = 1, **details: Any) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.exit_code = exit_code
        self.details = details

    def as_json(self) -> dict[str, Any]:
        """``{"error": {"code": …, "message": …, **details}}``."""
        return error_document(self.code, self.message, **self.details)


class _Watched:
    """A text stream that passes everything on and remembers whether, and what last, was written."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.written = False
        self.last_line = ""

    def write(self, text: str) -> int:
        if text.strip():
            self.written = True
            self.last_line = text.strip().splitlines()[-1]
        return self._stream.write(text)

    def __getattr__(self, name: str) -> Any:  # flush, fileno, encoding, isatty, …: the stream's own
        return getattr(self._stream, name)


class JsonOutput:
    """What a command wrote while :func:`json_alone_on_stdout` was in force."""

    def __init__(self, stdout: _Watched, stderr: _Watched) -> None:
        self._stdout, self._stderr = stdout, stderr

    @property
    def printed(self) -> bool:
        """Whether anything but whitespace went to stdout."""
        return self._stdout.written

    @property
    def last_error_line(self) -> str:
        """The last line written to ``sys.stderr`` (argparse's "error: …", a ``SystemExit`` message)."""
        return self._stderr.last_line


def _flush_c_stdio() -> None:
    """fflush(NULL): printf's buffer goes out now, to wherever file descriptor 1 points now.

    Into a pipe or a file, C's stdout is block-buffered: PyBullet's lines could otherwise sit in the buffer
    until the process exits, long after file descriptor 1 points at the real stdout again.
    """
    # no C library to ask (not a POSIX system): nothing is buffered there to lose
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def json_alone_on_stdout() -> Iterator[JsonOutput]:
    """While inside, Python's ``print`` reaches the real stdout and file descriptor 1 is stderr."""
    sys.stdout.flush()
    _flush_c_stdio()
    try:
        real_stdout = os.dup(1)
    except OSError:  # no stdout at all: nothing can land on it
        real_stdout = -1
    original_stdout, original_stderr = sys.stdout, sys.stderr
    python_stdout: TextIO = original_stdout
    if real_stdout >= 0:
        os.dup2(2, 1)
        if _is_descriptor_1(original_stdout):
            # the usual case; a sys.stdout that is not descriptor 1 (a test's capture) keeps its place
            python_stdout = io.TextIOWrapper(
                io.FileIO(real_stdout, "w", closefd=False),
                encoding=original_stdout.encoding,
                errors=original_stdout.errors,
                line_buffering=bool(original_stdout.line_buffering),
            )
    watched_stdout, watched_stderr = _Watched(python_stdout), _Watched(original_stderr)
    sys.stdout, sys.stderr = cast(TextIO, watched_stdout), cast(TextIO, watched_stderr)
    try:
        yield JsonOutput(watched_stdout, watched_stderr)
    finally:
        sys.stdout, sys.stderr = original_stdout, original_stderr
        python_stdout.flush()
        if python_stdout is not original_stdout:
            python_stdout.close()  # its FileIO leaves the descriptor open (closefd=False); closed below
        if real_stdout >= 0:
            _flush_c_stdio()  # the C side's last lines, to stderr still
            os.dup2(real_stdout, 1)
            os.close(real_stdout)


def _is_descriptor_1(stream: TextIO) -> bool:
    try:
        return stream.fileno() == 1
    except (OSError, ValueError, io.UnsupportedOperation):
        return False
