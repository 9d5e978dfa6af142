r"""The errors of the command line and their one-line texts."""
import json
import urllib.error
from typing import NoReturn


class CommandLineError(Exception):
    r"""A bad command line; :func:`~metatra_pyg.cli.main` prints it in one
    line and exits with code 2."""


def usage_error(message: str) -> NoReturn:
    r"""Ends the command with a one-line error on stderr and exit code 2
    (a bad command line), without a traceback (see
    :func:`~metatra_pyg.cli.main`)."""
    raise CommandLineError(message)


def error_message(error: BaseException) -> str:
    r"""The one-line text of an error: the message of a :obj:`KeyError`
    without the quotes of its repr, :obj:`<file>: <reason>` for an
    :class:`OSError` of a file, the line and column of a JSON error; the
    lines of a multi-line message joined."""
    if isinstance(error, KeyError) and len(error.args) == 1 and \
            isinstance(error.args[0], str):
        text = error.args[0]
    elif isinstance(error, json.JSONDecodeError):
        text = (f'not valid JSON at line {error.lineno}, column '
                f'{error.colno} ({error.msg})')
    elif isinstance(error, urllib.error.URLError):
        text = f'download failed ({error.reason})'
    elif isinstance(error, OSError) and error.filename is not None and \
            error.strerror:
        text = f'{error.filename}: {error.strerror}'
        if error.filename2 is not None:
            text += f' ({error.filename2})'
    else:
        text = str(error)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return ' '.join(lines) or type(error).__name__


#: Errors of bad data, printed by their message alone; any other error
#: also names its type.
DATA_ERRORS = (ValueError, KeyError, OSError, FloatingPointError)
