"""live: the graph's topics and its nodes' parameters in Foxglove (docs/live.md).

It speaks the Foxglove WebSocket protocol.

Every topic of the contract is served as ROS serves it: CDR bytes, untouched, with the
``ros2msg`` schema built from the installed ``.msg`` files as the bags' schemas are,
under its fully qualified name. So the Foxglove app decodes them as it decodes
``foxglove_bridge``'s, and the shipped layout works with either server. The
parameters of ``parameter_nodes`` go through their own parameter services: a value
set in Foxglove meets the node's validation, and a refused one comes back as an error
status with the reason ``ros2 param set`` prints.
"""

from __future__ import annotations

import threading
import time

import foxglove
from diagnostic_msgs.msg import DiagnosticArray
from foxglove.websocket import Capability, ChannelView, Client
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_parameter_events,
)

from ballplate_bag.bag_schema import message_class, message_definition
from ballplate_common import cdr
from ballplate_common import node_common as nc
from ballplate_common.topics import CONTRACT_TYPES
from ballplate_live import live_params

SPECS = (
    nc.ParamSpec("port", 8765, "WebSocket port; 0 = any free port (the log says which)",
                 0, 65535, read_only=True),
    nc.ParamSpec("address", "127.0.0.1",
                 "address to listen on; 0.0.0.0 serves every interface", read_only=True),
    nc.ParamSpec("parameter_nodes", ["controller", "reference"],
                 "nodes whose parameters Foxglove reads and sets (relative names are in "
                 "this node's namespace)", read_only=True),
    nc.ParamSpec("service_timeout_s", 2.0,
                 "how long a parameter request from Foxglove waits for its node (wall s)",
                 0.1, 30.0),
)
# A viewer must never hold the loop back: best effort matches the graph's reliable
# writers without acknowledging anything, and 10 samples absorb a stalled callback.
VIEW_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
SERVER_NAME = "ballplate"


class ServiceTimeoutError(RuntimeError):
    """A node's parameter service did not answer in time."""


class NodeParameters:
    """One node's parameter services, called from the WebSocket server's thread while
    the executor spins in the main one (which completes the futures)."""

    def __init__(self, node: Node, target: str, timeout_s: float):
        self.target = target
        self.timeout_s = timeout_s
        self._list = node.create_client(ListParameters, f"{target}/list_parameters")
        self._get = node.create_client(GetParameters, f"{target}/get_parameters")
        self._set = node.create_client(SetParameters, f"{target}/set_parameters")
        self.types: dict[str, int] = {}  # parameter → ROS type, from the last get

    def _call(self, client, request):
        if not client.service_is_ready():
            raise ServiceTimeoutError(f"{client.srv_name} is not available")
        end = time.monotonic() + self.timeout_s
        # Sent twice at most: right after discovery a service can take a request
        # before its reply writer has matched this client, and lose the reply. Every
        # request here is idempotent.
        for wait_s in (self.timeout_s / 2, self.timeout_s / 2):
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f, done=done: done.set())
            if done.wait(max(0.0, min(wait_s, end - time.monotonic()))):
                return future.result()
            client.remove_pending_request(future)
        raise ServiceTimeoutError(
            f"{client.srv_name} did not answer within {self.timeout_s:g} s")

    def names(self) -> list[str]:
        return list(self._call(self._list, ListParameters.Request()).result.names)

    def get(self, names: list[str]) -> list[foxglove.Parameter]:
        values = self._call(self._get, GetParameters.Request(names=names)).values
        out = []
        for name, value in zip(names, values, strict=True):
            self.types[name] = value.type
            p = live_params.to_foxglove(live_params.foxglove_name(self.target, name),
                                        value.type, parameter_value_to_python(value))
            if p is not None:
                out.append(p)
        return out

    def set(self, name: str, value) -> str | None:
        """Set one parameter; None when accepted, else the node's reason."""
        if name not in self.types:
            self.get([name])
        python = live_params.coerce(self.types[name], value)
        request = SetParameters.Request(parameters=[RosParameter(name, value=python)
                                                    .to_parameter_msg()])
        result = self._call(self._set, request).results[0]
        return None if result.successful else result.reason


