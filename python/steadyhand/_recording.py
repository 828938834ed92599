"""Recordings read back as arrays: what a live node wrote (``record=`` on the nodes,
``--record`` on ``serve``/``device``), or any other steadyhand MCAP file.

:func:`steadyhand.read_mcap` returns a :class:`Trace` for a single user's simulation and a
:class:`Recording` for everything else; :func:`read_recording` always returns the
:class:`Recording`. The topics and their fields are those of the recording schema
(``crates/steadyhand-record/src/schema.rs``, ``steadyhand inspect --schema``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import _native
from ._native import Packet, decode_packet

if TYPE_CHECKING:
    import pandas
else:
    from ._optional import OptionalModule

    pandas = OptionalModule("pandas")

__all__ = ["Recording", "Topic", "read_recording"]


@dataclass(frozen=True)
class Topic(Mapping[str, NDArray[Any]]):
    """The messages of one JSON topic, one row per message in file order: ``log_time`` (int64
    ns) and one array per field, e.g. ``rec.device["x_m"]``, shape ``(rows, dof)`` for a
    vector field and ``(rows,)`` for a number or a counter (float64; NaN where a message
    lacked the field). A topic is a read-only mapping of field name → array."""

    name: str
    """The MCAP topic (``/device``, ``/loop``, ``/users/0/forces`` ...)."""
    log_time: NDArray[np.int64]
    """Log time of each row (ns): node time for a live recording, simulation time for a
    simulated one."""
    columns: dict[str, NDArray[Any]]
    """Field name → array."""

    def __getitem__(self, field: str) -> NDArray[Any]:
        try:
            return self.columns[field]
        except KeyError:
            raise KeyError(
                f"topic {self.name} has no field {field!r} (fields: {', '.join(self.columns)})"
            ) from None

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        return len(self.columns)

    @property
    def rows(self) -> int:
        """Messages on the topic."""
        return len(self.log_time)

    @property
    def t(self) -> NDArray[np.float64]:
        """The log time in seconds."""
        return self.log_time.astype(np.float64) * 1e-9

    def to_pandas(self) -> pandas.DataFrame:
        """The topic as a DataFrame indexed by log time (s); vector fields as ``name_0`` ...
        Needs pandas."""
        data: dict[str, NDArray[Any]] = {}
        for name, arr in self.columns.items():
            if arr.ndim == 1:
                data[name] = arr
            else:
                for i in range(arr.shape[1]):
                    data[f"{name}_{i}"] = arr[:, i]
        return pandas.DataFrame(data, index=pandas.Index(self.t, name="t"))

    def __repr__(self) -> str:
        return f"Topic({self.name!r}, rows={self.rows}, fields={list(self.columns)})"


class Recording:
    """A recording read back: the session metadata, each JSON topic as a :class:`Topic` of
    arrays, and the raw frames of the packet topics.

    A live node's recording has its half of the loop per tick (a device: ``/device``,
    ``/forces``; a VE: ``/ve``, ``/forces``), the loop timing on ``/loop`` (period error,
    work time per tick), the link, endpoint and emulator counters on ``/link`` (written
    periodically), the watchdog's state changes on ``/watchdog``, and every frame sent and
    received on ``/packets/tx`` and ``/packets/rx``."""

    def __init__(self, path: str, data: Mapping[str, Any]) -> None:
        self.path = path
        """The file read."""
        self.complete: bool = bool(data["complete"])
        """Whether the file was finished (False after a crash: what was read is kept)."""
        self.stopped_at: str | None = data["stopped_at"]
        """Why reading stopped before the end of the file, if it did."""
        self.session: dict[str, str] = dict(data["session"])
        """The session metadata: role (``device``, ``ve``, ``sim``), scenario, compensator,
        security, dof, dt ... (strings)."""
        self.dropped: int | None = data["dropped"]
        """Records the recorder had to drop (None if the file does not say)."""
        self.topics: dict[str, Topic] = {
            name: Topic(name, log_time, dict(columns))
            for name, (log_time, columns) in data["tables"].items()
        }
        """Every JSON topic, by name."""
        self._frames: dict[str, tuple[NDArray[np.int64], list[bytes]]] = dict(data["frames"])

    @property
    def role(self) -> str:
        """Who wrote it: ``"device"``, ``"ve"`` or ``"sim"`` (empty if the file does not say)."""
        return self.session.get("role", "")

    def topic(self, name: str) -> Topic:
        """The topic ``name``; KeyError naming the topics the file has."""
        try:
            return self.topics[name]
        except KeyError:
            raise KeyError(
                f"{self.path} has no messages on {name} (topics: {', '.join(self.topics)})"
            ) from None

    @property
    def device(self) -> Topic:
        """``/device``: t, x_m, v_m, x_h, v_h per tick (a device's recording)."""
        return self.topic("/device")

    @property
    def ve(self) -> Topic:
        """``/ve``: t, x_mr, v_mr, x_e, v_e per active tick (a VE's recording)."""
        return self.topic("/ve")

    @property
    def forces(self) -> Topic:
        """``/forces``: the forces this node knows (a device: f_e_recv, force, gain; a VE: f_e)."""
        return self.topic("/forces")

    @property
    def loop(self) -> Topic:
        """``/loop``: the loop's timing, one row per tick."""
        return self.topic("/loop")

    @property
    def link(self) -> Topic:
        """``/link``: the link, endpoint and emulator counters, one row per report."""
        return self.topic("/link")

    def frames(self, topic: str = "/packets/rx") -> list[bytes]:
        """The raw frames of ``/packets/rx`` (received) or ``/packets/tx`` (sent), exactly as
        they crossed the link."""
        return list(self._frame_topic(topic)[1])

    def frame_times(self, topic: str = "/packets/rx") -> NDArray[np.int64]:
        """The log time (ns) of each frame of :meth:`frames`."""
        return self._frame_topic(topic)[0]

    def packets(self, topic: str = "/packets/rx") -> list[Packet]:
        """:meth:`frames` decoded (:func:`steadyhand.decode_packet`; the recording's dof)."""
        dof = int(self.session["dof"]) if "dof" in self.session else None
        return [decode_packet(f, dof) for f in self.frames(topic)]

    def _frame_topic(self, topic: str) -> tuple[NDArray[np.int64], list[bytes]]:
        if topic not in self._frames:
            have = ", ".join(self._frames) or "none"
            raise KeyError(f"{self.path} has no frames on {topic} (packet topics: {have})")
        return self._frames[topic]

    def __repr__(self) -> str:
        rows = ", ".join(f"{n}: {t.rows}" for n, t in self.topics.items())
        return f"Recording({self.path!r}, role={self.role!r}, {rows})"


def _read(path: str | os.PathLike[str]) -> tuple[str, dict[str, Any]]:
    p = os.fspath(path)
    return p, _native.read_recording(p)


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Reads any steadyhand recording as a :class:`Recording` (topics as arrays). Raises
    ``OSError`` if the file cannot be read and :class:`steadyhand.Error` if it is not MCAP."""
    return Recording(*_read(path))
