"""Network defaults of :mod:`gear_ros.rosenv` (no ROS): local only unless asked otherwise."""
import xml.etree.ElementTree as ET

from gear_ros import rosenv
import pytest

NS = {'dds': 'http://www.eprosima.com'}


@pytest.mark.parametrize('value', [None, '', '  '])
def test_unset_or_empty_range_becomes_localhost(value):
    base = {} if value is None else {'ROS_AUTOMATIC_DISCOVERY_RANGE': value}
    env = rosenv.ros_env(base=base, domain_id=7)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] == '7'
    for var in rosenv.PROFILE_VARS:
        assert env[var] == str(rosenv.profile_path())


def test_the_users_range_and_profile_win():
    base = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTRTPS_DEFAULT_PROFILES_FILE': 'mine'}
    env = rosenv.ros_env(base=base)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == 'mine'
    assert 'FASTDDS_DEFAULT_PROFILES_FILE' not in env


@pytest.mark.parametrize('value', ['hosts', 'HOSTS'])
def test_hosts_opt_out_applies_no_profile(value):
    env = rosenv.ros_env(base={'GEAR_ROS_NETWORK': value, 'ROS_AUTOMATIC_DISCOVERY_RANGE': ''})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert not any(var in env for var in rosenv.PROFILE_VARS)


def test_unknown_network_is_refused():
    with pytest.raises(ValueError, match='GEAR_ROS_NETWORK=lan: expected local or hosts'):
        rosenv.ros_env(base={'GEAR_ROS_NETWORK': 'lan'})


def test_apply_defaults_sets_this_process(monkeypatch):
    for var in rosenv.PROFILE_VARS + ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'GEAR_ROS_NETWORK'):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', '')
    rosenv.apply_defaults()
    import os
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] == str(rosenv.profile_path())


def test_profile_allows_loopback_and_shared_memory_only():
    root = ET.parse(rosenv.profile_path()).getroot()
    descriptors = {d.findtext('dds:transport_id', namespaces=NS): d
                   for d in root.iterfind('.//dds:transport_descriptor', NS)}
    kinds = {tid: d.findtext('dds:type', namespaces=NS) for tid, d in descriptors.items()}
    assert sorted(kinds.values()) == ['SHM', 'UDPv4']
    udp = next(d for d in descriptors.values() if d.findtext('dds:type', namespaces=NS) == 'UDPv4')
    assert [a.text for a in udp.iterfind('.//dds:interfaceWhiteList/dds:address', NS)] == [
        '127.0.0.1']
    participant = root.find('.//dds:participant', NS)
    assert participant.get('is_default_profile') == 'true'
    assert participant.findtext('.//dds:useBuiltinTransports', namespaces=NS) == 'false'
    used = [t.text for t in participant.iterfind('.//dds:userTransports/dds:transport_id', NS)]
    assert sorted(used) == sorted(descriptors)
