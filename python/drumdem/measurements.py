"""The measurements of a run (docs/physics.md, measurements) as objects the run drives alike.

A :class:`Measurement` sees every sample of the rotating phase (:meth:`accumulate`; those
with ``window_only`` only the sampled window's), carries its sums through a checkpoint
(:meth:`state` / :meth:`restore`, stored under its ``key`` as plain arrays:
:meth:`save` / :meth:`load`) and writes its files into the run folder (:meth:`write`) once
the run's analysis (drumdem.protocol.analyse) is done. A new measurement is one class.

- :class:`ProfileMeasurement` (``measure_profile``): the free surface
  (:class:`drumdem.measure.FreeSurfaceProfile`), ``profile.csv`` and ``surface_xz.csv``.
- :class:`FlowMeasurement` (``measure_flow``): the velocity field
  (:class:`drumdem.measure.FlowField`), ``flow.csv`` and ``flow_layer.csv``.
- :class:`SeriesMeasurement` (``series``): one row of frame metrics per sample since the
  drum started (transient included), ``timeseries.csv``.
- :class:`PlateMobilisation` (``measure_plate_mobilisation``, not in a default run):
  the friction mobilisation ``|F_t|/(μ_plate F_n)`` of the grain–end-plate contacts per x
  bin (1: sliding, the paper's wall friction fully mobilised; the Λ model assumes it is),
  and the fraction of them sliding, ``plate_mobilisation.csv``.

The checkpoint keys and their layout are those of checkpoint format 2 (drumdem.protocol).
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["Sample", "Measurement", "CheckpointFieldError", "ProfileMeasurement", "FlowMeasurement",
           "SeriesMeasurement", "PlateMobilisation", "SERIES_KEYS", "flatten", "unflatten"]

SERIES_KEYS = ("t",) + ("mean_slope", "s_c", "s_e", "S", "slope_foot", "slope_top", "asymmetry",
                        "a2", "a3", "omega_bed")


class CheckpointFieldError(ValueError):
    """A measurement's arrays in a checkpoint are there but not usable (the message says why)."""


@dataclass
class Sample:
    """One sample of the rotating phase: the engine after the chunk, ``k`` the window index
    (< 0 in the transient), ``t`` the time since the drum started [s], the arrays, and the
    frame metrics of :func:`drumdem.measure.frame_metrics`."""
    engine: object
    k: int
    t: float
    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray
    metrics: dict


def flatten(prefix, obj, out):
    """A nested tuple of ints and arrays (an accumulator's state) as named plain arrays:
    ``prefix.0``, ``prefix.1.2``, … (no pickle: a checkpoint is data, never code)."""
    if isinstance(obj, (tuple, list)):
        out[f"{prefix}.n"] = np.array(len(obj), dtype=np.int64)
        for i, v in enumerate(obj):
            flatten(f"{prefix}.{i}", v, out)
    else:
        a = np.asarray(obj)
        if a.dtype == object:
            raise TypeError(f"{prefix}: not a plain array")
        out[prefix] = a
    return out


def unflatten(prefix, z):
    key = f"{prefix}.n"
    if key in z:
        n = int(z[key])
        if not 0 <= n <= 64:
            raise ValueError(f"{key} = {n}")
        return tuple(unflatten(f"{prefix}.{i}", z) for i in range(n))
    a = z[prefix]
    if a.ndim == 0:
        return a.item()
    if not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{prefix} is not numeric")
    return a


class Measurement(abc.ABC):
    """One measurement of a run (module doc)."""

    key: str = ""              # checkpoint prefix
    window_only: bool = True   # accumulate the window's samples only (else every sample)

    @abc.abstractmethod
    def accumulate(self, sample: Sample): ...

    @abc.abstractmethod
    def state(self):
        """The sums, a nested tuple of numbers and numeric arrays."""

    @abc.abstractmethod
    def restore(self, state): ...

    @abc.abstractmethod
    def write(self, out: Path, analysis) -> None:
        """Write this measurement's files into the run folder ``out``; ``analysis``: the
        run's :class:`drumdem.protocol.Analysis` (derived quantities other files need)."""

    def save(self, arrays: dict):
        """Put :meth:`state` into a checkpoint's arrays (under ``key``)."""
        flatten(self.key, self.state(), arrays)

    def read(self, z):
        """This measurement's state from a checkpoint's arrays (``z``: the open npz), not
        yet restored (CheckpointFieldError, KeyError, ValueError where unusable)."""
        return unflatten(self.key, z)

    def load(self, z):
        self.restore(self.read(z))


class ProfileMeasurement(Measurement):
    key = "measure_profile"

    def __init__(self, profile):
        self.profile = profile   # drumdem.measure.FreeSurfaceProfile

    def accumulate(self, sample):
        self.profile.accumulate(sample.positions, sample.radii)

    def state(self):
        return self.profile._acc.get_state()

    def restore(self, state):
        self.profile._acc.set_state(state)

    def write(self, out, analysis):
        from .output import write_profile_csv, write_surface_xz_csv

        write_profile_csv(out / "profile.csv", self.profile)
        write_surface_xz_csv(out / "surface_xz.csv", self.profile)


