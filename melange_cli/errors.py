"""The one exception type science and I/O code raise for user-facing problems."""

from __future__ import annotations

from pathlib import Path


class MelangeError(Exception):
    """A problem with the user's input, reported as one line naming the file (if any).

    Parameters
    ----------
    message : str
        What is wrong, in plain words.
    path : str or Path, optional
        The file the problem is in; it is put in front of the message.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


def first_line(exc: BaseException) -> str:
    """The first line of an error, or of its GDAL cause when rasterio only points to it."""
    text = str(exc).strip()
    if "previous exception" in text and exc.__cause__ is not None:
        text = str(exc.__cause__).strip()
    return text.splitlines()[0] if text else type(exc).__name__
