"""Agent checkpoints: what is saved comes back, bad files are set aside, writes are atomic."""

from __future__ import annotations

import json

import pytest

from agents import checkpoint
from agents.behaviors import Sonars
from agents.core import AgentCore
from swarm.config import load_config
from swarm.messages import SonarGeometry, SonarPose

CFG = load_config("paper")
SONARS = Sonars.from_geometry(
    SonarGeometry(tuple(SonarPose(0.2, 0.0, a / 10) for a in range(-4, 4)), 0.0, 5.0, 0.26)
)


def trained_core() -> AgentCore:
    core = AgentCore(CFG, "rl", 7, "r0", SONARS)
    for k in range(40):
        core.learner.update(k % 9, k % 3, float(k), (k + 1) % 9)
    core.learner.rng.random()
    core.thresholds = [0.25, 0.75]
    core.expert.value = 123.5
    core.exchanges = 4
    return core


def test_a_checkpoint_brings_back_the_whole_learning_state(tmp_path):
    core = trained_core()
    path = checkpoint.checkpoint_path(tmp_path, "w", "r0")
    checkpoint.save(path, checkpoint.snapshot(core, "r0", "w", 300.0))
    fresh = AgentCore(CFG, "rl", 7, "r0", SONARS)
    assert checkpoint.resume(fresh, path, "r0", "w")
    assert fresh.learner.q == core.learner.q and fresh.learner.visits == core.learner.visits
    assert fresh.learner.updates == 40 and fresh.exchanges == 4
    assert fresh.thresholds == [0.25, 0.75] and fresh.expert.value == 123.5
    # the random stream carries on where it stopped
    assert fresh.learner.rng.random() == core.learner.rng.random()
    assert not list(tmp_path.glob("*.tmp"))


def test_no_checkpoint_means_a_fresh_start(tmp_path):
    fresh = AgentCore(CFG, "rl", 7, "r0", SONARS)
    assert not checkpoint.resume(fresh, tmp_path / "none.json", "r0", "w")
    assert fresh.learner.updates == 0


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda s: s.update(q=[[0.0] * 3] * 8), "9 x 3"),
        (lambda s: s.update(q=[[float("nan")] * 3] * 9), "finite"),
        (lambda s: s.update(visits=[[-1] * 3] * 9), "count"),
        (lambda s: s.update(thresholds=[0.2, 1.5]), "thresholds"),
        (lambda s: s.update(expert=-1.0), "expert"),
        (lambda s: s.update(robot="r1"), "robot"),
        (lambda s: s.update(mode="hybrid"), "mode"),
        (lambda s: s.update(schema=99), "schema"),
        (lambda s: s.update(rng_actions=[3, "x", None]), "random state"),
    ],
)
def test_a_bad_checkpoint_is_set_aside_and_the_agent_starts_afresh(
    tmp_path, change, reason, caplog
):
    path = checkpoint.checkpoint_path(tmp_path, "w", "r0")
    state = checkpoint.snapshot(trained_core(), "r0", "w", 10.0)
    change(state)
    path.write_text(json.dumps(state))
    fresh = AgentCore(CFG, "rl", 7, "r0", SONARS)
    assert not checkpoint.resume(fresh, path, "r0", "w")
    assert fresh.learner.updates == 0 and fresh.thresholds != [0.25, 0.75]
    assert not path.exists() and path.with_name(path.name + ".bad").exists()
    assert reason in caplog.text


def test_garbage_is_set_aside_too(tmp_path):
    path = tmp_path / "w-r0.checkpoint.json"
    path.write_bytes(b"\x00\xff not json")
    assert not checkpoint.resume(AgentCore(CFG, "rl", 7, "r0", SONARS), path, "r0", "w")
    assert path.with_name(path.name + ".bad").exists()


def test_a_save_replaces_the_old_checkpoint_whole(tmp_path):
    path = checkpoint.checkpoint_path(tmp_path, "w", "r0")
    core = trained_core()
    checkpoint.save(path, checkpoint.snapshot(core, "r0", "w", 1.0))
    core.learner.update(0, 0, 1.0, 0)
    checkpoint.save(path, checkpoint.snapshot(core, "r0", "w", 2.0))
    assert json.loads(path.read_text())["updates"] == 41
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
