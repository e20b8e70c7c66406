"""A node whose constructor refuses its parameters is destroyed by ``run_nodes``
before rclpy shuts down, not left to the interpreter's exit."""

from __future__ import annotations

import signal
from typing import ClassVar

import pytest
from rclpy.node import Node

from ballplate_common import node_common as nc


class _Refusing(Node):
    """Gets as far as a publisher, then refuses its parameters, as a node does; its
    own destroy_node uses what its constructor never got to make."""

    made: ClassVar[list[Node]] = []

    def __init__(self) -> None:
        super().__init__("refusing")
        _Refusing.made.append(self)
        self.create_publisher(nc.PointStamped, "refusing/out", 10)
        raise nc.ConfigError("gain: must be > 0 (got -1)")
        self.server = object()  # never reached

    def destroy_node(self):
        del self.server  # AttributeError on a half-built node
        super().destroy_node()


@pytest.fixture
def own_signal_handlers():
    """run_nodes's teardown ignores SIGINT and SIGTERM (a process about to exit): the
    test worker gets its own back."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


def test_a_node_that_refuses_its_parameters_exits_2_and_is_destroyed(capsys,
                                                                      own_signal_handlers):
    # The single-threaded executor: the EventsExecutor wants a real stderr to enable
    # faulthandler on, which pytest's capture is not.
    ok = nc.run_nodes([("first", lambda: Node("first")), ("refusing", _Refusing)], [],
                      executor="single")
    assert ok == 2
    assert "refusing: invalid parameters: gain: must be > 0 (got -1)" in capsys.readouterr().err
    (node,) = _Refusing.made
    with pytest.raises(Exception, match="destruction was requested"):
        node.get_name()
