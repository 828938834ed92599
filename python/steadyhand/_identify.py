"""Identification of the device model (M̂, B̂) MMSP's copies integrate: :func:`identify`
drives a scenario's simulated device with a known force, or fits a :class:`Trace` (a
simulation, or a single-user recording read with :func:`read_mcap`). The method is in
``docs/ARCHITECTURE.md``, "Identification"."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import _native
from ._scenario import Scenario
from ._scenario_types import Model
from ._sim import Trace, _scenario_arg

__all__ = ["ExcitationKind", "Identification", "identify"]

ExcitationKind = Literal["multisine", "chirp"]


@dataclass(frozen=True)
class Identification:
    """The identified model and how well the data determine it."""

    mass: float
    """M̂ (kg)."""
    friction: float
    """B̂ (N·s/m)."""
    mass_interval: float
    """Half-width of M̂'s 95 % interval (kg)."""
    friction_interval: float
    """Half-width of B̂'s 95 % interval (N·s/m)."""
    residual_rms: float
    """RMS of the fit's one-step velocity error (m/s)."""
    samples: int
    """Steps the fit used (summed over axes)."""
    toml: str
    """The ``[model]`` table of a scenario, the intervals as a comment."""

    @property
    def model(self) -> Model:
        """The identified model, ready for ``scenario.model = ...``."""
        return Model(self.mass, max(self.friction, 0.0))


def identify(
    source: Scenario | str | Trace = "fig4",
    *,
    excitation: ExcitationKind = "multisine",
    amplitude: float = 1.0,
    f_min: float = 0.5,
    f_max: float = 20.0,
    duration: float = 5.0,
    max_force: float = 20.0,
    position_noise: float = 0.0,
    velocity_noise: float = 0.0,
    seed: int = 1,
) -> Identification:
    """Identifies a device's mass and friction.

    With a :class:`Scenario` or a preset name, drives that scenario's simulated device (nobody
    holding it) with a ``multisine`` or ``chirp`` force of at most ``amplitude`` N per axis
    (held to ``max_force``) between ``f_min`` and ``f_max`` Hz for ``duration`` s, its
    readings optionally noisy (``position_noise`` m, ``velocity_noise`` m/s, seeded), and fits
    what it measured. With a :class:`Trace`, fits the device's velocity under the force it
    felt, ``F_h − α F_e(t − τ2)`` (the excitation arguments are then unused).

    Raises :class:`steadyhand.Error` for an invalid excitation or data that fit no passive
    mass-damper.
    """
    if isinstance(source, Trace):
        u = np.asarray(source.f_h, dtype=np.float64) - np.asarray(source.f_e_recv, dtype=np.float64)
        v = np.asarray(source.v_m, dtype=np.float64)
        found = _native.identify_fit(source.dt, source.dof, v.ravel().tolist(), u.ravel().tolist())
    else:
        scenario = _scenario_arg(source)
        found = _native.identify_device(
            scenario._to_data(),
            excitation,
            amplitude,
            f_min,
            f_max,
            duration,
            max_force,
            position_noise,
            velocity_noise,
            seed,
        )
    return Identification(**found)
