"""Run configuration: one TOML schema whose defaults are the paper's values (docs/config.md;
the physics: docs/physics.md).

The one config object of drumdem flows  study file → resolved run config → simulation →
samples → profile → comparison with the model. ``RunConfig`` is that object: a validated,
fully resolved nested dict (every key present), plus the quantities derived from it
(``derived()``: N, dt, t_c and e_n per pair kind, Λ, Fr, regime) and the engine
parameters (``sim_params()``).

Bad input raises :class:`drumdem.errors.InputError` naming the key, the value and the rule.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from typing import Any

from . import physics
from .errors import InputError
from .physics import G  # noqa: F401 (gravity: drumdem.config.G for every module that reads it)
# Particle-steps per second of the native engine on two cores of the reference machine in a
# flowing drum (./drumdem bench; the rotating phase of the R = 40 d runs logs the same
# order): the rate that turns a config's cost into hours.
REFERENCE_RATE = 2.5e7


@dataclass(frozen=True)
class Field:
    default: Any
    kind: type | tuple
    rule: str = ""          # human-readable rule, shown in errors
    check: Any = None       # callable(value) -> bool
    doc: str = ""


def _pos(v):
    return v > 0


def _nonneg(v):
    return v >= 0


def _frac(v):
    return 0 < v < 1


def _within(lo, hi, lo_open=False):
    """lo <= v <= hi (lo < v with lo_open): every numeric key has both bounds, so no value
    reaches the engine that overflows, underflows or asks for more than a machine has."""
    return (lambda v: lo < v <= hi) if lo_open else (lambda v: lo <= v <= hi)


MAX_SEED = 2**32 - 1          # run.seed; the insertion derives batch seeds seed·1000003 + batch (uint64)
THREADS_PER_CORE = 4          # a run refuses more threads than this many per core of its machine
MAX_THREADS = 1024            # engine.threads, whatever the machine (the config may travel to a bigger one)
MAX_SAMPLES = 10**6           # samples of the rotating phase (one time-series row each)
MAX_SETTLE_CHECKS = 10**7     # settle_max_time / settle_check
MAX_BINS = 10**7              # surface bins × axial slices (the y_surf(x, z) arrays)
MAX_CELLS = 10**7             # velocity-field cells


def _contact_fields(kn=4e4, gamma_n=0.5, gamma_t=5.0, mu=0.3, kt_ratio=2.0 / 7.0):
    return {
        "kn": Field(kn, float, "must be in [1e-6, 1e12] N/m", _within(1e-6, 1e12), "normal spring k_n [N/m]"),
        "gamma_n": Field(gamma_n, float, "must be in [0, 1e6] kg/s", _within(0, 1e6),
                         "normal dashpot γ_n [kg/s] (force per velocity, NOT ×m_eff; docs/physics.md, contact law)"),
        "gamma_t": Field(gamma_t, float, "must be in [0, 1e6] kg/s", _within(0, 1e6),
                         "tangential regularization γ_t [kg/s]"),
        "mu": Field(mu, float, "must be in [0, 1e10]", _within(0, 1e10), "Coulomb friction μ"),
        "kt_ratio": Field(kt_ratio, float, "must be in [0, 1e4] (and k_t within the dt rule)", _within(0, 1e4),
                          "k_t / k_n for the spring–slider law (default 2/7; docs/physics.md, contact law)"),
    }


PAIR_KINDS = ("dd", "ds", "ss")  # large–large, large–small, small–small
WALLS = ("cylinder", "plates")

# The schema: section → key → Field. Sub-tables contact.dd/ds/ss and walls.* may override
# any contact constant; a key they leave out takes the [contact] value.
SCHEMA: dict[str, dict[str, Field]] = {
    "run": {
        "name": Field("run", str, "a string", None, "label of the run"),
        "seed": Field(1, int, "must be an integer in [0, 2**32 - 1]", _within(0, MAX_SEED),
                      "RNG seed of the insertion"),
        "backend": Field("native", str, "one of native, yade, lammps",
                         lambda v: v in ("native", "yade", "lammps"),
                         "engine: our C++ engine, stock YADE (README, Stock YADE) or Debian's LAMMPS (README, LAMMPS)"),
    },
    "grains": {
        "d": Field(physics.D, float, "must be in [1e-6, 1] m", _within(1e-6, 1.0),
                   "reference (large) grain diameter d [m]"),
        "small_ratio": Field(physics.SMALL_RATIO, float, "must be in [0.1, 1]", _within(0.1, 1.0),
                             "small/large diameter ratio"),
        "small_fraction": Field(0.5, float, "must be in [0, 1]", lambda v: 0 <= v <= 1,
                                "number fraction of small grains"),
        "mass_large": Field(0.16e-3, float, "must be in [1e-15, 1e3] kg", _within(1e-15, 1e3),
                            "mass of a d grain [kg]; sets the solid density (docs/physics.md, grains)"),
    },
    "contact": {
        **_contact_fields(),
        "clip": Field(True, bool, "true or false", None, "normal force never attractive"),
        "tangential": Field("regularized_coulomb", str, "one of regularized_coulomb, spring_slider",
                            lambda v: v in ("regularized_coulomb", "spring_slider"),
                            "tangential law (docs/physics.md, contact law)"),
    },
    "walls": {},  # cylinder / plates sub-tables only
    "drum": {
        "R_over_d": Field(20.0, float, "must be in (2, 1e4] (and N within memory)", _within(2, 1e4, True),
                          "drum radius R / d"),
        "L_over_d": Field(5.0, float, "must be in (1, 1e5] (and N within memory)", _within(1, 1e5, True),
                          "drum length L / d (period if periodic)"),
        "omega": Field(0.4, float, "must be in [0, 100] rad/s", _within(0, 100.0),
                       "rotation rate Ω [rad/s], counter-clockwise from +z"),
        "fill": Field(0.5, float, "must be in (0, 1)", _frac, "fill fraction f (docs/physics.md, protocol)"),
        "bulk_fraction": Field(0.60, float, "must be in (0, 0.74)", lambda v: 0 < v < 0.74,
                               "bulk solid fraction φ_b used to count grains"),
        "periodic": Field(False, bool, "true or false", None, "axially periodic, no end plates (Λ = 0)"),
    },
    "time": {
        "stiffness": Field(1.0, float, "must be in [1e-6, 1]", _within(1e-6, 1.0),
                           "stiffness factor s: k_n → s k_n, γ_n → √s γ_n (docs/physics.md, stiffness factor)"),
        "dt": Field(0.0, float, "must be 0 (automatic, t_c,min / dt_divisor) or in [1e-10, 1] s",
                    lambda v: v == 0 or 1e-10 <= v <= 1, "time step [s]"),
        "dt_divisor": Field(50.0, float, "must be in [10, 1e4]", _within(10, 1e4), "automatic dt = t_c,min / this"),
        "tangential_bound": Field(
            "cap", str, "one of cap, dt", lambda v: v in ("cap", "dt"),
            "stability of the viscous tangential branch, c γ_t dt/m_eff < 1 with c = 7/2 "
            "(docs/physics.md, tangential stability): "
            "cap: γ_t → min(γ_t, m_eff/(c dt)) per pair kind and wall (the paper's γ_t wherever it is "
            "below the bound, e.g. s = 1 at the automatic dt); dt: keep γ_t, the automatic dt honours "
            "the bound and an explicit dt above it is refused"),
        "skin_d": Field(0.05, float, "must be in [1e-3, 1]", _within(1e-3, 1.0), "Verlet skin / d"),
    },
    "protocol": {
        "settle_ke": Field(1e-4, float, "must be in (0, 1e6]", _within(0, 1e6, True),
                           "settled when kinetic energy per grain < this × m g d (docs/physics.md, protocol)"),
        "settle_max_time": Field(20.0, float, "must be in (0, 1e4] s", _within(0, 1e4, True),
                                 "give up settling after [s]"),
        "settle_check": Field(0.01, float, "must be in (0, 100] s, >= dt", _within(0, 100.0, True),
                              "settling check interval [s]"),
        "pour_interval": Field(0.15, float, "must be in (0, 100] s, >= dt", _within(0, 100.0, True),
                               "time between insertion batches when the drum is too full to take all grains at once [s]"),
        "transient_rotations": Field(1.0, float, "must be in [0, 1e4]", _within(0, 1e4),
                                     "discarded after start (paper: 2)"),
        "window_rotations": Field(1.0, float, "must be in (0, 1e4]", _within(0, 1e4, True), "measurement window"),
        "samples_per_rotation": Field(100, int, "must be in [1, 1e5], a sample interval >= dt",
                                      _within(1, 10**5), "samples in the window"),
    },
    "measure": {
        "bin_width_d": Field(1.0, float, "must be in [0.1, R_over_d/2] (>= 4 bins)", _within(0.1, 1e4),
                             "surface bin Δx / d (docs/physics.md, measurements)"),
        "slice_width_d": Field(1.0, float, "must be in [0.1, L_over_d]", _within(0.1, 1e5),
                               "axial slice width / d"),
        "grid_d": Field(1.0, float, "must be in [0.1, R_over_d/2] (>= 4 cells a side)", _within(0.1, 1e4),
                        "velocity-field cell / d"),
    },
    "output": {
        "snapshots": Field(5, int, "must be in [0, 1000]", _within(0, 1000),
                           "VTU snapshots, spread evenly over the span output.snapshots_from names"),
        "snapshots_from": Field("window", str, "one of window, start", lambda v: v in ("window", "start"),
                                "where the snapshots are spread: window (the measurement window, ending at its "
                                "last sample) or start (the whole rotation, from its first sample to its last: "
                                "the transient too)"),
        "pictures": Field(True, bool, "true or false", None, "side view and profile PNGs"),
        "checkpoint_interval": Field(120.0, float, "must be in (0, 1e7] s", _within(0, 1e7, True),
                                     "wall-clock seconds between checkpoints"),
    },
    "engine": {
        "threads": Field(0, int, f"must be in [0, {MAX_THREADS}] (0: automatic); a run refuses more than "
                         f"{THREADS_PER_CORE} × its machine's cores", _within(0, MAX_THREADS),
                         "OpenMP threads; 0: all cores, but one below 4000 grains, where the "
                         "per-step barriers cost more than a second core gives"),
        "lammps_ranks": Field(0, int, f"must be in [0, {MAX_THREADS}] (0: --threads, else engine.threads, "
                              "else 1)", _within(0, MAX_THREADS),
                              "MPI ranks of the LAMMPS backend (mpirun -np N lmp)"),
    },
}
SUBTABLES = {"contact": PAIR_KINDS, "walls": WALLS}
CONTACT_KEYS = tuple(_contact_fields())


def _typename(kind):
    if isinstance(kind, tuple):
        return " or ".join(k.__name__ for k in kind)
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[kind]


def _coerce(key, value, field: Field):
    kind = field.kind
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(key, value, f"must be {_typename(kind)}")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(key, value, "must be finite")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise InputError(key, value, f"must be {_typename(kind)}")
    elif kind is bool:
        if not isinstance(value, bool):
            raise InputError(key, value, "must be true or false")
    elif kind is str:
        if not isinstance(value, str):
            raise InputError(key, value, "must be a string")
    if field.check is not None and not field.check(value):
        raise InputError(key, value, field.rule)
    return value


def defaults() -> dict:
    out = {sec: {k: f.default for k, f in fields.items()} for sec, fields in SCHEMA.items()}
    for sec, subs in SUBTABLES.items():
        for sub in subs:
            out[sec][sub] = {}
    return out


def _merge(base: dict, raw: dict, where=""):
    for sec, table in raw.items():
        key = f"{where}{sec}"
        if sec == "study":
            continue
        if sec not in SCHEMA:
            raise InputError(key, table, f"unknown section (known: {', '.join(SCHEMA)})")
        if not isinstance(table, dict):
            raise InputError(key, table, "must be a table")
        for k, v in table.items():
            full = f"{key}.{k}"
            if k in SUBTABLES.get(sec, ()):
                if not isinstance(v, dict):
                    raise InputError(full, v, "must be a table")
                for ck, cv in v.items():
                    if ck not in CONTACT_KEYS:
                        raise InputError(f"{full}.{ck}", cv, f"unknown key (known: {', '.join(CONTACT_KEYS)})")
                    base[sec][k][ck] = _coerce(f"{full}.{ck}", cv, _contact_fields()[ck])
            elif k in SCHEMA[sec]:
                base[sec][k] = _coerce(full, v, SCHEMA[sec][k])
            else:
                known = list(SCHEMA[sec]) + list(SUBTABLES.get(sec, ()))
                raise InputError(full, v, f"unknown key (known: {', '.join(known)})")


def parse_override(text: str) -> tuple[str, Any]:
    """``key=value`` from ``--set``; the value is read as TOML (numbers, true/false,
    quoted or bare strings)."""
    if "=" not in text:
        raise InputError("--set", text, "must be key=value, e.g. drum.omega=0.2")
    key, value = text.split("=", 1)
    key = key.strip()
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # a bare word: a string
    return key, parsed


def nest(key: str, value) -> dict:
    """'drum.omega', 0.2 → {'drum': {'omega': 0.2}}"""
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise InputError(key, value, "a key is section.name, e.g. drum.omega")
    out: dict = {}
    cur = out
    for p in parts[:-1]:
        cur = cur.setdefault(p, {})
    cur[parts[-1]] = value
    return out


def flatten(table: dict, prefix="") -> list[tuple[str, Any]]:
    """{"drum": {"L_over_d": [..]}} or {"drum.L_over_d": [..]} → [("drum.L_over_d", [..])].
    (A bare dotted TOML key makes nested tables, a quoted one does not: both are accepted.)
    The inverse of :func:`nest`, table by table; an empty table gives no key."""
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


def deep_update(base: dict, upd: dict) -> dict:
    for k, v in upd.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            deep_update(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def load_toml(path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError("config", str(path), "file not found") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError("config", str(path), f"is not valid TOML ({err})") from None
    except UnicodeDecodeError as err:  # a binary file: TOML is UTF-8 text
        raise InputError("config", str(path), f"is not UTF-8 text, so not TOML ({err.reason} at "
                         f"byte {err.start})") from None
    except OSError as err:  # a directory, unreadable, ...
        raise InputError("config", str(path), f"cannot be read: {err.strerror or err}") from None


def normalize_overrides(overrides) -> list[tuple[str, Any]]:
    """Overrides as (dotted key, value) pairs, from a list of pairs, a dict
    ``{"drum.omega": 0.2}`` or ``--set`` texts ``["drum.omega=0.2"]`` (values read as TOML)."""
    if not overrides:
        return []
    if isinstance(overrides, dict):
        return list(overrides.items())
    if isinstance(overrides, str):
        overrides = [overrides]
    return [parse_override(o) if isinstance(o, str) else tuple(o) for o in overrides]


class RunConfig:
    """A resolved, validated run configuration (every key present).

    raw: config tables as TOML gives them ({"drum": {"omega": 0.2}}); overrides: applied on
    top, as (key, value) pairs, a dict {"drum.omega": 0.2} or ["drum.omega=0.2"] (the keys:
    docs/config.md). Bad input raises InputError naming the key, the value and the rule."""

    def __init__(self, raw: dict | None = None, overrides: list[tuple[str, Any]] | dict | None = None):
        self.data = defaults()
        merged = copy.deepcopy(raw or {})
        for key, value in normalize_overrides(overrides):
            deep_update(merged, nest(key, value))
        _merge(self.data, merged)
        self._check_consistency()

    @classmethod
    def from_file(cls, path, overrides=None):
        """The config of a TOML file, with ``overrides`` on top (as in the constructor)."""
        return cls(load_toml(path), overrides)

    def __repr__(self):
        dr = self.data["drum"]
        return (f"<RunConfig {self.data['run']['name']!r} {self.hash()}: R = {dr['R_over_d']:g} d, "
                f"L = {dr['L_over_d']:g} d{' (periodic)' if dr['periodic'] else ''}, Ω = {dr['omega']:g} rad/s, "
                f"s = {self.data['time']['stiffness']:g}, N = {self.grain_count()}>")

    # -- access ------------------------------------------------------------------------
    def __getitem__(self, section):
        return self.data[section]

    def get(self, dotted: str):
        cur = self.data
        for p in dotted.split("."):
            cur = cur[p]
        return cur

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)

    def hash(self) -> str:
        """Short hash of the physics and protocol (not of output/engine settings, which do
        not change the result)."""
        phys = {k: copy.deepcopy(v) for k, v in self.data.items() if k not in ("output", "engine")}
        phys["run"] = {k: v for k, v in phys["run"].items() if k != "name"}
        # per-pair / per-wall tables resolved, so an explicit value equal to the inherited
        # one (walls.plates.mu = 0.3 when contact.mu = 0.3) hashes the same: same physics
        for sec, subs in SUBTABLES.items():
            for sub in subs:
                phys[sec][sub] = {k: v for k, v in {**{k: self["contact"][k] for k in CONTACT_KEYS},
                                                    **self[sec][sub]}.items()}
        blob = json.dumps(phys, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:10]

    # -- physics ----------------------------------------------------------------------
    @property
    def d(self):
        return self["grains"]["d"]

    @property
    def R(self):
        return self["drum"]["R_over_d"] * self.d

    @property
    def L(self):
        return self["drum"]["L_over_d"] * self.d

    @property
    def density(self):
        """ρ_s = m_d / (π/6 d³) (docs/physics.md, grains): 596.83 kg/m³ for the paper's 0.16 g grains."""
        return physics.density_of(self["grains"]["mass_large"], self.d)

    def diameters(self):
        return self.d, self["grains"]["small_ratio"] * self.d

    def masses(self):
        return tuple(physics.sphere_mass(self.density, D) for D in self.diameters())

    def contact(self, which: str) -> dict:
        """Constants of a pair kind (dd/ds/ss) or a wall (cylinder/plates), stiffness-scaled
        (docs/physics.md, stiffness factor: k_n → s k_n, γ_n → √s γ_n, k_t with k_n, γ_t
        unchanged; the slip cap of ``time.tangential_bound`` acts in the engine,
        ``tangential_table`` records it)."""
        sec = "contact" if which in PAIR_KINDS else "walls"
        base = {k: self["contact"][k] for k in CONTACT_KEYS}
        base.update(self[sec][which])
        s = self["time"]["stiffness"]
        return {
            "kn": physics.scale_kn(s, base["kn"]),
            "gamma_n": physics.scale_gamma_n(s, base["gamma_n"]),
            "gamma_t": base["gamma_t"],
            "mu": base["mu"],
            "kt": physics.scale_kt(s, base["kt_ratio"], base["kn"]),
        }

    def pair_masses(self):
        """m_eff per pair kind and per wall kind (a wall has infinite mass)."""
        return physics.pair_masses(*self.masses())

    def grain_count(self) -> int:
        """N = round(f φ_b π R² L / v̄) (docs/physics.md, protocol)."""
        D, Ds = self.diameters()
        fs = self["grains"]["small_fraction"]
        vbar = math.pi / 6 * ((1 - fs) * D**3 + fs * Ds**3)
        dr = self["drum"]
        return round(dr["fill"] * dr["bulk_fraction"] * math.pi * self.R**2 * self.L / vbar)

    def contact_table(self):
        """t_c, ζ and the unclipped analytic e_n per pair kind (dd, ds, ss) and per
        grain–wall pair (d_cylinder, s_cylinder, d_plates, s_plates) (docs/physics.md, contact law)."""
        meff = self.pair_masses()
        table = {k: _tc_en(self.contact(k), meff[k]) for k in PAIR_KINDS}
        for wall in WALLS:
            for g in ("d", "s"):
                table[f"{g}_{wall}"] = _tc_en(self.contact(wall), meff[f"{g}wall"])
        return table

    def t_c_min(self):
        return min(v["t_c"] for v in self.contact_table().values())

    def _viscous_pairs(self):
        """(name, γ_t, m_eff) of every pair kind and grain–wall pair of the viscous branch."""
        meff = self.pair_masses()
        out = [(k, self.contact(k)["gamma_t"], meff[k]) for k in PAIR_KINDS]
        for wall in WALLS:
            for g in ("d", "s"):
                out.append((f"{g}_{wall}", self.contact(wall)["gamma_t"], meff[f"{g}wall"]))
        return out

    def dt_tangential(self):
        """Largest dt with c γ_t dt/m_eff <= 1 on every pair (docs/physics.md); inf without a
        viscous branch (spring–slider law, or γ_t = 0)."""
        if self["contact"]["tangential"] != "regularized_coulomb":
            return math.inf
        from . import _drumdem as E

        return min((m / (E.SLIP_MOBILITY * g) for _, g, m in self._viscous_pairs() if g > 0),
                   default=math.inf)

    def dt(self):
        t = self["time"]
        if t["dt"] > 0:
            return t["dt"]
        auto = self.t_c_min() / t["dt_divisor"]
        if t["tangential_bound"] == "dt":
            auto = min(auto, self.dt_tangential())
        return auto

    def slip_cap(self) -> bool:
        return self["time"]["tangential_bound"] == "cap"

    def tangential_table(self):
        """Stability of the viscous tangential branch per pair kind and grain–wall pair
        (docs/physics.md, tangential stability): the factor c γ_t dt/m_eff of the configured γ_t (stable < 2, no sign
        flips < 1), the γ_t the engine uses and its factor (<= 1 whatever the stiffness)."""
        from . import _drumdem as E

        dt, cap = self.dt(), self.slip_cap()
        viscous = self["contact"]["tangential"] == "regularized_coulomb"
        table = {}
        for name, g, m in self._viscous_pairs():
            used = E.capped_gamma_t(g, m, dt) if cap else g
            table[name] = {
                "gamma_t": g, "m_eff": m,
                "factor": E.viscous_slip_factor(g, m, dt) if viscous else None,
                "gamma_t_used": used if viscous else None,
                "factor_used": E.viscous_slip_factor(used, m, dt) if viscous else None,
                "capped": bool(viscous and used < g),
            }
        return table

    def lam(self):
        """Λ = (dΩ²/g)^(1/4) R/L (paper Eq. 7); 0 for the periodic drum (L → ∞)."""
        if self["drum"]["periodic"]:
            return 0.0
        return physics.lambda_number(self.d, self["drum"]["omega"], G, self.R, self.L)

    def froude(self):
        return physics.froude(self.R, self["drum"]["omega"], G)

    def rotation_period(self):
        om = self["drum"]["omega"]
        return 2 * math.pi / om if om > 0 else math.inf

    def rotation_steps(self) -> int:
        """Time steps of the rotating phase (transient + window)."""
        pr = self["protocol"]
        return round((pr["transient_rotations"] + pr["window_rotations"]) * self.rotation_period() / self.dt())

    def cost(self, rate=REFERENCE_RATE) -> dict:
        """What the run costs: particle-steps of the rotating phase (N × steps; filling and
        settling add a few per cent) and the hours at ``rate`` particle-steps/s."""
        if not math.isfinite(self.rotation_period()):   # a drum at rest: no rotating phase
            return {"particle_steps": 0, "rate": rate, "hours": 0.0, "steps_per_rotation": None}
        ps = self.grain_count() * self.rotation_steps()
        return {"particle_steps": ps, "rate": rate, "hours": ps / rate / 3600.0,
                "steps_per_rotation": round(self.rotation_period() / self.dt())}

    def _check_consistency(self):
        tc = self.t_c_min()
        dt = self.dt()
        if dt > tc / 10:
            raise InputError("time.dt", dt, f"must be <= t_c,min/10 = {tc / 10:.3g} s "
                             f"(t_c,min = {tc:.3g} s at stiffness {self['time']['stiffness']}): "
                             "a contact must span at least 10 steps")
        if not self.slip_cap() and dt > self.dt_tangential() * (1 + 1e-12):
            raise InputError("time.dt", dt, f"must be <= {self.dt_tangential():.3g} s with "
                             "time.tangential_bound = \"dt\": the viscous tangential branch "
                             "needs (7/2) γ_t dt/m_eff <= 1 (docs/physics.md, tangential stability); "
                             "use tangential_bound = \"cap\" or a smaller dt")
        for name, v in self.contact_table().items():
            if not math.isfinite(v["t_c"]):
                raise InputError(f"contact ({name})", v["zeta"], "is overdamped (ζ >= 1): no rebound, no t_c")
        # plates constants in a periodic drum would be silently ignored; values equal to the
        # [contact] ones (e.g. one column of a study's zip) change nothing and are accepted
        if self["drum"]["periodic"] and any(v != self["contact"][k] for k, v in self["walls"]["plates"].items()):
            raise InputError("walls.plates", self["walls"]["plates"], "a periodic drum has no end plates")
        if self.grain_count() < 1:
            raise InputError("drum.fill", self["drum"]["fill"], "gives no grain at all")
        self._check_tangential_spring(dt)
        self._check_schedule(dt)
        self._check_measure_sizes()

    # -- the bounds that involve several keys (docs/config.md, rules across keys) ----------
    def tangential_spring_table(self):
        """The spring–slider's tangential spring per pair kind and grain–wall pair: k_t =
        kt_ratio · k_n (stiffness-scaled), its period π sqrt(m_eff/k_t) [s], and the key that
        sets its kt_ratio. Empty for the regularized Coulomb law (no tangential spring)."""
        if self["contact"]["tangential"] != "spring_slider":
            return {}
        meff = self.pair_masses()
        rows = [(k, self.contact(k)["kt"], meff[k], "contact", k) for k in PAIR_KINDS]
        for wall in WALLS:
            for g in ("d", "s"):
                rows.append((f"{g}_{wall}", self.contact(wall)["kt"], meff[f"{g}wall"], "walls", wall))
        table = {}
        for name, kt, m, sec, sub in rows:
            key = f"{sec}.{sub}.kt_ratio" if "kt_ratio" in self[sec][sub] else "contact.kt_ratio"
            ratio = self[sec][sub].get("kt_ratio", self["contact"]["kt_ratio"])
            table[name] = {"kt": kt, "m_eff": m, "key": key, "kt_ratio": ratio,
                           "period": math.pi * math.sqrt(m / kt) if kt > 0 else math.inf}
        return table

    def _check_tangential_spring(self, dt):
        """The spring–slider's tangential spring is a contact spring like k_n: its period
        π sqrt(m_eff/k_t) must span at least 10 steps, as t_c must (docs/physics.md)."""
        table = self.tangential_spring_table()
        if not table:
            return
        name, row = min(table.items(), key=lambda kv: kv[1]["period"])
        if dt > row["period"] / 10 * (1 + 1e-12):
            s_kn = row["kt"] / row["kt_ratio"]  # the stiffness-scaled k_n of that pair
            most = math.pi**2 * row["m_eff"] / (100 * dt**2 * s_kn)
            raise InputError(row["key"], row["kt_ratio"],
                             f"k_t = kt_ratio · k_n = {row['kt']:.3g} N/m gives the tangential spring a "
                             f"period π sqrt(m_eff/k_t) = {row['period']:.3g} s ({name}), which must span "
                             f">= 10 steps like t_c: dt = {dt:.3g} s is above {row['period'] / 10:.3g} s; "
                             f"at this dt kt_ratio must be <= {most:.3g} (or set a smaller time.dt)")

    def _check_schedule(self, dt):
        """Every interval the protocol advances by holds at least one step (the engine
        advances by round(t/dt) steps: below dt/2 none at all), and the counts stay finite."""
        pr, om = self["protocol"], self["drum"]["omega"]
        if om > 0:
            spr = pr["samples_per_rotation"]
            sample = self.rotation_period() / spr
            if sample < dt:
                most = max(0, math.floor(self.rotation_period() / dt))
                raise InputError("protocol.samples_per_rotation", spr,
                                 f"the sample interval 2π/(Ω · samples_per_rotation) = {sample:.3g} s "
                                 f"(drum.omega = {om:g} rad/s) must be >= dt = {dt:.3g} s: at most {most} "
                                 "samples per rotation here, or a smaller drum.omega or time.dt")
            total = round((pr["transient_rotations"] + pr["window_rotations"]) * spr)
            if total > MAX_SAMPLES:
                raise InputError("protocol.samples_per_rotation", spr,
                                 f"(transient_rotations + window_rotations) × samples_per_rotation = "
                                 f"{total} samples: must be <= {MAX_SAMPLES}")
        for key in ("settle_check", "pour_interval"):
            if pr[key] < dt:
                raise InputError(f"protocol.{key}", pr[key], f"must be >= dt = {dt:.3g} s (the engine "
                                 "advances in whole steps: a shorter interval would advance by none)")
        checks = pr["settle_max_time"] / pr["settle_check"]
        if checks > MAX_SETTLE_CHECKS:
            raise InputError("protocol.settle_check", pr["settle_check"],
                             f"settle_max_time / settle_check = {checks:.3g} checks: must be <= "
                             f"{MAX_SETTLE_CHECKS:.0e}")

    def measure_sizes(self) -> dict:
        """Surface bins, axial slices and velocity-field cells a side, as the accumulators
        make them (drumdem.measure: max(1, round(extent / width)))."""
        ms, dr = self["measure"], self["drum"]
        bins = max(1, round(2 * dr["R_over_d"] / ms["bin_width_d"]))
        slices = max(1, round(dr["L_over_d"] / ms["slice_width_d"]))
        cells = max(1, round(2 * dr["R_over_d"] / ms["grid_d"]))
        return {"bins": bins, "slices": slices, "cells_per_side": cells}

    def _check_measure_sizes(self):
        ms, dr = self["measure"], self["drum"]
        for key in ("bin_width_d", "grid_d"):
            if ms[key] > dr["R_over_d"] / 2:
                raise InputError(f"measure.{key}", ms[key], f"must be <= R_over_d/2 = {dr['R_over_d'] / 2:g} "
                                 "(at least 4 bins or cells across the drum)")
        if ms["slice_width_d"] > dr["L_over_d"]:
            raise InputError("measure.slice_width_d", ms["slice_width_d"],
                             f"must be <= L_over_d = {dr['L_over_d']:g} (a slice within the drum)")
        n = self.measure_sizes()
        if n["bins"] * n["slices"] > MAX_BINS:
            raise InputError("measure.bin_width_d", ms["bin_width_d"],
                             f"with slice_width_d = {ms['slice_width_d']:g}: {n['bins']} bins × {n['slices']} "
                             f"slices, must be <= {MAX_BINS:.0e} (the y_surf(x, z) arrays)")
        if n["cells_per_side"] ** 2 > MAX_CELLS:
            raise InputError("measure.grid_d", ms["grid_d"],
                             f"gives {n['cells_per_side']}² velocity-field cells, must be <= {MAX_CELLS:.0e}")

    def memory_estimate(self) -> dict:
        """Bytes a run of this config needs, roughly: the grains (engine state, Verlet list,
        per-pair buffers and history, the per-sample copies, checkpoint, snapshot and picture
        buffers: BYTES_PER_GRAIN each, measured on the native engine with a margin), the
        measurement arrays, the time series and the interpreter's own."""
        n = self.grain_count()
        per = BYTES_PER_GRAIN.get(self["run"]["backend"], max(BYTES_PER_GRAIN.values()))
        sz = self.measure_sizes()
        pr = self["protocol"]
        samples = round((pr["transient_rotations"] + pr["window_rotations"]) * pr["samples_per_rotation"])
        parts = {"grains": n * per, "measure": 80 * (sz["bins"] * sz["slices"] + sz["cells_per_side"] ** 2),
                 "series": 400 * samples, "base": BASE_BYTES}
        return {"N": n, "bytes_per_grain": per, "parts": parts, "total": sum(parts.values())}

    def check_memory(self, available=None):
        """Refuse (InputError, one line) a run that would not fit in this machine's memory."""
        have = machine_memory() if available is None else available
        est = self.memory_estimate()
        if have and est["total"] > have:
            dr = self["drum"]
            raise InputError("drum.R_over_d, drum.L_over_d", (dr["R_over_d"], dr["L_over_d"]),
                             f"N = {est['N']:,} grains: the run needs about {_gb(est['total'])} of memory "
                             f"(~{est['bytes_per_grain']} B a grain with its buffers and outputs, plus the "
                             f"measurements), this machine has {_gb(have)}: a smaller drum or fill, or a "
                             "machine with more memory")

    def derived(self) -> dict:
        """Quantities derived from the config, recorded in run.json (docs/run_folder.md, run.json)."""
        fr = self.froude()
        if fr > 0.1:
            regime = "centrifugal effects not negligible (Fr > 0.1): the Λ model neglects them"
        elif self["drum"]["omega"] == 0:
            regime = "drum at rest"
        else:
            regime = "rolling/cascading, centrifugal effects negligible (Fr <= 0.1)"
        return {
            "N": self.grain_count(),
            "R": self.R, "L": self.L, "d": self.d,
            "density": self.density,
            "masses": dict(zip(("d", "small"), self.masses())),
            "dt": self.dt(),
            "t_c_min": self.t_c_min(),
            "dt_over_t_c_min": self.dt() / self.t_c_min(),
            "contacts": self.contact_table(),
            "tangential_bound": self["time"]["tangential_bound"],
            "dt_tangential": self.dt_tangential(),
            "tangential": self.tangential_table(),
            "Lambda": self.lam(),
            "Fr": fr,
            "Fr_flag": fr > 0.1,
            "regime": regime,
            "rotation_period": self.rotation_period(),
            "config_hash": self.hash(),
        }

    def sim_params(self, threads: int | None = None):
        """The engine's SimParams for this config (drum at rest: Ω is set by the protocol)."""
        from . import _drumdem as E

        p = E.SimParams()
        p.radius, p.length = self.R, self.L
        p.omega = 0.0
        p.periodic = self["drum"]["periodic"]
        p.plates = not p.periodic
        p.cylinder = True
        p.gravity = [0.0, -G, 0.0]
        p.density = self.density
        p.grain = [_cp(self.contact(k)) for k in PAIR_KINDS]
        plates = _cp(self.contact("plates"))
        p.wall = [_cp(self.contact("cylinder")), plates, plates]
        p.clip = self["contact"]["clip"]
        p.tangential = getattr(E.TangentialLaw, self["contact"]["tangential"])
        p.dt = self.dt()
        p.skin = self["time"]["skin_d"] * self.d
        p.slip_cap = self.slip_cap()
        n = threads if threads is not None else self["engine"]["threads"]
        check_threads(n, "--threads" if threads is not None else "engine.threads")
        p.threads = n if n and n > 0 else (_cores() if self.grain_count() >= 4000 else 1)
        return p


