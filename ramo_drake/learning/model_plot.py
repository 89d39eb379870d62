"""Picture of a learned motion model, as the paper's Fig. 2.

For each latent component j: the mean trajectory and the trajectories at chi_j = +-0.5
and +-1 (the other components 0), in 3-D with the bin and the box as wireframes, and
next to it x, y, z against s. It shows what each component varies -- e.g. for the
depart model, how the start moves away from the wall it begins at.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ramo_drake.config.files import write_file_atomically
from ramo_drake.learning.motion_model import MotionModel
from ramo_drake.learning.synthetic_demos import DemoGeometry

SIGMA_LEVELS = (-1.0, -0.5, 0.5, 1.0)
_LEVEL_COLORS = {-1.0: "tab:blue", -0.5: "lightsteelblue", 0.5: "lightsalmon", 1.0: "tab:red"}
_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


def _box_edges(floor_center: tuple[float, float, float], size: tuple[float, float, float]) -> np.ndarray:
    """(12, 2, 3) edges of the box standing on `floor_center` with extent `size`."""
    c = np.asarray(floor_center) + [0.0, 0.0, 0.5 * size[2]]
    corners = c + 0.5 * np.asarray(size) * np.array(
        [[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float
    )
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in pairs])


def plot_motion_model(
    model: MotionModel,
    path: str | os.PathLike,
    geometry: DemoGeometry | None = None,
    overwrite: bool = False,
    title: str | None = None,
) -> Path:
    """Writes a PNG of the model's components (Fig. 2 style); returns its path.

    `geometry` (default: the shipped cell) gives the bin and box to draw. An existing
    file is refused (RamoInputError) unless `overwrite`.
    """
    geometry = DemoGeometry() if geometry is None else geometry
    s = np.linspace(0.0, 1.0, 200)
    k = model.n_components
    mean = model.mean(s)
    fig = plt.figure(figsize=(11, 3.8 * k + 0.5))
    grid = fig.add_gridspec(k, 2, width_ratios=(1.4, 1.0))
    for j in range(k):
        ax3d = fig.add_subplot(grid[j, 0], projection="3d")
        ax_s = fig.add_subplot(grid[j, 1])
        for edges, color in (
            (_box_edges(geometry.bin_floor_center, geometry.bin_interior_size), "firebrick"),
            (_box_edges(geometry.box_floor_center, geometry.box_interior_size), "peru"),
        ):
            for a, b in edges:
                ax3d.plot(*zip(a, b), color=color, lw=0.8)
        for level in SIGMA_LEVELS:
            chi = np.zeros(k)
            chi[j] = level
            f = model.evaluate(s, chi)
            ax3d.plot(*f.T, color=_LEVEL_COLORS[level], lw=1.2, label=f"chi_{j} = {level:+g}")
            for axis in range(3):
                ax_s.plot(s, f[:, axis], color=_AXIS_COLORS[axis], lw=0.8,
                          ls="--" if abs(level) == 1.0 else ":")
        ax3d.plot(*mean.T, color="black", lw=2.0, label="mean")
        ax3d.scatter(*mean[[0, -1]].T, color="black", s=12)
        for axis, name in enumerate("xyz"):
            ax_s.plot(s, mean[:, axis], color=_AXIS_COLORS[axis], lw=1.8, label=name)
        ax3d.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]",
                 title=f"component {j}: {100 * model.explained_variance_ratio[j]:.1f}% of variance")
        ax3d.set_box_aspect((np.ptp(ax3d.get_xlim()), np.ptp(ax3d.get_ylim()), np.ptp(ax3d.get_zlim())))
        ax3d.view_init(elev=30, azim=-25)
        ax_s.set(xlabel="s", ylabel="position [m]",
                 title="x, y, z: mean (solid), chi = ±0.5 (dotted), ±1 (dashed)")
        ax_s.grid(alpha=0.3)
        if j == 0:
            ax3d.legend(fontsize=7, loc="upper left", bbox_to_anchor=(-0.15, 1.0))
            ax_s.legend(fontsize=8)
    fig.suptitle(title or f"{model.kind or 'motion'} model: {k} components, "
                 f"{model.n_demonstrations} demonstrations, sigma = {1000 * np.sqrt(model.noise_variance):.1f} mm")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.4 / fig.get_figheight()))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return write_file_atomically(path, lambda f: f.write(buffer.getvalue()), overwrite)
