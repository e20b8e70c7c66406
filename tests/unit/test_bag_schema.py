"""What a bag says about a topic (ballplate_bag.bag_schema): type hashes, QoS as
metadata.yaml holds it in every version, and the schema text's limits and errors."""

from __future__ import annotations

import pytest
import yaml

from ballplate_bag import bag_schema
from ballplate_bag.bag_schema import INFINITE_NS, DefinitionNotFoundError, Qos

# The RIHS01 hash of geometry_msgs/msg/PointStamped in Jazzy: what `ros2 bag info
# --verbose` and rosbag2's metadata.yaml give for it.
POINT_STAMPED_HASH = "RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897"


def test_type_hash_is_the_installed_one_in_both_spellings():
    assert bag_schema.type_hash("geometry_msgs/msg/PointStamped") == POINT_STAMPED_HASH
    assert bag_schema.type_hash("geometry_msgs/PointStamped") == POINT_STAMPED_HASH
    assert bag_schema.type_hash("std_msgs/msg/Header") != POINT_STAMPED_HASH
    assert bag_schema.type_hash("std_msgs/msg/NoSuchType") == ""  # no .json: no hash


# ------------------------------------------------------------------------- QoS

def test_a_profile_of_integers_reads_every_policy():
    """Metadata before version 9 holds rmw's enum values; each policy its own."""
    q = bag_schema.qos_from_dict({
        "history": 2, "depth": 7, "reliability": 1, "durability": 2,
        "deadline": {"sec": 1, "nsec": 5}, "lifespan": {"sec": 0, "nsec": 7},
        "liveliness": 3, "liveliness_lease_duration": {"sec": 2, "nsec": 0},
        "avoid_ros_namespace_conventions": True})
    assert q == Qos(history="keep_all", depth=7, reliability="reliable",
                    durability="volatile", deadline_ns=1_000_000_005, lifespan_ns=7,
                    liveliness="manual_by_topic", liveliness_lease_ns=2_000_000_000,
                    avoid_ros_namespace_conventions=True)


def test_missing_policies_read_as_unknown_and_infinite():
    assert bag_schema.qos_from_dict({}) == Qos(
        history="unknown", depth=0, reliability="unknown", durability="unknown",
        deadline_ns=INFINITE_NS, lifespan_ns=INFINITE_NS, liveliness="unknown",
        liveliness_lease_ns=INFINITE_NS, avoid_ros_namespace_conventions=False)


def test_names_in_any_case_and_unknown_integers():
    q = bag_schema.qos_from_dict({"history": "KEEP_LAST", "reliability": "Best_Effort",
                                  "durability": 99, "liveliness": -1})
    assert (q.history, q.reliability, q.durability, q.liveliness) == (
        "keep_last", "best_effort", "unknown", "unknown")


@pytest.mark.parametrize("duration, ns", [
    ({"sec": 3}, 3_000_000_000),                       # either half may be left out
    ({"nsec": 4}, 4),
    ({"sec": 0x7FFFFFFE, "nsec": 999_999_999}, 0x7FFFFFFE * 1_000_000_000 + 999_999_999),
    ({"sec": 0x7FFFFFFF, "nsec": 0}, INFINITE_NS),     # Foxy-era "infinite", Fast DDS …
    ({"sec": 0x7FFFFFFF, "nsec": 0xFFFFFFFF}, INFINITE_NS),
    ({"sec": 9223372036, "nsec": 854775807}, INFINITE_NS),  # … and 2^63 − 1 ns
    ("infinite", INFINITE_NS),                         # not a mapping: no finite value
])
def test_durations(duration, ns):
    assert bag_schema.qos_from_dict({"deadline": duration}).deadline_ns == ns


