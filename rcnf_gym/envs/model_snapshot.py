"""Undoing model edits: a copy of the MuJoCo model fields anomalies (or users) may change.

Every robot env takes a :class:`ModelSnapshot` when it is built and restores it at reset, so an
edit (a slippage's zero friction, a user's mass change) never outlives its episode, whatever
wrapper made it and whether or not that wrapper was closed.
"""

from __future__ import annotations

import numpy as np

# Model fields an anomaly (or a user) may edit; a fast reset restores them from a snapshot.
EDITABLE_MODEL_FIELDS = (
    "geom_friction",
    "geom_priority",
    "geom_solref",
    "geom_solimp",
    "geom_condim",
    "geom_margin",
    "geom_gap",
    "geom_rgba",
    "body_mass",
    "body_inertia",
    "dof_damping",
    "dof_frictionloss",
    "dof_armature",
    "jnt_range",
    "jnt_stiffness",
    "qpos_spring",
    "actuator_gainprm",
    "actuator_biasprm",
    "opt.gravity",
)


class ModelSnapshot:
    """A copy of the editable model fields, so a fast reset can undo any edit."""

    def __init__(self, model) -> None:
        self.model = model
        self.values = {name: np.copy(_field(model, name)) for name in EDITABLE_MODEL_FIELDS}

    def restore(self) -> None:
        for name, value in self.values.items():
            np.copyto(_field(self.model, name), value)

    def changed_fields(self) -> list[str]:
        """Names of the fields that differ from the snapshot (for tests and debugging)."""
        return [n for n, v in self.values.items() if not np.array_equal(_field(self.model, n), v)]


def _field(model, name: str) -> np.ndarray:
    obj = model
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj
