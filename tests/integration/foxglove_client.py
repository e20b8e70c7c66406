"""A client of the Foxglove WebSocket protocol (foxglove.sdk.v1), written from the
protocol's text for the tests: JSON control messages, binary message data
(opcode 1: subscription id u32, log time u64, payload) and time (opcode 2: u64).
It decodes each payload with mcap-ros2-support from the schema the server
advertised, not with the project's codec."""

from __future__ import annotations

import json
import socket
import struct
import time
from collections import defaultdict
from collections.abc import Callable

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.exceptions import InvalidHandshake
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA, TIME = 1, 2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FoxgloveClient:
    def __init__(self, url: str, timeout_s: float, running: Callable[[], bool]):
        """Connect once the server listens (it starts with its node), within
        ``timeout_s``, while ``running()`` (its process) says it may still come."""
        end = time.monotonic() + timeout_s
        while True:
            try:
                self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=5).__enter__()
                break
            except (OSError, InvalidHandshake, TimeoutError):
                if time.monotonic() > end or not running():
                    raise AssertionError(
                        f"no Foxglove server on {url} within {timeout_s} s") from None
                time.sleep(0.1)
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic → advertised channel
        self.messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self.times_ns: list[int] = []
        self.statuses: list[dict] = []
        self.parameter_values: list[dict] = []  # every parameterValues, in order
        self._topic_of_subscription: dict[int, str] = {}
        self._decoders: dict[str, Callable] = {}

    def _take(self, timeout_s: float) -> None:
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return
        if isinstance(frame, bytes):
            if frame[0] == MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages[self._topic_of_subscription[sub]].append((log_time, frame[13:]))
            elif frame[0] == TIME:
                self.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
            return
        msg = json.loads(frame)
        op = msg["op"]
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            self.channels.update({c["topic"]: c for c in msg["channels"]})
        elif op == "status":
            self.statuses.append(msg)
        elif op == "parameterValues":
            self.parameter_values.append(msg)

    def until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            self._take(0.1)

    def send(self, **message) -> None:
        self.ws.send(json.dumps(message))

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for i, topic in enumerate(topics, start=1):
            self._topic_of_subscription[i] = topic
            subs.append({"id": i, "channelId": self.channels[topic]["id"]})
        self.send(op="subscribe", subscriptions=subs)

    def request_parameters(self, op: str, request_id: str, timeout_s: float, **fields) -> dict:
        """getParameters / setParameters; the parameterValues answering ``request_id``."""
        self.send(op=op, id=request_id, **fields)

        def answer():
            return next((m for m in self.parameter_values if m.get("id") == request_id), None)

        self.until(lambda: answer() is not None, timeout_s, f"the answer to {op} {request_id}")
        return {p["name"]: p.get("value") for p in answer()["parameters"]}

    def decode(self, topic: str, payload: bytes):
        if topic not in self._decoders:
            c = self.channels[topic]
            schema = Schema(id=c["id"], name=c["schemaName"], encoding=c["schemaEncoding"],
                            data=c["schema"].encode())
            self._decoders[topic] = DecoderFactory().decoder_for(c["encoding"], schema)
        return self._decoders[topic](payload)

    def close(self) -> None:
        self.ws.__exit__(None, None, None)
