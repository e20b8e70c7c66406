"""The Fast DDS timing profile every ballplate process loads (docs/interfaces.md)."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

from ballplate_common import node_common as nc

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _seconds(element) -> float:
    seconds = int(element.findtext("f:sec", "0", NS))
    return seconds + int(element.findtext("f:nanosec", "0", NS)) * 1e-9


def test_the_installed_profile_is_loaded_when_the_user_names_none(monkeypatch):
    monkeypatch.delenv(nc.DDS_PROFILE_VARIABLE, raising=False)
    nc.use_project_dds_profile()
    path = os.environ[nc.DDS_PROFILE_VARIABLE]
    assert path.endswith(os.path.join("share", "ballplate_common", "config", "fastdds.xml"))
    root = ET.parse(path).getroot()
    participant = root.find("f:participant[@is_default_profile='true']", NS)
    writer = root.find("f:data_writer[@is_default_profile='true']", NS)
    discovery = participant.find("f:rtps/f:builtin/f:discovery_config", NS)
    assert _seconds(discovery.find("f:leaseAnnouncement", NS)) == 0.5
    assert _seconds(discovery.find("f:leaseDuration", NS)) == 10.0
    assert _seconds(writer.find("f:times/f:heartbeatPeriod", NS)) == 0.1
    assert _seconds(writer.find("f:times/f:nackSupressionDuration", NS)) == 0.01


def test_a_profile_of_the_users_own_wins(monkeypatch, tmp_path):
    own = tmp_path / "mine.xml"
    monkeypatch.setenv(nc.DDS_PROFILE_VARIABLE, str(own))
    nc.use_project_dds_profile()
    assert os.environ[nc.DDS_PROFILE_VARIABLE] == str(own)


def test_fast_dds_parses_the_profile_without_an_error():
    """Fast DDS drops a whole profile file it cannot parse (an element misspelt, one
    out of place), with only a log line on stderr: every process would then run on
    Fast DDS's defaults."""
    import subprocess
    import sys

    code = (
        "from ballplate_common import node_common as nc\n"
        "nc.use_project_dds_profile()\n"
        "import rclpy\n"
        "from std_msgs.msg import String\n"
        "rclpy.init()\n"
        "node = rclpy.create_node('profile_check')\n"
        "node.create_publisher(String, 'profile_check', 10)\n"
        "node.create_subscription(String, 'profile_check', lambda m: None, 10)\n"
        "node.destroy_node()\n"
        "rclpy.shutdown()\n"
        "print('created')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != nc.DDS_PROFILE_VARIABLE}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, env=env)
    assert proc.returncode == 0 and "created" in proc.stdout, proc.stderr
    log = proc.stdout + proc.stderr  # Fast DDS logs to either, by its version's consumer
    assert "XMLPARSER" not in log and "Error parsing" not in log, log
