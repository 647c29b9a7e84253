"""Imported once by the fork server of in-process trials (:mod:`swarm.experiment.forked`):
every module a ``swarm run --transport inproc`` trial uses, and the engine's and the
agents' compiled kernels, so that each forked trial starts warm. Nothing here opens a
session, starts a thread or touches a file the trials write."""

from __future__ import annotations

import agents.host  # noqa: F401 - imported for the forks
import simulator.driver  # noqa: F401
import swarm.cli  # noqa: F401
import swarm.run  # noqa: F401
from agents.core import load_kernels as load_agent_kernels
from simulator.engine import load_kernels

load_kernels()
load_agent_kernels()
