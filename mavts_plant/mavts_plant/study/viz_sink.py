"""Foxglove output of the scene and the plots: a live WebSocket server and MCAP files (ROS-free).

Channels (one ``foxglove.Context`` per sink set, so a server and an MCAP writer on the same
context get the same messages and nothing else):

* ``/mavts/viz/scene``: ``foxglove.SceneUpdate`` (protobuf), frame ``world`` (z up, see
  :mod:`mavts_plant.study.scene`), at most ``SCENE_RATE_HZ`` from the offline simulator (the
  HIL ``viz`` node has rates of its own);
* ``/mavts/viz/<plot>`` for each name of :data:`mavts_plant.study.viz_plots.PLOT_NAMES`: JSON,
  at most ``PLOT_RATE_HZ`` from the offline simulator.

Rates are enforced by :class:`RateGate` on the data's own time (simulated time or the HIL
stamp). The server keeps at most ``BACKLOG_MESSAGES`` outgoing messages per client and drops
the oldest when a client does not read, so a slow or stalled client costs bounded memory and
never blocks the caller. A client that does not speak Foxglove's protocol is refused by the
server's handshake (HTTP 400) and the run goes on. Messages are only built while a sink listens.
"""
from __future__ import annotations

import errno
import socket
from typing import Any, Iterable

from mavts_plant.study.scene import VIEW_FRAME, Entity
from mavts_plant.study.viz_plots import PLOT_NAMES

SCENE_TOPIC = "/mavts/viz/scene"
PLOT_TOPIC_PREFIX = "/mavts/viz/"
SCENE_RATE_HZ = 25.0
PLOT_RATE_HZ = 50.0
BACKLOG_MESSAGES = 64
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
PACKAGE = "foxglove-sdk"


class VizUnavailable(RuntimeError):
    """The live view or MCAP output cannot start (package missing, port taken)."""


def import_foxglove() -> Any:
    """The ``foxglove`` module, or VizUnavailable naming the package to install."""
    try:
        import foxglove
        import foxglove.messages  # noqa: F401 - the schemas used below
    except ImportError as error:
        raise VizUnavailable(f"the live view needs the Python package {PACKAGE} (import foxglove): {error}") from error
    return foxglove


class RateGate:
    """Lets a sample through at most ``rate_hz`` on average, by the sample's own time [s].

    Deadline-based: after a pass at t the next is due at t_due + 1/rate (re-synchronised when
    the source fell behind), so 100 Hz samples give exactly 25 Hz for a 25 Hz gate.
    """

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz = {rate_hz} must be > 0")
        self.period_s = 1.0 / rate_hz
        self._due: float | None = None

    def ready(self, t_s: float) -> bool:
        tolerance = 1e-6 * self.period_s
        if self._due is not None and t_s < self._due - tolerance:
            return False
        self._due = t_s + self.period_s if self._due is None or t_s - self._due > self.period_s \
            else self._due + self.period_s
        return True


def check_port_free(host: str, port: int, flag: str = "--viz-port") -> None:
    """VizUnavailable naming the port and ``flag`` when ``host:port`` cannot be bound."""
    if not 0 <= int(port) <= 65535:
        raise VizUnavailable(f"{flag} {port} must be in [0, 65535]")
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        probe.bind((host, int(port)))
    except OSError as error:
        reason = "is in use" if error.errno == errno.EADDRINUSE else f"cannot be bound ({error.strerror})"
        raise VizUnavailable(f"{flag} {port}: port {port} on {host} {reason}; choose another with {flag} P") from error
    finally:
        probe.close()


