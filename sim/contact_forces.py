"""The world's measured force on the robot's contact geoms (soles and hands)."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np


class ContactForces:
    """Measured force of the world on each contact geom, world frame, in [N].

    Both lookups are cached per physics state (``data.time``): the summary's hand forces,
    a hand's force feedback and the recorder ask at the same instant.

    Args:
        model: The MuJoCo model.
        data: Its data, read at each call.
        geoms: Names of the contact geoms (the soles and the hands).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData,
                 geoms: Sequence[str]) -> None:
        self._model, self._data = model, data
        self._names = {model.geom(g).id: g for g in geoms}
        #: Per geom id: whether it is one of ``geoms``.
        self.mask = np.zeros(model.ngeom, dtype=bool)
        self.mask[list(self._names)] = True
        self._forces: dict[str, np.ndarray] | None = None
        self._forces_time = -1.0
        self._geom_force: dict[str, tuple[float, np.ndarray]] = {}  # on()'s cache
        self._geom_selection: dict[str, tuple[dict[int, str], np.ndarray]] = {}  # its masks

    def all(self) -> dict[str, np.ndarray]:
        """Every contact geom's force; the arrays returned are shared: do not modify."""
        if self._forces_time == self._data.time and self._forces is not None:
            return self._forces
        self._forces = self.compute_all()
        self._forces_time = float(self._data.time)
        return self._forces

    def on(self, geom: str) -> np.ndarray:
        """One contact geom's force: :meth:`all`'s sum over that geom's contacts only."""
        if self._forces_time == self._data.time and self._forces is not None:
            return self._forces[geom]
        cached = self._geom_force.get(geom)
        if cached is not None and cached[0] == self._data.time:
            return cached[1]
        selection = self._geom_selection.get(geom)
        if selection is None:
            gid = self._model.geom(geom).id
            mask = np.zeros(self._model.ngeom, dtype=bool)
            mask[gid] = True
            selection = self._geom_selection[geom] = ({gid: geom}, mask)
        force = self._forces_on(*selection)[geom]
        self._geom_force[geom] = (float(self._data.time), force)
        return force

    def compute_all(self) -> dict[str, np.ndarray]:
        """Every contact geom's force, computed now (no cache)."""
        return self._forces_on(self._names, self.mask)

    def touching(self) -> bool:
        """Whether a contact geom touches anything (MuJoCo contacts)."""
        return self._data.ncon > 0 and bool(self.mask[self._data.contact.geom].any())

    def _forces_on(self, names: dict[int, str], mask: np.ndarray) -> dict[str, np.ndarray]:
        """The world's force on each geom of ``names`` (id -> name), in [N].

        Summed in contact order over the contacts that ``mask`` (per geom id) selects.
        """
        out = {name: np.zeros(3) for name in names.values()}
        data = self._data
        if data.ncon == 0:
            return out
        contacts = data.contact
        pairs, frames = contacts.geom, contacts.frame  # (ncon, 2), (ncon, 9)
        wrench = np.zeros(6)
        for i in np.flatnonzero(mask[pairs].any(axis=1)):
            g1, g2 = int(pairs[i, 0]), int(pairs[i, 1])
            mujoco.mj_contactForce(self._model, data, int(i), wrench)
            force = frames[i].reshape(3, 3).T @ wrench[:3]  # on geom2 from geom1, world
            if g2 in names:
                out[names[g2]] += force
            if g1 in names:
                out[names[g1]] -= force
        return out