def _tc_en(c, m):
    return physics.contact_time_restitution(c["kn"], c["gamma_n"], m)


def _cp(c):
    from . import _drumdem as E

    return E.ContactParams(c["kn"], c["gamma_n"], c["gamma_t"], c["mu"], c["kt"])


def _cores():
    import os

    return len(os.sched_getaffinity(0))


def max_threads() -> int:
    """The most threads a run may ask for on this machine: THREADS_PER_CORE per core (more
    only oversubscribes the cores, and 1e5 threads crash the OpenMP runtime)."""
    return THREADS_PER_CORE * _cores()


def check_threads(n, key="engine.threads"):
    """Refuse (InputError, one line) a thread count outside [0, max_threads()]."""
    if n is not None and not 0 <= n <= max_threads():
        raise InputError(key, n, f"must be in [0, {max_threads()}] ({THREADS_PER_CORE} × the {_cores()} "
                         "cores of this machine; 0: automatic)")


# Memory of a run per grain by backend [B]: the native engine measured 1.1–1.3 kB a grain
# (state, Verlet list, per-pair buffers, spring–slider history), then the per-sample copies,
# the checkpoint arrays and the snapshot and picture buffers; YADE and LAMMPS keep much more
# per body and interaction (a generous guess, not measured).
BYTES_PER_GRAIN = {"native": 4096, "yade": 16384, "lammps": 16384}
BASE_BYTES = 400 * 2**20   # interpreter, numpy, matplotlib, the native module


def machine_memory() -> int | None:
    """This machine's memory [B]: MemTotal, or the cgroup's limit when lower; None unknown."""
    have = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    have = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < (have or 2**62):
            have = int(text)
    return have


def _gb(b):
    return f"{b / 2**30:.1f} GiB" if b >= 2**30 else f"{b / 2**20:.0f} MiB"


def schema_markdown() -> str:
    """The schema as a Markdown table (docs/config.md: scripts/make_docs.py writes it there)."""
    rows = ["| key | default | rule | meaning |", "|---|---|---|---|"]
    for sec, fields in SCHEMA.items():
        for k, f in fields.items():
            rows.append(f"| `{sec}.{k}` | `{json.dumps(f.default)}` | {f.rule} | {f.doc} |")
    for sec, subs in SUBTABLES.items():
        rows.append(f"| `{sec}.<{'|'.join(subs)}>.<{'|'.join(CONTACT_KEYS)}>` | `[contact]` value | as in [contact] | per pair kind / per wall override |")
    return "\n".join(rows)