class FlowMeasurement(Measurement):
    key = "measure_flow"

    def __init__(self, field):
        self.field = field       # drumdem.measure.FlowField

    def accumulate(self, sample):
        self.field.accumulate(sample.positions, sample.radii, sample.velocities)

    def state(self):
        return self.field._acc.get_state()

    def restore(self, state):
        self.field._acc.set_state(state)

    def write(self, out, analysis):
        from .output import write_flow_csv

        write_flow_csv(out / "flow.csv", self.field, analysis.layer)


class SeriesMeasurement(Measurement):
    """The time series (SERIES_KEYS per sample); stored as one array ``series``."""

    key = "series"
    window_only = False

    def __init__(self, period: float):
        self.period = period
        self.rows: list = []

    def accumulate(self, sample):
        self.rows.append([sample.t] + [sample.metrics[c] for c in SERIES_KEYS[1:]])

    def array(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=float).reshape(-1, len(SERIES_KEYS))

    def state(self):
        return self.array()

    def restore(self, state):
        self.rows = [list(map(float, row)) for row in state]

    def save(self, arrays):
        arrays[self.key] = self.array()

    def read(self, z):
        series = z[self.key] if self.key in z.files else np.zeros((0, len(SERIES_KEYS)))
        if series.ndim != 2 or series.shape[1] != len(SERIES_KEYS):
            raise CheckpointFieldError("'series' has the wrong shape")
        return series

    def write(self, out, analysis):
        from .output import write_series_csv

        write_series_csv(out / "timeseries.csv", self.array(), SERIES_KEYS, self.period)


PLATE_MOBILISATION_COLUMNS = ("x_over_R", "mobilisation", "mobilisation_std", "contacts", "sliding_fraction")


class PlateMobilisation(Measurement):
    """Mean friction mobilisation ``m = |F_t|/(μ_plate F_n)`` of the grain–end-plate contacts
    (both plates) per x bin of the profile's bins, over the window's samples: the Λ model
    takes the plates' friction as fully mobilised (m = 1) wherever grains slide on them.
    Also its standard deviation over contacts (ddof = 1), the contact-samples and the
    fraction of them sliding. Needs an engine that lists its contacts
    (:meth:`drumdem.engine.Engine.contacts`, native)."""

    key = "measure_plate_mobilisation"
    PLATES = (-2.0, -3.0)   # id_j of the plates z = 0, z = L in Simulation.contacts()

    def __init__(self, R: float, mu_plate: float, bin_width: float):
        self.R, self.mu = float(R), float(mu_plate)
        nb = max(1, int(round(2 * self.R / bin_width)))
        self.edges = np.linspace(-self.R, self.R, nb + 1)
        self.frames = 0
        self.sum, self.sq = np.zeros(nb), np.zeros(nb)
        self.count, self.sliding = np.zeros(nb), np.zeros(nb)

    @classmethod
    def of(cls, config):
        return cls(config.R, config.contact("plates")["mu"], config["measure"]["bin_width_d"] * config.d)

    @property
    def x(self):
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    def add(self, contacts: np.ndarray, positions: np.ndarray):
        """Add one sample's contacts (rows of Simulation.contacts()) of grains at positions."""
        c = np.asarray(contacts, float).reshape(-1, 10)
        plate = np.isin(c[:, 1], self.PLATES) & (c[:, 0] >= 0) & (c[:, 2] > 0)
        c = c[plate]
        m = np.linalg.norm(c[:, 3:6], axis=1) / (self.mu * c[:, 2]) if self.mu > 0 else np.zeros(len(c))
        x = positions[c[:, 0].astype(int), 0]
        b = np.clip(np.searchsorted(self.edges, x, side="right") - 1, 0, len(self.sum) - 1)
        nb = len(self.sum)
        self.sum += np.bincount(b, m, nb)
        self.sq += np.bincount(b, m * m, nb)
        self.count += np.bincount(b, None, nb)
        self.sliding += np.bincount(b, c[:, 9], nb)
        self.frames += 1

    def accumulate(self, sample):
        self.add(sample.engine.contacts(), sample.positions)

    @property
    def mean(self):
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.sum / self.count, np.nan)

    @property
    def std(self):
        n = self.count
        with np.errstate(invalid="ignore", divide="ignore"):
            var = (self.sq - self.sum**2 / n) / (n - 1)
            return np.where(n > 1, np.sqrt(np.maximum(var, 0.0)), np.nan)

    @property
    def sliding_fraction(self):
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.sliding / self.count, np.nan)

    def state(self):
        return (self.frames, self.sum, self.sq, self.count, self.sliding)

    def restore(self, state):
        frames, s, q, n, sl = state
        nb = len(self.sum)
        if not all(np.shape(a) == (nb,) for a in (s, q, n, sl)):
            raise CheckpointFieldError(f"'{self.key}' has the wrong number of bins")
        self.frames = int(frames)
        self.sum, self.sq, self.count, self.sliding = (np.array(a, float) for a in (s, q, n, sl))

    def write(self, out, analysis):
        from .output import _write_rows

        rows = zip(self.x / self.R, self.mean, self.std, (int(v) for v in self.count), self.sliding_fraction)
        _write_rows(out / "plate_mobilisation.csv", PLATE_MOBILISATION_COLUMNS, rows)
