"""The error raised for bad trajectory input."""
from typing import Optional


class TrackFormatError(ValueError):
    r"""Bad trajectory input, located as precisely as the reader knows.

    Args:
        message (str): What is wrong.
        path (str, optional): The file the problem is in.
        line (int, optional): The 1-based line number in :obj:`path`.
    """
    def __init__(self, message: str, path: Optional[str] = None,
                 line: Optional[int] = None) -> None:
        self.message = message
        self.path = path
        self.line = line
        where = ''
        if path is not None:
            where = f'{path}:{line}: ' if line is not None else f'{path}: '
        super().__init__(where + message)