class FoxgloveSink:
    """The scene and plot channels on one ``foxglove.Context``; sinks attach with :meth:`serve`/:meth:`record`."""

    def __init__(self) -> None:
        fg = import_foxglove()
        from foxglove.channels import SceneUpdateChannel
        self._fg = fg
        self.context = fg.Context()
        self.scene_channel = SceneUpdateChannel(SCENE_TOPIC, context=self.context)
        self.plot_channels = {name: fg.Channel(PLOT_TOPIC_PREFIX + name, message_encoding="json", context=self.context)
                              for name in PLOT_NAMES}
        self.server: Any = None
        self.writer: Any = None

    def serve(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, flag: str = "--viz-port") -> int:
        """Start the WebSocket server; the bound port. VizUnavailable names the port and ``flag``."""
        check_port_free(host, port, flag)
        try:
            self.server = self._fg.start_server(name="mavts", host=host, port=int(port), context=self.context,
                                                message_backlog_size=BACKLOG_MESSAGES)
        except RuntimeError as error:
            raise VizUnavailable(f"{flag} {port}: the server cannot start on {host}:{port}: {error}") from error
        return int(self.server.port)

    def record(self, path: str) -> None:
        """Write every message of the channels into the MCAP file ``path`` (replaced if it exists)."""
        self.writer = self._fg.open_mcap(str(path), allow_overwrite=True, context=self.context)

    def listening(self) -> bool:
        """Whether any sink takes messages (a server with a subscriber, or a file)."""
        return self.writer is not None or self.scene_channel.has_sinks() or \
            any(c.has_sinks() for c in self.plot_channels.values())

    def log_scene(self, entities: Iterable[Entity], stamp_ns: int, log_time_ns: int) -> None:
        """The scene stamped ``stamp_ns`` (the load sample's time, exact: epoch times do not fit a float's ns)."""
        self.scene_channel.log(scene_update(self._fg.messages, entities, stamp_ns), log_time=log_time_ns)

    def log_plot(self, name: str, values: dict[str, Any], log_time_ns: int) -> None:
        self.plot_channels[name].log(values, log_time=log_time_ns)

    def close(self) -> None:
        """Finish the MCAP file and stop the server (each at most once)."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        if self.server is not None:
            self.server.stop()
            self.server = None


def scene_update(messages: Any, entities: Iterable[Entity], stamp_ns: int) -> Any:
    """A ``foxglove.messages.SceneUpdate`` of ``entities`` stamped ``stamp_ns`` [ns]."""
    m = messages
    stamp = m.Timestamp(int(stamp_ns) // 1_000_000_000, int(stamp_ns) % 1_000_000_000)
    out = []
    for entity in entities:
        kinds: dict[str, list[Any]] = {"cube": [], "sphere": [], "arrow": [], "lines": []}
        for s in entity.shapes:
            pose = m.Pose(position=m.Vector3(x=s.position_m[0], y=s.position_m[1], z=s.position_m[2]),
                          orientation=m.Quaternion(w=s.orientation_wxyz[0], x=s.orientation_wxyz[1],
                                                   y=s.orientation_wxyz[2], z=s.orientation_wxyz[3]))
            color = m.Color(r=s.color[0], g=s.color[1], b=s.color[2], a=s.color[3])
            size = m.Vector3(x=s.size_m[0], y=s.size_m[1], z=s.size_m[2])
            if s.kind == "cube":
                kinds["cube"].append(m.CubePrimitive(pose=pose, size=size, color=color))
            elif s.kind == "sphere":
                kinds["sphere"].append(m.SpherePrimitive(pose=pose, size=size, color=color))
            elif s.kind == "arrow":
                kinds["arrow"].append(m.ArrowPrimitive(pose=pose, shaft_length=0.8 * s.size_m[0],
                                                       shaft_diameter=s.size_m[1], head_length=0.2 * s.size_m[0],
                                                       head_diameter=s.size_m[2], color=color))
            else:
                kinds["lines"].append(m.LinePrimitive(
                    type=m.LinePrimitiveLineType.LineList, pose=pose, thickness=s.size_m[0],
                    points=[m.Point3(x=p[0], y=p[1], z=p[2]) for p in s.points_m], color=color,
                    colors=[m.Color(r=c[0], g=c[1], b=c[2], a=c[3]) for c in s.colors]))
        out.append(m.SceneEntity(timestamp=stamp, frame_id=VIEW_FRAME, id=entity.id, cubes=kinds["cube"],
                                 spheres=kinds["sphere"], arrows=kinds["arrow"], lines=kinds["lines"]))
    return m.SceneUpdate(entities=out)
