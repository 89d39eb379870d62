"""Point clouds on disk: PCD, PLY and NPY files read and written, for file sources
and recorded clouds."""
import os
import typing
from pathlib import Path

import numpy as np

from ramo_drake.config.errors import RamoInputError

# ---------------------------------------------------------------------------------------
# Files.

CLOUD_SUFFIXES = (".pcd", ".ply", ".npy")


def load_cloud_file(path: typing.Union[str, os.PathLike], where: str = "") -> np.ndarray:
    """The xyz points (3 x N) of a .pcd, .ply (open3d) or .npy (N x 3 or 3 x N) file.

    Missing, unreadable, wrong-shape, empty and NaN-only files are refused with a
    RamoInputError naming the file; non-finite points among good ones are dropped.
    """
    path = Path(path)
    label = f"{where}: " if where else ""
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise RamoInputError(f"{label}{path}: unknown point-cloud format '{suffix}'; "
                             f"expected one of {list(CLOUD_SUFFIXES)}")
    if not path.is_file():
        raise RamoInputError(f"{label}{path}: point-cloud file not found")
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise RamoInputError(f"{label}{path}: cannot read as .npy: {e}") from None
        if data.ndim != 2 or 3 not in data.shape or not np.issubdtype(data.dtype, np.number):
            raise RamoInputError(f"{label}{path}: expected an N x 3 array of xyz in m, got "
                                 f"shape {data.shape} of {data.dtype}")
        xyz = data.T if data.shape[1] == 3 else data
    else:
        import open3d as o3d
        cloud = o3d.io.read_point_cloud(str(path), format=suffix[1:], remove_nan_points=False,
                                        remove_infinite_points=False)
        xyz = np.asarray(cloud.points).T
        if xyz.size == 0:
            raise RamoInputError(f"{label}{path}: the point cloud is empty (no points could "
                                 f"be read as {suffix})")
    xyz = np.asarray(xyz, dtype=float).reshape(3, -1)
    if xyz.shape[1] == 0:
        raise RamoInputError(f"{label}{path}: the point cloud is empty")
    finite = np.all(np.isfinite(xyz), axis=0)
    if not finite.any():
        raise RamoInputError(f"{label}{path}: no finite points (all {xyz.shape[1]} are NaN or inf)")
    return xyz[:, finite]


def save_cloud_file(path: typing.Union[str, os.PathLike], xyz: np.ndarray,
                    overwrite: bool = False) -> Path:
    """Writes the 3 x N points as .pcd/.ply (open3d, binary) or .npy (N x 3), all or
    nothing (a temporary file renamed into place)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise RamoInputError(f"{path}: unknown point-cloud format '{suffix}'; "
                             f"expected one of {list(CLOUD_SUFFIXES)}")
    if path.exists() and not overwrite:
        raise RamoInputError(f"{path}: exists already; choose another name or remove it")
    if not path.parent.is_dir():
        raise RamoInputError(f"{path}: directory {path.parent} does not exist")
    xyz = np.asarray(xyz, dtype=float)
    if xyz.ndim != 2 or 3 not in xyz.shape:
        raise RamoInputError(f"{path}: expected points as a 3 x N or N x 3 array, got shape "
                             f"{xyz.shape}")
    if xyz.shape[0] != 3:
        xyz = xyz.T
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{suffix}")
    try:
        if suffix == ".npy":
            np.save(tmp, xyz.T)
        else:
            import open3d as o3d
            cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.T))
            if not o3d.io.write_point_cloud(str(tmp), cloud, write_ascii=False):
                raise RamoInputError(f"{path}: open3d could not write the cloud")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
