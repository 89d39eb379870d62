"""A motion model's file: NPZ of its arrays and labels, format_version 1, written
atomically (`write_model_file`) and read back checked (`read_model_file`)."""

import os
import typing
import zipfile
from pathlib import Path

import numpy as np

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.files import write_file_atomically

FORMAT_VERSION = 1
FIELDS = ("format_version", "kind", "resample_by", "n_demonstrations", "mean", "W",
          "noise_variance", "eigenvalues")


def write_model_file(path: typing.Union[str, os.PathLike],
                     arrays: typing.Mapping[str, np.ndarray], overwrite: bool) -> Path:
    """Writes `arrays` (every field but format_version) as the NPZ at `path`;
    refuses an existing file unless `overwrite`."""
    arrays = {"format_version": np.array(FORMAT_VERSION), **arrays}
    return write_file_atomically(path, lambda f: np.savez(f, **arrays), overwrite)


def read_model_file(path: typing.Union[str, os.PathLike]) -> typing.Dict[str, np.ndarray]:
    """The arrays of a model file written by `write_model_file`, their shapes and
    values checked; refuses anything else naming the file."""
    path = Path(path)
    if not path.is_file():
        raise RamoInputError(f"{path}: motion model file not found")
    try:
        with np.load(path, allow_pickle=False) as npz:
            a = {key: npz[key] for key in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise RamoInputError(f"{path}: not a readable motion model NPZ file ({e})") from None
    missing = [key for key in FIELDS if key not in a]
    if missing:
        raise RamoInputError(f"{path}: not a motion model: missing {', '.join(missing)}")
    if a["format_version"].shape != () or int(a["format_version"]) != FORMAT_VERSION:
        raise RamoInputError(
            f"{path}: motion model format_version {a['format_version']} is not supported "
            f"(this version reads {FORMAT_VERSION})")
    b, W, sigma2, eig = a["mean"], a["W"], a["noise_variance"], a["eigenvalues"]
    shapes_ok = (
        b.ndim == 1 and b.size % 3 == 0 and b.size >= 6
        and W.ndim == 2 and W.shape[0] == b.size and W.shape[1] >= 1
        and sigma2.shape == () and eig.ndim == 1 and eig.size >= W.shape[1]
        and all(x.dtype.kind == "f" for x in (b, W, sigma2, eig)))
    if not shapes_ok:
        raise RamoInputError(
            f"{path}: motion model arrays have wrong shapes or types (mean {b.shape}, "
            f"W {W.shape}, noise_variance {sigma2.shape}, eigenvalues {eig.shape})")
    if not (np.isfinite(b).all() and np.isfinite(W).all() and np.isfinite(eig).all()
            and float(sigma2) > 0):
        raise RamoInputError(f"{path}: motion model has non-finite values or "
                             "noise_variance <= 0")
    return a
