"""The stages of the protocol (docs/physics.md, protocol) as functions over an Engine.

    fill      N grains at random non-overlapping positions, drum at rest (seeded)
    settle    until the kinetic energy per grain < settle_ke · m g d, checked every
              settle_check, at most settle_max_time
    spin      from then on the largest overlap counts anew, the drum turns at Ω
    rotate    whole chunks of one sampling interval (period / samples_per_rotation): the
              transient, then the sampled window

The run (drumdem.protocol.DrumRun: checkpoints, guard, status lines, outputs), the
cross-checks of the backends (drumdem.backends.yade_crosscheck) and the bench's
preparation (drumdem.bench.prepared_state) all drive an engine through these, so the
protocol is written once. The hooks (``observe``, ``after``, ``each``) add what a caller
needs around the stages without changing the engine calls they make.
"""
from __future__ import annotations

from dataclasses import dataclass

from .config import G, RunConfig
from .engine import Engine

__all__ = ["Schedule", "fill", "settle_limit", "settle", "spin", "rotate"]


@dataclass(frozen=True)
class Schedule:
    """The rotating phase of a config in samples: period [s], sample interval [s],
    transient and window samples."""
    period: float
    sample_dt: float
    n_transient: int
    n_window: int

    @classmethod
    def of(cls, config: RunConfig) -> "Schedule":
        pr = config["protocol"]
        period = config.rotation_period()
        return cls(period=period, sample_dt=period / pr["samples_per_rotation"],
                   n_transient=round(pr["transient_rotations"] * pr["samples_per_rotation"]),
                   n_window=max(1, round(pr["window_rotations"] * pr["samples_per_rotation"])))

    @property
    def total(self) -> int:
        return self.n_transient + self.n_window


def fill(engine: Engine, config: RunConfig, pour=None) -> int:
    """Stage 1: the config's grains, seeded by ``run.seed`` (:meth:`Engine.fill`)."""
    return engine.fill(config["run"]["seed"], pour)


def settle_limit(config: RunConfig, settle_ke=None) -> float:
    """The kinetic energy per grain [J] below which a bed is settled: ``settle_ke`` (default
    the config's ``protocol.settle_ke``) times m g d of a d grain."""
    ke = config["protocol"]["settle_ke"] if settle_ke is None else settle_ke
    return ke * config.masses()[0] * G * config.d


def settle(engine: Engine, ke_limit: float, check: float, max_time: float, elapsed: float = 0.0, *,
           max_checks: int | None = None, observe=None, after=None) -> tuple[bool, float]:
    """Stage 2: advance by ``check`` seconds until the kinetic energy per grain is below
    ``ke_limit`` or ``elapsed`` (the settling time so far, a resumed run's) reaches
    ``max_time``. Each check reads ``engine.diagnostics()`` and calls ``observe(diag, ke,
    elapsed)`` before deciding; ``after(elapsed, ke)`` follows every advance.
    ``max_checks``: stop after that many advances, without reading the state again.
    Returns (settled, elapsed)."""
    checks = 0
    while True:
        if max_checks is not None and checks >= max_checks:
            return False, elapsed
        d = engine.diagnostics()
        ke = d["kinetic_energy"] / max(engine.n, 1)
        if observe:
            observe(d, ke, elapsed)
        if ke < ke_limit:
            return True, elapsed
        if elapsed >= max_time:
            return False, elapsed
        engine.advance(check)
        elapsed += check
        checks += 1
        if after:
            after(elapsed, ke)


def spin(engine: Engine, omega: float, reset_overlap: bool = True):
    """Stage 3: the drum turns at ``omega``; the largest overlap counts from here on
    (``reset_overlap``)."""
    if reset_overlap:
        engine.reset_max_overlap()
    engine.set_omega(omega)


def rotate(engine: Engine, sample_dt: float, start: int, stop: int, each=None, rebuild_at_samples=False):
    """Stage 4: chunks ``start`` … ``stop − 1`` of ``sample_dt`` each; ``each(chunk)`` after
    every chunk (sampling, checkpoints). ``rebuild_at_samples``: the last step of every chunk
    rebuilds the neighbour list, so a checkpoint taken between chunks needs no list-build
    positions of its own (one forced rebuild per sample against one every ~50–80 steps)."""
    advance = engine.advance_with_final_rebuild if rebuild_at_samples else engine.advance
    for chunk in range(start, stop):
        advance(sample_dt)
        if each:
            each(chunk)