class ParameterListener:
    """The server's callbacks (foxglove.websocket.ServerListener): parameters through
    their nodes, and the counts the diagnostics report."""

    def __init__(self, nodes: dict[str, NodeParameters], report) -> None:
        self.nodes = nodes
        self._report = report  # (message, level) → an error status to every client
        self.subscribed_parameters: set[str] = set()
        self.subscriptions = 0
        self.accepted = self.refused = 0

    # ------------------------------------------------------------- parameters
    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        wanted: dict[str, list[str]] = {}
        for name in param_names:
            try:
                node, parameter = live_params.split_name(name)
            except ValueError:
                continue
            if node in self.nodes:
                wanted.setdefault(node, []).append(parameter)
        out = []
        for node, params in (wanted if param_names else {n: None for n in self.nodes}).items():
            try:
                out += self.nodes[node].get(params if params is not None
                                            else self.nodes[node].names())
            except ServiceTimeoutError as exc:
                self._report(f"{node}: {exc}", foxglove.StatusLevel.Warning)
        return out

    def on_set_parameters(self, client: Client, parameters: list[foxglove.Parameter],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        out = []
        for p in parameters:
            try:
                node, name = live_params.split_name(p.name)
                if node not in self.nodes:
                    raise ValueError(f"{node} is not one of the parameter_nodes "
                                     f"({', '.join(self.nodes)})")
                reason = self.nodes[node].set(name, p.get_value())
                out += self.nodes[node].get([name])
            except (ValueError, ServiceTimeoutError) as exc:
                reason = str(exc)
            if reason is None:
                self.accepted += 1
            else:
                self.refused += 1
                self._report(f"Setting parameter {p.name} failed: {reason}",
                             foxglove.StatusLevel.Error)
        return out

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        self.subscribed_parameters.update(param_names)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        self.subscribed_parameters.difference_update(param_names)

    # ------------------------------------------------------------- channels
    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscriptions += 1

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscriptions -= 1

    # What this server does not offer (no client publishing, services or playback).
    def on_client_advertise(self, client, channel) -> None:
        return None

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        return None

    def on_message_data(self, client, client_channel_id, data) -> None:
        return None

    def on_connection_graph_subscribe(self) -> None:
        return None

    def on_connection_graph_unsubscribe(self) -> None:
        return None

    def on_playback_control_request(self, request) -> None:
        return None


class LiveNode(Node):
    """The contract's topics and ``parameter_nodes``' parameters on a Foxglove server."""

    def __init__(self, **node_options) -> None:
        super().__init__("live", **node_options)
        values = nc.declare(self, SPECS)
        self._forwarded = 0
        ns = self.get_namespace().rstrip("/")
        targets = [n if n.startswith("/") else f"{ns}/{n}" for n in values["parameter_nodes"]]
        self._listener = ParameterListener(
            {t: NodeParameters(self, t, values["service_timeout_s"]) for t in targets},
            self._status)
        # Every channel exists before the server does, so a client is told of them all
        # as it connects. Made after the server started, the last one was refused
        # ("Unknown channel ID") to a client that subscribed as soon as it was
        # advertised, as the app does, in 1 of 40 starts; made first, in none of 80.
        self._channels = [self._serve(name, type_name)
                          for name, type_name in CONTRACT_TYPES.items()]
        self._server = self._start_server(values["address"], values["port"])
        self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event,
                                 qos_profile_parameter_events)
        self._diag = self.create_publisher(DiagnosticArray, nc.DIAGNOSTICS, nc.DIAGNOSTICS_QOS)
        self.create_timer(1.0, self._on_diagnostics)
        self.url = f"ws://{values['address']}:{self._server.port}"
        self.get_logger().info(
            f"serving {len(self._channels)} topics and the parameters of "
            f"{', '.join(targets)} on {self.url}; in Foxglove: Open connection → "
            f"Foxglove WebSocket → {self.url}, then import the layout "
            "share/ballplate_live/layouts/ballplate.json")

    def _start_server(self, address: str, port: int):
        try:
            return foxglove.start_server(
                name=SERVER_NAME, host=address, port=port,
                capabilities=[Capability.Parameters, Capability.Time],
                server_listener=self._listener, supported_encodings=["cdr"])
        except Exception as exc:  # the SDK raises its own error types for a bad address
            raise nc.StartRefusedError(
                f"cannot serve on {address}:{port}: {' '.join(str(exc).split())}") from None

    def _serve(self, name: str, type_name: str) -> foxglove.Channel:
        topic = self.resolve_topic_name(name)
        channel = foxglove.Channel(topic, message_encoding="cdr", schema=foxglove.Schema(
            name=type_name, encoding="ros2msg", data=message_definition(type_name).encode()))
        on_data = self._on_clock if topic == nc.CLOCK else self._forward
        self.create_subscription(message_class(type_name), topic,
                                 lambda data, c=channel: on_data(c, data), VIEW_QOS, raw=True)
        return channel

    def _forward(self, channel: foxglove.Channel, data: bytes) -> None:
        channel.log(data, log_time=self.get_clock().now().nanoseconds)
        self._forwarded += 1

    def _on_clock(self, channel: foxglove.Channel, data: bytes) -> None:
        # The app's clock follows the graph's: sim time in lockstep.
        self._server.broadcast_time(cdr.read_clock(data))
        self._forward(channel, data)

    def _status(self, message: str, level) -> None:
        self.get_logger().warning(message)
        self._server.publish_status(message, level)

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        """A change made elsewhere (``ros2 param set``, another client) reaches the
        clients that watch the parameter."""
        node = self._listener.nodes.get(event.node)
        if node is None:
            return
        changed = []
        for p in [*event.new_parameters, *event.changed_parameters]:
            name = live_params.foxglove_name(event.node, p.name)
            if name in self._listener.subscribed_parameters:
                node.types[p.name] = p.value.type
                changed.append(live_params.to_foxglove(
                    name, p.value.type, parameter_value_to_python(p.value)))
        if changed := [p for p in changed if p is not None]:
            self._server.publish_parameter_values(changed)

    def _on_diagnostics(self) -> None:
        listener = self._listener
        nc.publish_diagnostics(self, self._diag, [nc.diagnostic_status(
            self, "live view", 0, f"serving {self.url}",
            {"subscriptions": listener.subscriptions, "forwarded_messages": self._forwarded,
             "parameter_sets_accepted": listener.accepted,
             "parameter_sets_refused": listener.refused})])

    def destroy_node(self) -> None:
        self._server.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return nc.run(LiveNode, args, executor="single", specs=SPECS)


if __name__ == "__main__":
    raise SystemExit(main())
