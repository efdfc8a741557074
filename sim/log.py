"""The stub's flight log: truth and reported trajectories, modes, collisions and mission
progress per vehicle, written as one ``.npz`` file and read back with :func:`read_log`.

File layout (numpy ``.npz``; arrays sampled every ``log_every`` physics steps, 10 Hz default):

========================  ======================  ===============================================
key                       shape / dtype           meaning
========================  ======================  ===============================================
``t_s``                   (T,) float64            simulated time since boot
``system_id``             (N,) int32              system id of each column
``autopilot``             (N,) str                ``ardupilot`` / ``px4``
``truth_ned_m``           (T, N, 3) float32       true position, LOCAL_NED metres from home
``reported_ned_m``        (T, N, 3) float32       position as reported (truth + GPS error)
``yaw_rad``               (T, N) float32          true heading
``armed``                 (T, N) bool
``mode``                  (T, N) int16            index into ``mode_names``
``mode_names``            (M,) str
``landed_state``          (T, N) uint8            MAV_LANDED_STATE
``mission_seq``           (T, N) int16            current mission item
``events_json``           () str                  JSON list of events (below)
``summary_json``          () str                  JSON of :meth:`sim.swarm.Swarm.summary`
``scenario_json``         () str                  the scenario (``{}`` when none)
========================  ======================  ===============================================

Events are dicts with ``t_s``, ``system_id``, ``kind`` (``mode``, ``collision``,
``mission_current``, ``mission_reached``, ``text``, ``fault``: an injected fault such as
``gps_off``, ``crash``: ground contact without thrust, its speed, ``capture``: an image of the
vehicle's camera, :mod:`sim.camera`) and a kind-specific ``value``. A ``capture`` value holds
``index``, the true ``lat``/``lon``/``alt_m`` (AMSL) and ``rel_alt_m`` of the camera, ``poi``
(the scenario PoI indices the image shows) and ``footprint`` (its four ground corners as
``[lat, lon]``, or None when the horizon is in the image).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from mavswarm.errors import InputError

if TYPE_CHECKING:
    from mavswarm.scenario import Scenario
    from sim.camera_messages import Capture
    from sim.clock import SimClock
    from sim.physics import State
    from sim.vehicle import Vehicle
    from sim.world import CollisionEvent


class LogSource(Protocol):
    """What the recorder samples (:class:`sim.swarm.Swarm` is one)."""

    @property
    def n(self) -> int: ...

    @property
    def clock(self) -> SimClock: ...

    @property
    def state(self) -> State: ...

    @property
    def gps_err_m(self) -> npt.NDArray[np.float64]: ...

    @property
    def vehicles(self) -> Sequence[Vehicle]: ...

    @property
    def scenario(self) -> Scenario | None: ...

    def summary(self) -> dict[str, Any]: ...


@dataclass(frozen=True)
class SimLog:
    """A log read back from disk (see the module docstring for the fields)."""

    t_s: npt.NDArray[np.float64]
    system_id: npt.NDArray[np.int32]
    autopilot: tuple[str, ...]
    truth_ned_m: npt.NDArray[np.float32]
    reported_ned_m: npt.NDArray[np.float32]
    yaw_rad: npt.NDArray[np.float32]
    armed: npt.NDArray[np.bool_]
    mode: npt.NDArray[np.int16]
    mode_names: tuple[str, ...]
    landed_state: npt.NDArray[np.uint8]
    mission_seq: npt.NDArray[np.int16]
    events: tuple[dict[str, Any], ...]
    summary: dict[str, Any]
    scenario: dict[str, Any]

    def column(self, system_id: int) -> int:
        hits = np.nonzero(self.system_id == system_id)[0]
        if not len(hits):
            raise KeyError(system_id)
        return int(hits[0])

    def events_of(self, kind: str, system_id: int | None = None) -> list[dict[str, Any]]:
        return [
            e
            for e in self.events
            if e["kind"] == kind and (system_id is None or e["system_id"] == system_id)
        ]

    def modes_of(self, system_id: int) -> list[str]:
        """Mode names of one vehicle per sample."""
        col = self.column(system_id)
        return [self.mode_names[k] for k in self.mode[:, col]]


class LogRecorder:
    """Collects samples and events while the swarm runs; :meth:`save` writes the file."""

    def __init__(self, swarm: LogSource) -> None:
        self.sw = swarm
        self.t: list[float] = []
        self.truth: list[npt.NDArray[np.float32]] = []
        self.reported: list[npt.NDArray[np.float32]] = []
        self.yaw: list[npt.NDArray[np.float32]] = []
        self.armed: list[npt.NDArray[np.bool_]] = []
        self.mode: list[npt.NDArray[np.int16]] = []
        self.landed: list[npt.NDArray[np.uint8]] = []
        self.seq: list[npt.NDArray[np.int16]] = []
        self.mode_names: list[str] = []
        self._mode_index: dict[str, int] = {}
        self.events: list[dict[str, Any]] = []
        self._seen_texts = [0] * swarm.n
        self._seen_faults = [0] * swarm.n
        self._seen_modes = [0] * swarm.n

    def _mode_id(self, name: str) -> int:
        k = self._mode_index.get(name)
        if k is None:
            k = self._mode_index[name] = len(self.mode_names)
            self.mode_names.append(name)
        return k

    def sample(self) -> None:
        sw = self.sw
        st = sw.state
        self.t.append(sw.clock.now_s)
        self.truth.append(st.pos_ned_m.astype(np.float32))
        self.reported.append((st.pos_ned_m + sw.gps_err_m).astype(np.float32))
        self.yaw.append(st.yaw_rad.astype(np.float32))
        vs = sw.vehicles
        self.armed.append(np.array([v.armed for v in vs], dtype=bool))
        self.mode.append(np.array([self._mode_id(v.mode.name) for v in vs], dtype=np.int16))
        self.landed.append(np.array([v.landed_state for v in vs], dtype=np.uint8))
        self.seq.append(np.array([v.mission_seq for v in vs], dtype=np.int16))
        self._collect_vehicle_events()

    def _collect_vehicle_events(self) -> None:
        for i, v in enumerate(self.sw.vehicles):
            if len(v.mode_changes) > self._seen_modes[i]:
                for t, name in v.mode_changes[self._seen_modes[i] :]:
                    self.events.append(
                        {
                            "t_s": round(t, 3),
                            "system_id": v.system_id,
                            "kind": "mode",
                            "value": name,
                        }
                    )
                self._seen_modes[i] = len(v.mode_changes)
            if len(v.events) > self._seen_texts[i]:
                for t, text in v.events[self._seen_texts[i] :]:
                    self.events.append(
                        {
                            "t_s": round(t, 3),
                            "system_id": v.system_id,
                            "kind": "text",
                            "value": text,
                        }
                    )
                self._seen_texts[i] = len(v.events)
            if len(v.fault_events) > self._seen_faults[i]:
                for t, kind, value in v.fault_events[self._seen_faults[i] :]:
                    self.events.append(
                        {"t_s": round(t, 3), "system_id": v.system_id, "kind": kind, "value": value}
                    )
                self._seen_faults[i] = len(v.fault_events)

    def collision(self, ev: CollisionEvent) -> None:
        v = self.sw.vehicles[ev.vehicle]
        other = ev.other
        if other.startswith("vehicle "):
            other = f"vehicle {self.sw.vehicles[int(other.split()[1])].system_id}"
        self.events.append(
            {
                "t_s": round(ev.time_s, 3),
                "system_id": v.system_id,
                "kind": "collision",
                "value": other,
            }
        )

    def mission_current(self, v: Vehicle, seq: int) -> None:
        self.events.append(
            {
                "t_s": round(self.sw.clock.now_s, 3),
                "system_id": v.system_id,
                "kind": "mission_current",
                "value": int(seq),
            }
        )

    def mission_reached(self, v: Vehicle, seq: int) -> None:
        self.events.append(
            {
                "t_s": round(self.sw.clock.now_s, 3),
                "system_id": v.system_id,
                "kind": "mission_reached",
                "value": int(seq),
            }
        )

    def capture(self, v: Vehicle, c: Capture) -> None:
        """An image of vehicle ``v``'s camera (:class:`sim.camera_messages.Capture`)."""
        corners = None
        if c.footprint_ne_m is not None:
            ned = np.array([[n, e, 0.0] for n, e in c.footprint_ne_m])
            lat, lon, _ = v.geo.to_geodetic(ned)
            corners = [
                [round(float(a), 8), round(float(b), 8)] for a, b in zip(lat, lon, strict=True)
            ]
        p = c.pose
        value = {
            "index": c.index,
            "lat": round(p.lat_deg, 8),
            "lon": round(p.lon_deg, 8),
            "alt_m": round(p.alt_amsl_m, 3),
            "rel_alt_m": round(p.rel_alt_m, 3),
            "poi": list(c.pois),
            "footprint": corners,
        }
        self.events.append(
            {"t_s": round(c.t_s, 3), "system_id": v.system_id, "kind": "capture", "value": value}
        )

    def save(self, path: str | Path) -> None:
        self._collect_vehicle_events()
        sw = self.sw
        n = sw.n

        def stack(rows: list[Any], shape: tuple[int, ...], dtype: Any) -> Any:
            return np.stack(rows) if rows else np.zeros((0, *shape), dtype=dtype)

        scenario = sw.scenario.to_dict() if sw.scenario is not None else {}
        with open(path, "wb") as fh:
            np.savez_compressed(
                fh,
                t_s=np.array(self.t, dtype=np.float64),
                system_id=np.array([v.system_id for v in sw.vehicles], dtype=np.int32),
                autopilot=np.array([v.p.name for v in sw.vehicles]),
                truth_ned_m=stack(self.truth, (n, 3), np.float32),
                reported_ned_m=stack(self.reported, (n, 3), np.float32),
                yaw_rad=stack(self.yaw, (n,), np.float32),
                armed=stack(self.armed, (n,), bool),
                mode=stack(self.mode, (n,), np.int16),
                mode_names=np.array(self.mode_names or [""]),
                landed_state=stack(self.landed, (n,), np.uint8),
                mission_seq=stack(self.seq, (n,), np.int16),
                events_json=np.array(json.dumps(self.events)),
                summary_json=np.array(json.dumps(sw.summary())),
                scenario_json=np.array(json.dumps(scenario)),
            )


def read_log(path: str | Path) -> SimLog:
    """Read a log written by the stub (``--log PATH``). Raises :class:`InputError`."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            return SimLog(
                t_s=z["t_s"],
                system_id=z["system_id"],
                autopilot=tuple(str(a) for a in z["autopilot"]),
                truth_ned_m=z["truth_ned_m"],
                reported_ned_m=z["reported_ned_m"],
                yaw_rad=z["yaw_rad"],
                armed=z["armed"],
                mode=z["mode"],
                mode_names=tuple(str(m) for m in z["mode_names"]),
                landed_state=z["landed_state"],
                mission_seq=z["mission_seq"],
                events=tuple(json.loads(str(z["events_json"]))),
                summary=json.loads(str(z["summary_json"])),
                scenario=json.loads(str(z["scenario_json"])),
            )
    except OSError as exc:
        raise InputError(f"cannot read log: {exc}", source=str(p)) from exc
    except (KeyError, ValueError) as exc:
        raise InputError(f"not a mavswarm-sim log: {exc}", source=str(p)) from exc
