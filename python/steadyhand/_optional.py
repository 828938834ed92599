"""Optional dependencies (pandas, matplotlib) bound under their own names without importing
them with steadyhand.

The package's annotations name them in full (``-> pandas.DataFrame``,
``-> matplotlib.figure.Figure``). A type checker imports the real modules (under
``TYPE_CHECKING``); at run time each module binds an :class:`OptionalModule` instead, so that
``typing.get_type_hints`` (and so ``help``, Sphinx, pydantic ...) resolves those annotations
to the real classes, importing the library only then, while ``import steadyhand`` stays as
fast without them as with them.
"""

from __future__ import annotations

import importlib
from typing import Any


class OptionalModule:
    """A module imported on first attribute access: ``OptionalModule("matplotlib").figure``
    is the real ``matplotlib.figure`` (a submodule is imported when the package has no such
    attribute). A library that is not installed raises ``ModuleNotFoundError`` naming it."""

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attr: str) -> Any:
        if attr.startswith("__"):
            raise AttributeError(attr)
        module = importlib.import_module(self._name)
        try:
            return getattr(module, attr)
        except AttributeError:
            return importlib.import_module(f"{self._name}.{attr}")

    def __repr__(self) -> str:
        return f"<optional module {self._name!r}, imported on first use>"
