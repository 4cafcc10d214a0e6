"""Pinocchio model of the gaitkit skeleton: loading the URDF and the one place that creates data."""

from __future__ import annotations

import pinocchio as pin


def create_data(model: pin.Model) -> pin.Data:
    """Return fresh Pinocchio scratch data for ``model``.

    Every gaitkit module gets its ``pin.Data`` here, so that there is one place
    where data is created (and one place to change if that ever needs care).
    """
    return model.createData()
