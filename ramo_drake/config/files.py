"""Writing files all or nothing, without losing what the user had."""

import os
import tempfile
import typing
from pathlib import Path

from ramo_drake.config.errors import RamoInputError


def write_file_atomically(path: typing.Union[str, os.PathLike],
                          write: typing.Callable[[typing.BinaryIO], None],
                          overwrite: bool = False) -> Path:
    """Writes a file through `write(binary_file)`: to a temporary file beside `path`,
    then renamed over it in one step.

    A reader never sees a half-written file and a failed write leaves the old one.
    An existing `path` is refused (RamoInputError) unless `overwrite`; a replaced
    file keeps its permissions, a new one gets the usual ones (umask).
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise RamoInputError(f"{path}: exists already; choose another name or remove it")
    if not path.parent.is_dir():
        raise RamoInputError(f"{path}: directory {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, path.stat().st_mode if path.exists() else 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomically(path: typing.Union[str, os.PathLike], text: str,
                          overwrite: bool = True) -> Path:
    """`write_file_atomically` for UTF-8 text; replaces by default (for outputs such as
    replays and diagrams that a run is expected to refresh)."""
    return write_file_atomically(path, lambda f: f.write(text.encode()), overwrite=overwrite)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
