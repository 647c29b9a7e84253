"""The ROS 2 drivers the bridge speaks to, and the Zenoh keys of their topics.

zenoh-bridge-ros2dds shows a topic ``cmd_vel`` of a driver in namespace ``/NS`` (or of
a bridge configured with ``namespace: "/NS"``) as the Zenoh key ``NS/cmd_vel``.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarm.bridge import BridgeError, cdr


@dataclass(frozen=True)
class DriverProfile:
    """One driver's topic names and message types."""

    name: str
    cmd_vel: tuple[str, str]
    pose: tuple[str, str]
    sonar: tuple[str, str]
    battery: tuple[str, str]
    enable_motors: str | None  # a service to call once at start, if the driver needs it


DRIVERS: dict[str, DriverProfile] = {
    "rosaria": DriverProfile(
        "rosaria",
        ("cmd_vel", cdr.TWIST),
        ("pose", cdr.ODOMETRY),
        ("sonar", cdr.POINT_CLOUD),
        ("battery_state_of_charge", cdr.FLOAT32),
        "enable_motors",
    ),
    "p2os": DriverProfile(
        "p2os",
        ("cmd_vel", cdr.TWIST),
        ("pose", cdr.ODOMETRY),
        ("sonar", cdr.P2OS_SONAR),
        ("battery_state", cdr.P2OS_BATTERY),
        None,  # p2os takes motor_state (p2os_msgs/MotorState); see docs/bridge.md
    ),
}


def check_namespace(namespace: str) -> str:
    """The namespace as a key prefix (no leading or trailing ``/``; ``""`` for none)."""
    ns = namespace.strip("/")
    if any(c in ns for c in "*$?#@ ") or "//" in ns:
        raise BridgeError(
            f"ROS namespace {namespace!r} cannot be part of a key expression: "
            "use names separated by '/', without wildcards or spaces"
        )
    return ns


@dataclass(frozen=True)
class RosKeys:
    """The Zenoh keys of one driver's topics in one namespace."""

    namespace: str
    driver: DriverProfile

    @classmethod
    def of(cls, namespace: str, driver: str) -> RosKeys:
        if driver not in DRIVERS:
            raise BridgeError(f"unknown driver {driver!r}: one of {', '.join(DRIVERS)}")
        return cls(check_namespace(namespace), DRIVERS[driver])

    def key(self, topic: str) -> str:
        return f"{self.namespace}/{topic}" if self.namespace else topic

    @property
    def cmd_vel(self) -> str:
        return self.key(self.driver.cmd_vel[0])

    @property
    def pose(self) -> str:
        return self.key(self.driver.pose[0])

    @property
    def sonar(self) -> str:
        return self.key(self.driver.sonar[0])

    @property
    def battery(self) -> str:
        return self.key(self.driver.battery[0])

    @property
    def enable_motors(self) -> str | None:
        name = self.driver.enable_motors
        return self.key(name) if name else None
