"""A Foxglove WebSocket server (foxglove-sdk) that streams a run's own log channels live.

The sink taps the run's ``RunLogWriter`` (``add_tap``): every message written to the log is
also sent, with the same topic, the same protobuf schema (the FileDescriptorSet that
mcap-protobuf embeds in the log) and the same log time, so Foxglove shows the live run as it
shows the finished MCAP, and the layout in docs/ fits both. The channels are advertised when
the sink opens, before the first step, so a client can subscribe (``wait``) before the run
starts. The robot's geometry is sent once per run; a client that subscribes later gets it
again at the next step.
"""

from __future__ import annotations

import threading

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap_protobuf.schema import build_file_descriptor_set

from torobo_sim.errors import UserError
from torobo_sim.logs import schema

HOST = "127.0.0.1"  # local only
DEFAULT_PORT = 8765
SUBPROTOCOL = "foxglove.sdk.v1"  # the WebSocket subprotocol foxglove-sdk 0.30 speaks
# The log's channels and their message types (advertised up front; others as they appear).
LOG_CHANNELS = {
    schema.STEP_TOPIC: schema.StepRecord, schema.STATES_TOPIC: schema.LatentStates,
    schema.TF_TOPIC: FrameTransforms, schema.ROBOT_SCENE_TOPIC: SceneUpdate,
    schema.HUMAN_FORCE_TOPIC: SceneUpdate, schema.JOINTS_TOPIC: JointStates,
}
LATCHED = (schema.ROBOT_SCENE_TOPIC,)  # sent once per run: sent again to late subscribers


def _listener(on_subscribe):
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client, channel):
            on_subscribe(channel.topic)

    return Listener()


class FoxgloveSink:
    """Serve the run on ws://127.0.0.1:PORT from ``open`` on (``port=0``: any free port, see
    ``.port``).

    ``wait``: seconds to wait, when the sink opens, for a client to subscribe to the step
    channel before the loop starts (None: do not wait)."""

    def __init__(self, port: int = DEFAULT_PORT, wait: float | None = None, announce=None):
        import foxglove

        if not 0 <= int(port) <= 65535:
            raise UserError(f"Foxglove port {port}: expected 0..65535")
        self.requested_port, self.wait, self.announce = int(port), wait, announce
        self._subscribed = threading.Event()
        self._resend = threading.Event()
        self._channels, self._latched = {}, {}
        self._context = foxglove.Context()
        self.server = None

    def _start(self) -> None:
        """Start the server and advertise the log's channels."""
        import foxglove

        try:
            self.server = foxglove.start_server(name="torobo_sim", host=HOST, port=self.requested_port,
                                                context=self._context, server_listener=_listener(self._on_subscribe))
        except Exception as e:  # noqa: BLE001 - port taken, no permission: one line
            raise UserError(f"Foxglove port {self.requested_port}: cannot serve on {HOST}: {e}") from None
        for topic, cls in LOG_CHANNELS.items():
            self._channel(topic, cls)

    @property
    def port(self) -> int:
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def _on_subscribe(self, topic: str) -> None:  # called on the server's thread
        if topic == schema.STEP_TOPIC:
            self._subscribed.set()
        if topic in LATCHED:
            self._resend.set()

    def _channel(self, topic: str, cls):
        import foxglove

        if topic not in self._channels:
            fds = build_file_descriptor_set(cls).SerializeToString()
            self._channels[topic] = foxglove.Channel(
                topic, schema=foxglove.Schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf", data=fds),
                message_encoding="protobuf", context=self._context)
        return self._channels[topic]

    def _tap(self, topic: str, message, log_time: int) -> None:
        data = message.SerializeToString()
        self._channel(topic, type(message)).log(data, log_time=log_time)
        if topic in LATCHED:
            self._latched[topic] = (data, log_time)

    # --- the sink interface ---------------------------------------------------------------
    def open(self, writer, metadata: dict, geometry: list[dict]) -> None:
        self._start()
        writer.add_tap(self._tap)
        if self.announce:
            self.announce(f"foxglove live: serving {self.url} (Foxglove: Open connection > Foxglove WebSocket)"
                          + (f"; waiting up to {self.wait:g} s for a client" if self.wait is not None else ""))
        if self.wait is not None and not self._subscribed.wait(self.wait):
            raise UserError(f"no Foxglove client subscribed to {schema.STEP_TOPIC} on {self.url} "
                            f"within {self.wait:g} s")

    def step(self, frame) -> None:
        if self._resend.is_set():
            self._resend.clear()
            for topic, (data, log_time) in self._latched.items():
                self._channels[topic].log(data, log_time=log_time)

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
