"""A simulation that goes wrong ends with what was seen, not with a traceback.

`PlantGuard` is the simulator's monitor (`Simulator.set_monitor`): after every step
it checks the plant's state, and on the first non-finite value, free body outside the
cell's bounds or body faster than a physical bound it stops the simulator and keeps a
`Divergence` (time, body, what). Its `advance_to` turns that, or Drake's own error about a
non-finite pose that may come first, into `SimulationDiverged`, which every command
that simulates reports in one line with exit code `EXIT_DIVERGED`.
"""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, EventStatus

from ramo_drake.config.scenario import DivergenceConfig, LoadedScenario

# The exit code of a command whose simulation diverged (0 is success, 2 a user's mistake).
EXIT_DIVERGED = 3


@dc.dataclass(frozen=True)
class Divergence:
    """The first sign that the plant's simulation left physics."""

    time: float
    # The body it was seen on ("" when the state as a whole is not finite).
    body: str
    what: str

    def message(self) -> str:
        where = f"{self.body}: " if self.body else ""
        return f"the simulation diverged at t = {self.time:.3f} s: {where}{self.what}"


class SimulationDiverged(RuntimeError):
    """Raised by `advance_to` when the plant's simulation diverged."""

    def __init__(self, divergence: Divergence):
        super().__init__(divergence.message())
        self.divergence = divergence


class PlantGuard:
    """Checks the plant after every simulator step (install with `install`).

    The free bodies (the items) must stay within the cell's bounds: within
    `config.cell_margin` of the floor slab's sides, above `config.min_z`, below
    `config.max_z`; and every body below `config.max_speed` and
    `config.max_angular_speed`. The arm's state must be finite, like all of it.
    """

    def __init__(self, loaded: LoadedScenario, scene):
        config: DivergenceConfig = loaded.scenario.divergence
        self._config = config
        self._plant = scene.plant
        plant = scene.plant
        self._names = list(scene.objects)
        bodies = [scene.objects[name] for name in self._names]
        # Indices into [q; v] of each floating body's p_WB, w_WB and v_WB (its q is
        # [quaternion, p_WB], its v is [w_WB, v_WB]).
        nq, xyz = plant.num_positions(), np.arange(3)
        self._p = np.array([b.floating_positions_start() + 4 + xyz for b in bodies],
                           dtype=int).reshape(-1, 3)
        self._w = np.array([nq + b.floating_velocities_start_in_v() + xyz for b in bodies],
                           dtype=int).reshape(-1, 3)
        self._v = self._w + 3
        half = np.asarray(loaded.scenario.workcell.floor_size, dtype=float) / 2
        self._xy_bound = half + config.cell_margin
        self.divergence: typing.Optional[Divergence] = None
        # Called with the root context after every step that did not diverge (e.g. to
        # log contacts at every plant step).
        self.after_step: typing.List[typing.Callable[[Context], None]] = []

    def install(self, simulator: Simulator) -> None:
        """Makes this guard the simulator's monitor."""
        plant = self._plant

        def monitor(root_context: Context):
            if self.divergence is None:
                self.divergence = self.check(plant.GetMyContextFromRoot(root_context))
            if self.divergence is not None:
                return EventStatus.ReachedTermination(plant, self.divergence.message())
            for observer in self.after_step:
                observer(root_context)
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)

    def advance_to(self, simulator: Simulator, t: float) -> None:
        """`simulator.AdvanceTo(t)`, raising SimulationDiverged if this guard stopped it,
        or if Drake refused a non-finite value before the guard saw it."""
        try:
            simulator.AdvanceTo(t)
        except RuntimeError as e:
            if self.divergence is None and "non-finite" not in str(e):
                raise
            if self.divergence is None:
                context = self._plant.GetMyContextFromRoot(simulator.get_context())
                self.divergence = self.check(context) or Divergence(
                    context.get_time(), "", str(e).split(". ")[0])
        if self.divergence is not None:
            raise SimulationDiverged(self.divergence)

    def check(self, plant_context: Context) -> typing.Optional[Divergence]:
        """The divergence seen in the plant's state now, or None."""
        x = self._plant.GetPositionsAndVelocities(plant_context)
        t = plant_context.get_time()
        c = self._config
        if not np.all(np.isfinite(x)):
            for i, name in enumerate(self._names):
                indices = np.concatenate([self._p[i], self._w[i], self._v[i]])
                if not np.all(np.isfinite(x[indices])):
                    return Divergence(t, name, "its state is not finite (NaN or infinity)")
            return Divergence(t, "", "the plant's state is not finite (NaN or infinity)")
        if not self._names:
            return None
        p, w, v = x[self._p], x[self._w], x[self._v]
        speed, spin = np.linalg.norm(v, axis=1), np.linalg.norm(w, axis=1)
        outside = ((np.abs(p[:, :2]) > self._xy_bound).any(axis=1)
                   | (p[:, 2] < c.min_z) | (p[:, 2] > c.max_z))
        for i, name in enumerate(self._names):
            if outside[i]:
                return Divergence(t, name, f"left the cell's bounds at p_WO = "
                                           f"{np.round(p[i], 3).tolist()} m")
            if speed[i] > c.max_speed:
                return Divergence(t, name, f"moves at {speed[i]:.3g} m/s, above the bound of "
                                           f"{c.max_speed:g} m/s")
            if spin[i] > c.max_angular_speed:
                return Divergence(t, name, f"spins at {spin[i]:.3g} rad/s, above the bound of "
                                           f"{c.max_angular_speed:g} rad/s")
        return None
