"""The 2-link arm's workspace map (``steadyhand workspace``): a scenario with an ``[arm]`` run
from every pose of a grid, each run judged against its zero-delay reference. The method is in
``docs/ARCHITECTURE.md``, "A nonlinear device"."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _args, _native
from ._scenario import CompensatorName, Scenario
from ._sim import _scenario_arg

if TYPE_CHECKING:
    import matplotlib.figure

__all__ = ["PoseOutcome", "WorkspaceMap", "workspace_map"]

PoseOutcome = Literal["stable", "limit-cycle", "divergent", "no-contact", "out-of-reach"]
"""What became of the run from one pose: its verdict, or why there is none."""

_SYMBOLS: dict[str, str] = {
    "stable": "#",
    "limit-cycle": "~",
    "divergent": "!",
    "no-contact": "-",
    "out-of-reach": " ",
}


@dataclass(frozen=True)
class WorkspaceMap:
    """Verdicts over the arm's workspace: rows are reaches, columns angles."""

    scenario: str
    """Scenario name."""
    compensator: str
    """The compensator of every run."""
    model: tuple[float, float]
    """The constant model M̂ (kg), B̂ (N·s/m) MMSP used everywhere."""
    reaches: NDArray[np.float64]
    """The handle's distance from the base of each row (m)."""
    angles: NDArray[np.float64]
    """Its angle about the base of each column (rad)."""
    outcome: NDArray[np.str_]
    """Shape (reaches, angles): ``stable``, ``limit-cycle``, ``divergent``, ``no-contact`` or
    ``out-of-reach``."""
    chatter: NDArray[np.float64]
    """Chatter of each judged run (N), NaN elsewhere."""
    force_multiple: NDArray[np.float64]
    """Peak force over the reference's of each judged run, NaN elsewhere."""
    apparent_mass: NDArray[np.float64]
    """Shape (reaches, angles, 2): the smallest and largest apparent mass at each pose (kg), NaN
    out of reach."""

    @classmethod
    def _from_json(cls, text: str) -> WorkspaceMap:
        data: dict[str, Any] = json.loads(text)
        rows, cols = len(data["reaches"]), len(data["angles"])
        outcome = np.empty((rows, cols), dtype=object)
        chatter = np.full((rows, cols), np.nan)
        multiple = np.full((rows, cols), np.nan)
        mass = np.full((rows, cols, 2), np.nan)
        for i, cell in enumerate(data["cells"]):
            r, a = divmod(i, cols)
            if cell["outcome"] == "judged":
                judgement = cell["judgement"]
                outcome[r, a] = judgement["verdict"]
                chatter[r, a] = judgement["chatter"]
                multiple[r, a] = judgement["force_multiple"]
            else:
                outcome[r, a] = cell["outcome"]
            if cell["apparent_mass"] is not None:
                mass[r, a] = cell["apparent_mass"]
        return cls(
            scenario=data["scenario"],
            compensator=data["compensator"],
            model=(float(data["model"][0]), float(data["model"][1])),
            reaches=np.asarray(data["reaches"], dtype=np.float64),
            angles=np.asarray(data["angles"], dtype=np.float64),
            outcome=outcome.astype(str),
            chatter=chatter,
            force_multiple=multiple,
            apparent_mass=mass,
        )

    def share(self, outcome: PoseOutcome = "stable") -> float:
        """The share of the poses in contact (judged) whose verdict is ``outcome``."""
        judged = np.isin(self.outcome, ["stable", "limit-cycle", "divergent"])
        total = int(judged.sum())
        return float((self.outcome == outcome).sum()) / total if total else 0.0

    def __str__(self) -> str:
        lines = [
            f"scenario {self.scenario} · {self.compensator} · constant model M̂ = "
            f"{self.model[0]} kg, B̂ = {self.model[1]} N s/m",
            "'#' stable, '~' limit cycle, '!' divergent, '-' no contact, ' ' out of reach",
        ]
        for r in reversed(range(len(self.reaches))):
            row = "".join(_SYMBOLS[o] for o in self.outcome[r])
            lines.append(f"   {self.reaches[r]:.3f}  {row}")
        return "\n".join(lines)

    def plot(self) -> matplotlib.figure.Figure:
        """The map over the workspace, top view: one marker per pose, coloured by verdict, and
        the largest apparent mass at each pose as shading (:func:`steadyhand.plot.workspace`)."""
        from . import plot

        return plot.workspace(self)


def workspace_map(
    scenario: Scenario | str = "arm2",
    *,
    reaches: ArrayLike | None = None,
    angles: ArrayLike | None = None,
    compensator: CompensatorName = "mmsp",
) -> WorkspaceMap:
    """Runs ``scenario`` (it needs an ``[arm]``; default the preset ``arm2``) from the home pose
    at every (reach, angle) of the grid — ``reaches`` in m (default 0.12 … 0.39 m, 10 rows),
    ``angles`` in **radians** (default −90° … 90°, 9 columns) — with ``compensator``, and judges
    each run against its zero-delay reference (the core runs it, with the GIL released).

    Raises :class:`steadyhand.Error` for a scenario without an arm or an empty or too large
    grid."""
    s = _scenario_arg(scenario)
    compensator = _args.compensator("compensator", compensator)
    r = np.linspace(0.12, 0.39, 10) if reaches is None else np.asarray(reaches, dtype=np.float64)
    a = (
        np.radians(np.linspace(-90.0, 90.0, 9))
        if angles is None
        else np.asarray(angles, dtype=np.float64)
    )
    text = _native.workspace_map(s._to_data(), compensator, r.ravel().tolist(), a.ravel().tolist())
    return WorkspaceMap._from_json(text)
