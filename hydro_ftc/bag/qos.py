"""QoS profiles in the form rosbag2 Jazzy stores them (no ROS import).

A profile is a dict with the keys of ``rmw_qos_profile_t``: ``history``, ``depth``,
``reliability``, ``durability``, ``deadline``, ``lifespan``, ``liveliness``,
``liveliness_lease_duration`` (each duration ``{'sec': s, 'nsec': ns}``) and
``avoid_ros_namespace_conventions``. Since metadata version 9 the policies are the lower-case
``rmw_qos_*_policy_to_str`` names (``keep_last``, ``reliable``, ``transient_local``,
``automatic``...), not integers. The same list of profiles appears twice in a bag:

- in the MCAP Channel metadata key ``offered_qos_profiles`` as a YAML *string*
  (:func:`profiles_to_yaml`), and
- in ``metadata.yaml`` under ``topic_metadata.offered_qos_profiles`` as a YAML *sequence*.
"""
from typing import Any
import yaml

from ..core import loader

INFINITE_S = 9223372036
INFINITE_NS = 854775807
"""``RMW_DURATION_INFINITE`` as sec/nsec (what rosbag2 writes for 'no limit')."""

_POLICY_KEYS = ('history', 'reliability', 'durability', 'liveliness')
_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')
_INT_POLICIES = {  # metadata version <= 8 integer codes (rmw enums) -> names
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', None, 'manual_by_topic', 'unknown',
                   'best_available'),
}


def _duration(value: Any) -> dict:
    if isinstance(value, dict):
        return {'sec': int(value.get('sec', 0)), 'nsec': int(value.get('nsec', 0))}
    nanoseconds = getattr(value, 'nanoseconds', value)  # rclpy Duration or int ns
    nanoseconds = int(nanoseconds)
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


def _policy(key: str, value: Any) -> str:
    if isinstance(value, int) and not isinstance(value, bool):
        names = _INT_POLICIES[key]
        return str(names[value]) if 0 <= value < len(names) and names[value] else 'unknown'
    name = getattr(value, 'name', value)  # rclpy enum member or str
    return str(name).lower()


def default_profile(durability: str = 'volatile', reliability: str = 'reliable', depth: int = 0,
                    history: str = 'unknown') -> dict:
    """A profile with infinite durations and automatic liveliness (what DDS reports)."""
    infinite = {'sec': INFINITE_S, 'nsec': INFINITE_NS}
    return {
        'history': history, 'depth': depth, 'reliability': reliability,
        'durability': durability, 'deadline': dict(infinite), 'lifespan': dict(infinite),
        'liveliness': 'automatic', 'liveliness_lease_duration': dict(infinite),
        'avoid_ros_namespace_conventions': False,
    }


def profile_from_qos(qos: Any) -> dict:
    """Profile dict from an ``rclpy.qos.QoSProfile``-like object (duck-typed) or a dict."""
    if isinstance(qos, dict):
        profile = default_profile()
        profile.update(qos)
        for key in _POLICY_KEYS:
            profile[key] = _policy(key, profile[key])
        for key in _DURATION_KEYS:
            profile[key] = _duration(profile[key])
        profile['depth'] = int(profile['depth'])
        profile['avoid_ros_namespace_conventions'] = bool(
            profile['avoid_ros_namespace_conventions'])
        return profile
    return profile_from_qos({
        key: getattr(qos, key) for key in default_profile() if hasattr(qos, key)})


def normalize_profiles(value: Any) -> list[dict]:
    """A list of profile dicts from None, a YAML string, a dict, a QoS object or a list of them."""
    if value is None or value == '':
        return []
    if isinstance(value, str):
        try:                    # no aliases: a bag is a user's file
            value = loader.yaml_document(value) or []
        except yaml.YAMLError as exc:   # one line for the tools' ValueError handlers
            raise ValueError(f'offered_qos_profiles: not valid YAML: '
                             f'{loader.yaml_reason(exc)}') from None
    if not isinstance(value, (list, tuple)):
        value = [value]
    return [profile_from_qos(item) for item in value]


def profiles_to_yaml(profiles: list[dict]) -> str:
    """YAML string of a profile list, as rosbag2 puts it in the MCAP channel metadata."""
    profiles = normalize_profiles(profiles)
    if not profiles:
        return ''
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).strip()
