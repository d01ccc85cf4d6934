"""Unit types: parameter sets applied to the one robot MJCF, in the spirit of SMAC.

Physical parameters (chassis radius and mass, wheel top speed and torque) are
applied by the builder; game parameters (health, weapon, sight) are read by the
env. The values are chosen so that each type has a clear role.
"""

from __future__ import annotations

import dataclasses
import math

WHEEL_RADIUS = 0.05  # metres; shared by every unit type (one MJCF)
SENSOR_HEIGHT = 0.03  # sensor site above the chassis body origin (robot.xml)
SIGHT_HEIGHT = WHEEL_RADIUS + SENSOR_HEIGHT  # a resting robot's sensor above the floor: where landmarks are sighted


@dataclasses.dataclass(frozen=True)
class UnitType:
    """One unit type.

    Attributes:
        name: registry key.
        chassis_radius: metres; the wheels sit inside this circle.
        chassis_mass: kg.
        top_wheel_speed: rad/s at command 1.0; top linear speed is this × WHEEL_RADIUS.
        wheel_torque: N·m force limit of each wheel actuator.
        health: hit points at spawn.
        weapon_range: metres, centre to centre.
        damage: hit points per engagement (heal amount for a healer).
        cooldown: seconds between engagements.
        firing_arc: full angle (radians) around the heading within which a target is engageable.
        sight_radius: metres.
        fov: full field of view (radians) around the heading.
        heals: the engagement heals damaged allies instead of attacking enemies.
    """

    name: str
    chassis_radius: float
    chassis_mass: float
    top_wheel_speed: float
    wheel_torque: float
    health: float
    weapon_range: float
    damage: float
    cooldown: float
    firing_arc: float
    sight_radius: float
    fov: float
    heals: bool = False

    @property
    def top_speed(self) -> float:
        """Top linear speed in m/s."""
        return self.top_wheel_speed * WHEEL_RADIUS


UNIT_TYPES: dict[str, UnitType] = {
    u.name: u
    for u in (
        UnitType("trooper", 0.15, 2.5, 10.0, 0.3, 100.0, 2.0, 20.0, 0.8, math.radians(60), 3.0, math.radians(180)),
        UnitType("scout", 0.12, 1.6, 16.0, 0.25, 60.0, 1.6, 12.0, 0.5, math.radians(90), 4.5, math.radians(240)),
        UnitType("tank", 0.19, 4.5, 6.0, 0.45, 220.0, 1.4, 28.0, 1.0, math.radians(60), 2.5, math.radians(150)),
        UnitType("sniper", 0.14, 2.2, 8.0, 0.3, 70.0, 3.5, 45.0, 2.0, math.radians(20), 4.0, math.radians(120)),
        UnitType("medic", 0.14, 2.2, 10.0, 0.3, 90.0, 1.6, 20.0, 1.2, math.radians(120), 3.0, math.radians(200), heals=True),
    )
}
UNIT_NAMES: tuple[str, ...] = tuple(UNIT_TYPES)


def get_unit(name: str) -> UnitType:
    """Look up a unit type by name.

    Raises:
        ValueError: the name is unknown; the message lists the valid names.
    """
    try:
        return UNIT_TYPES[name]
    except KeyError:
        raise ValueError(f"unknown unit type {name!r}; valid unit types: {', '.join(UNIT_NAMES)}") from None