def test_qos_yaml_writes_seconds_and_nanoseconds_and_reads_back():
    q = Qos(deadline_ns=1_500_000_000, lifespan_ns=999_999_999, liveliness_lease_ns=0,
            avoid_ros_namespace_conventions=True)
    text = bag_schema.qos_yaml([q, Qos()])
    (first, second) = yaml.safe_load(text)
    assert first["deadline"] == {"sec": 1, "nsec": 500_000_000}
    assert first["lifespan"] == {"sec": 0, "nsec": 999_999_999}
    assert first["avoid_ros_namespace_conventions"] is True
    assert second["avoid_ros_namespace_conventions"] is False
    assert bag_schema.parse_qos_yaml(text) == [q, Qos()]


@pytest.mark.parametrize("text", ["", "   \n", None])
def test_no_offered_profiles_is_an_empty_list(text):
    assert bag_schema.parse_qos_yaml(text) == []


def test_offered_profiles_that_are_not_a_list_are_refused_with_the_text():
    with pytest.raises(ValueError, match=r"^offered_qos_profiles is not a list: 'depth: 5'$"):
        bag_schema.parse_qos_yaml("depth: 5")


# ------------------------------------------------------- schema text: limits, errors

def _chain_package(root, length: int) -> str:
    """An installed package (ament index and .msg files) whose T0 holds T1 … T<length−1>."""
    share = root / "share"
    (share / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (share / "ament_index" / "resource_index" / "packages" / "chain_msgs").touch()
    (share / "chain_msgs" / "msg").mkdir(parents=True)
    for k in range(length):
        field = f"T{k + 1} next\n" if k + 1 < length else "float64 x\n"
        (share / "chain_msgs" / "msg" / f"T{k}.msg").write_text(field)
    return str(root)


def test_a_definition_nests_50_types_deep_and_no_deeper(tmp_path, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", _chain_package(tmp_path / "a", 50))
    text = bag_schema.message_definition("chain_msgs/msg/T0")
    assert text.count("MSG: chain_msgs/T") == 49 and text.endswith("float64 x\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", _chain_package(tmp_path / "b", 51))
    with pytest.raises(ValueError,
                       match=r"^message definition of chain_msgs/msg/T0 nests too deep$"):
        bag_schema.message_definition("chain_msgs/msg/T0")


def test_lookups_that_fail_say_what_is_missing(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"^not a ROS type name: 'no slash'$"):
        bag_schema.msg_text("no slash")
    with pytest.raises(DefinitionNotFoundError, match=r"^no .*/std_msgs/msg/Nope\.msg$"):
        bag_schema.msg_text("std_msgs/msg/Nope")
    with pytest.raises(DefinitionNotFoundError,
                       match=r"^package nope_msgs is not on AMENT_PREFIX_PATH$"):
        bag_schema.msg_text("nope_msgs/msg/X")
    monkeypatch.delenv("AMENT_PREFIX_PATH")  # outside a sourced shell: no package at all
    with pytest.raises(DefinitionNotFoundError, match="std_msgs is not on AMENT_PREFIX_PATH"):
        bag_schema.msg_text("std_msgs/msg/Header")


# ------------------------------------------------------------ message classes

def test_a_message_class_is_found_by_either_spelling_of_its_type():
    from geometry_msgs.msg import PointStamped

    assert bag_schema.message_class("geometry_msgs/msg/PointStamped") is PointStamped
    assert bag_schema.message_class("geometry_msgs/PointStamped") is PointStamped


@pytest.mark.parametrize("type_name, reason", [
    ("test_msgs/msg/Basic",
     r"^type test_msgs/msg/Basic is not installed \(on Jazzy: apt install ros-jazzy-test-msgs\)$"),
    ("geometry_msgs/NoSuchType", r"^type geometry_msgs/msg/NoSuchType is not installed"),
])
def test_a_type_that_is_not_installed_names_the_package_to_install(type_name, reason):
    with pytest.raises(bag_schema.TypeNotInstalledError, match=reason):
        bag_schema.message_class(type_name)


def test_a_name_that_is_not_a_type_is_a_value_error():
    with pytest.raises(ValueError, match="not a ROS type name"):
        bag_schema.message_class("PointStamped")
