"""Which trials an experiment runs: presets, modes, seeds that make modes comparable."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

PAPER_TRIALS = {"random": 10, "rl": 30, "hybrid": 30}
QUICK_TRIALS = {"random": 3, "rl": 3, "hybrid": 3}


@dataclass(frozen=True)
class Trial:
    mode: str
    index: int  # trial i of its mode
    seed: int  # the same for trial i of every mode: the same world draw

    @property
    def name(self) -> str:
        return f"{self.mode}-{self.index:03d}"

    def world_id(self, tag: str) -> str:
        """The trial's key prefix; ``tag`` keeps two experiments at once apart."""
        return f"exp{tag}-{self.mode}-{self.index}"


@dataclass(frozen=True)
class Protocol:
    preset: str
    trials: dict[str, int] = field(default_factory=dict)  # per mode
    duration: float = 7200.0
    robots: int = 3
    world: str = "paper"
    seed: int = 1
    transport: str = "zenoh"  # how each trial's swarm run wires its parts

    def trial_seed(self, index: int) -> int:
        """Trial i of every mode gets the same seed, so the same consumption rates, initial
        thresholds and spawn points: modes are compared on the same worlds."""
        return self.seed * 1000 + index

    def all_trials(self) -> list[Trial]:
        return [
            Trial(mode, i, self.trial_seed(i)) for mode, n in self.trials.items() for i in range(n)
        ]

    def as_dict(self) -> dict:
        return asdict(self)


def preset(
    name: str,
    trials: int | None = None,
    duration: float | None = None,
    modes: list[str] | None = None,
    robots: int = 3,
    world: str = "paper",
    seed: int = 1,
    transport: str = "zenoh",
) -> Protocol:
    if name == "paper":
        per_mode, default_duration = dict(PAPER_TRIALS), 7200.0
    elif name == "quick":
        per_mode, default_duration = dict(QUICK_TRIALS), 900.0
    else:
        raise ValueError(f"unknown experiment {name!r}: paper or quick")
    if modes:
        unknown = [m for m in modes if m not in ("random", "rl", "hybrid")]
        if unknown:
            raise ValueError(f"unknown mode {unknown[0]!r}: random, rl or hybrid")
        per_mode = {m: per_mode.get(m, 3) for m in modes}
    if trials is not None:
        if not 1 <= trials <= 999:
            raise ValueError("--trials must be between 1 and 999")
        per_mode = {m: trials for m in per_mode}
    d = default_duration if duration is None else duration
    if not d > 0:
        raise ValueError("--duration must be positive")
    if transport not in ("zenoh", "inproc"):
        raise ValueError(f"unknown transport {transport!r}: zenoh or inproc")
    return Protocol(name, per_mode, d, robots, world, seed, transport)
