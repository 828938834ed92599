"""Writes the paper's figures as PNG files: ``python -m steadyhand.figures OUTDIR``.

Files: ``fig4.png``, ``fig5-tau1.png``, ``fig5-tau2.png``, ``fig5-both.png``, ``fig6.png``
(all with the MMSP compensator), ``compare.png`` (preset fig4 without compensation and with
MMSP), ``shared-push.png`` (two users pushing one box in a rigid world: a top view of the
box's path and each user's force), and beyond the paper ``hand-contact.png`` (an impedance
hand on the wall: plain MMSP, wave variables and operator-aware MMSP), ``hand-estimate.png``
(the online hand estimate converging) and ``arm2-workspace.png`` (the 2-link arm's verdicts
over its workspace). Uses matplotlib's Agg backend, so no display is needed. At the default
100 dpi the single-trace figures are 800 × 600 pixels, ``compare.png``, ``shared-push.png``
and ``hand-contact.png`` 1100 × 600."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import matplotlib.figure
else:
    from ._optional import OptionalModule

    matplotlib = OptionalModule("matplotlib")

__all__ = ["FIGURES", "main", "write_figures"]


def _figures() -> list[tuple[str, Callable[[], matplotlib.figure.Figure]]]:
    from . import plot

    return [
        ("fig4", plot.figure4),
        ("fig5-tau1", lambda: plot.figure5("tau1")),
        ("fig5-tau2", lambda: plot.figure5("tau2")),
        ("fig5-both", lambda: plot.figure5("both")),
        ("fig6", plot.figure6),
        ("compare", lambda: plot.compare("fig4", ["none", "mmsp"])),
        ("shared-push", plot.shared),
        ("hand-contact", plot.hand_contact),
        ("hand-estimate", plot.hand_estimate),
        ("arm2-workspace", plot.workspace),
    ]


FIGURES: tuple[str, ...] = (
    "fig4",
    "fig5-tau1",
    "fig5-tau2",
    "fig5-both",
    "fig6",
    "compare",
    "shared-push",
    "hand-contact",
    "hand-estimate",
    "arm2-workspace",
)
"""The file names (without ``.png``) :func:`write_figures` writes, in order."""


def write_figures(outdir: str | Path, *, dpi: float = 100.0) -> list[Path]:
    """Renders every figure of :data:`FIGURES` with the Agg backend into ``outdir`` (created if
    needed) and returns the paths written."""
    try:
        import matplotlib
    except ImportError as e:
        raise ImportError(
            "steadyhand.figures needs matplotlib: pip install 'steadyhand[plot]'"
        ) from e
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, make in _figures():
        fig = make()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=dpi, format="png")
        plt.close(fig)
        written.append(path)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m steadyhand.figures",
        description="Simulate the paper's scenarios and write their figures as PNG files.",
    )
    parser.add_argument("outdir", type=Path, help="folder to write the PNG files into")
    parser.add_argument("--dpi", type=float, default=100.0, help="resolution (default 100)")
    args = parser.parse_args(argv)
    try:
        paths = write_figures(args.outdir, dpi=args.dpi)
    except (ImportError, OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
