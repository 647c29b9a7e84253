"""docs/protocol.md and the code say the same: every key, and every message's fields."""

from __future__ import annotations

import re
from dataclasses import fields
from pathlib import Path

from swarm import messages
from swarm.keys import KEYS

DOC = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text()


def _table_after(heading_pattern: str) -> list[list[str]]:
    """The first markdown table after the heading that matches."""
    match = re.search(heading_pattern, DOC, re.MULTILINE)
    assert match, f"no heading matching {heading_pattern!r} in docs/protocol.md"
    rows = []
    started = False
    for line in DOC[match.end() :].splitlines():
        if line.startswith("|"):
            started = True
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not set("".join(cells)) <= set("-"):
                rows.append(cells)
        elif started:
            break
    return rows[1:]  # without the header row


def test_every_key_is_documented_as_the_code_declares_it():
    rows = _table_after(r"^## Keys")
    documented = [(r[0].strip("`"), r[1], r[2], r[3]) for r in rows]
    declared = [(k.template, k.direction, k.message, k.rate) for k in KEYS]
    assert documented == declared


def test_every_message_kind_has_a_section_with_its_fields_in_order():
    for kind, cls in messages.MESSAGE_TYPES.items():
        rows = _table_after(rf"^### {cls.__name__} \(`{kind}`\)")
        assert [r[0] for r in rows] == [f.name for f in fields(cls)], cls.__name__


def test_nested_messages_are_documented():
    for cls in (messages.SonarPose, messages.Fiducial):
        rows = _table_after(rf"^{cls.__name__} \(nested\):")
        assert [r[0] for r in rows] == [f.name for f in fields(cls)], cls.__name__


def test_every_documented_message_exists():
    for name, kind in re.findall(r"^### (\w+) \(`(\w+)`\)", DOC, re.MULTILINE):
        assert messages.MESSAGE_TYPES[kind].__name__ == name


def test_documented_keys_are_the_ones_the_key_space_builds():
    from swarm.keys import WorldKeys

    rk = WorldKeys("w").robot("r")
    built = {
        rk.odom,
        rk.sonar,
        rk.sonar_geometry,
        rk.fiducials,
        rk.power,
        rk.task_state,
        rk.status,
        rk.event,
        rk.sense,
        rk.cmd_vel,
        rk.cmd_task,
        rk.telemetry,
        rk.alive_agent,
        rk.alive_robot,
        rk.world.clock,
        rk.world.world_state,
        rk.world.sim_health,
        rk.world.alive_sim,
        rk.world.alive_observer("o"),
        rk.exchange_events,
        rk.world.exchange_cell(3, 4),
        rk.world.exchange_all,
        rk.world.sense_batch,
        rk.world.status_batch,
        rk.world.cmd_batch("h"),
    }
    templates = {k.template.format(w="w", robot="r", name="o", i=3, j=4, host="h") for k in KEYS}
    assert built == templates
