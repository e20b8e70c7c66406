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
