"""Study expansion: a study file (a run config plus a ``[study]`` table) expanded into
validated points, their labels, folder slugs and run folders (docs/config.md, study files).

Expansion: base ← the study file's tables ← ``--set`` ← each point's values; every point is
a validated :class:`RunConfig` before anything runs (an error names the file, the point and
the key). Points are the product grid × zip groups, in file order, the last varying fastest.

Run folders: ``<root>/<slug>-<hash>``, root ``results/<name>`` or ``--out``; the slug is the
swept values (``L_over_d=05_omega=0.2``: short key names, numbers of one key padded to one
width so they sort), the hash :meth:`RunConfig.hash` (physics and protocol only). A run folder
found under another slug but the same hash is reused.
"""
from __future__ import annotations

import copy
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..config import RunConfig, deep_update, flatten, load_toml
from ..errors import InputError

__all__ = ["Study", "StudyPoint", "STUDY_KEYS", "FIGURES", "DEFAULT_FIGURES", "RUN_JSON", "CHECKPOINT"]

STUDY_KEYS = ("name", "description", "base", "grid", "zip", "jobs", "threads", "labels", "figures", "reuse")

# figure name → option → (type, default); every figure skips (with a note) when the study
# has nothing it can draw.
FIGURES: dict[str, dict[str, tuple]] = {
    "side_views": {"columns": (int, None)},
    "paper_panels": {"file": (str, None), "panels": (list, None), "captions": (list, None), "title": (str, None)},
    "fig4_series": {"series": (str, "Lambda")},
    "fig5_collapse": {"tolerance": (float, 0.005)},
    "s_vs_lambda": {"lambda_max": (float, None)},
    "eq1": {},
    "stiffness": {"reference": (int, 0), "error": (str, "sem")},
    "groups": {"by": (str, "time.stiffness"), "within": (str, None), "reference": (float, None)},
}
DEFAULT_FIGURES = ("side_views", "fig4_series", "s_vs_lambda", "eq1")

RUN_JSON = "run.json"
CHECKPOINT = "checkpoint.npz"
def _format_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v.is_integer() and abs(v) < 1e15:
            return str(int(v))
        return repr(v)
    return str(v)


def _sanitize(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9._=+-]+", "-", text)
    return re.sub(r"-{2,}", "-", s).strip("-") or "x"


def _padded(values: list) -> list[str]:
    """Numbers of one key with their integer parts zero-padded to one width, so folders sort
    in numeric order (5, 10 → 05, 10). Negative or exponent forms are left as they are."""
    texts = [_format_value(v) for v in values]
    plain = [isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0
             and re.fullmatch(r"\d+(\.\d+)?", t) is not None for v, t in zip(values, texts)]
    if not all(plain):
        return texts
    width = max(len(t.split(".")[0]) for t in texts)
    return [t.split(".")[0].zfill(width) + (("." + t.split(".")[1]) if "." in t else "") for t in texts]


def _short_names(keys: list[str]) -> dict[str, str]:
    """Readable, unique names of swept keys: 'drum.L_over_d' → 'L_over_d',
    'walls.plates.mu' → 'plates.mu'; the full key where shorter ones would collide."""
    def short(k, extra=0):
        parts = k.split(".")
        n = (2 if len(parts) >= 3 else 1) + extra
        return ".".join(parts[-n:])
    names = {k: short(k) for k in keys}
    for extra in (1, 2, 3):
        clash = {n for n in names.values() if list(names.values()).count(n) > 1}
        if not clash:
            break
        names = {k: (short(k, extra) if n in clash else n) for k, n in names.items()}
    return names


@dataclass(frozen=True)
class StudyPoint:
    """One run of a study: its swept values, display label, folder slug and resolved
    config."""

    index: int
    values: tuple            # ((dotted key, value), ...) in the order of the study's axes
    label: str
    slug: str
    config: RunConfig = field(repr=False, compare=False)

    @property
    def hash(self) -> str:
        return self.config.hash()

    @property
    def folder_name(self) -> str:
        return f"{self.slug}-{self.hash}"

    def value(self, key):
        """A swept value, a config value ('drum.omega') or a derived one ('Lambda', 'N',
        'Fr')."""
        for k, v in self.values:
            if k == key:
                return v
        if key == "Lambda":
            return self.config.lam()
        if key == "Fr":
            return self.config.froude()
        if key == "N":
            return self.config.grain_count()
        return self.config.get(key)


class Study:
    """A parsed and expanded study file. ``points`` are validated run configs."""

    def __init__(self, raw: dict, path=None, overrides=()):
        self.path = Path(path) if path is not None else None
        where = str(self.path) if self.path else "study"
        self._where = where
        raw = copy.deepcopy(raw)
        st = raw.pop("study", None)
        if st is None:
            raise InputError(f"{where}: [study]", None, "a study file needs a [study] table "
                             "(name, grid and/or zip, ...); a plain run config goes to ./drumdem run")
        if not isinstance(st, dict):
            raise InputError(f"{where}: study", st, "must be a table")
        for k in st:
            if k not in STUDY_KEYS:
                raise InputError(f"{where}: study.{k}", st[k], f"unknown key (known: {', '.join(STUDY_KEYS)})")
        self.table = st

        name = st.get("name", self.path.stem if self.path else None)
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", name):
            raise InputError(f"{where}: study.name", name, "must be a string of letters, digits, '.', '_', '-'")
        self.name = name
        self.description = st.get("description", "")
        if not isinstance(self.description, str):
            raise InputError(f"{where}: study.description", self.description, "must be a string")
        self.jobs = self._int(st, "jobs", 1, 1)
        self.threads = self._int(st, "threads", None, 0)
        self.reuse = self._reuse(st.get("reuse", []))

        # base ← the study file's own tables ← --set
        merged: dict = {}
        if "base" in st:
            base = st["base"]
            if not isinstance(base, str):
                raise InputError(f"{where}: study.base", base, "must be a path (string)")
            bpath = Path(base)
            if not bpath.is_absolute() and self.path is not None:
                bpath = self.path.parent / bpath
            if not bpath.is_file():
                raise InputError(f"{where}: study.base", base, f"file not found ({bpath})")
            merged = load_toml(bpath)
            merged.pop("study", None)
            self.base_path = bpath
        else:
            self.base_path = None
        deep_update(merged, raw)
        self.overrides = list(overrides)

        # axes: each grid key alone, each zip group together
        axes: list[list[tuple]] = []      # axis → list of value tuples ((key, value), ...)
        seen: set = set()

        def check_list(kind, key, vals):
            if not isinstance(vals, list) or not vals:
                raise InputError(f"{where}: study.{kind}.{key}", vals, "must be a non-empty list of values")
            for v in vals:
                if isinstance(v, (dict, list)):
                    raise InputError(f"{where}: study.{kind}.{key}", v,
                                     "values must be numbers, strings or true/false")
            if key in seen:
                raise InputError(f"{where}: study.{kind}.{key}", vals, "is swept twice")
            seen.add(key)

        grid = st.get("grid", {})
        if not isinstance(grid, dict):
            raise InputError(f"{where}: study.grid", grid, "must be a table of key = [values]")
        for key, vals in flatten(grid):
            check_list("grid", key, vals)
            axes.append([((key, v),) for v in vals])
        zips = st.get("zip", [])
        if isinstance(zips, dict):
            zips = [zips] if zips else []
        if not isinstance(zips, list) or not all(isinstance(z, dict) for z in zips):
            raise InputError(f"{where}: study.zip", zips, "must be a table (or [[study.zip]] tables) "
                             "of key = [values], lists of equal length")
        for gi, group in enumerate(zips):
            items = flatten(group)
            for key, vals in items:
                check_list("zip", key, vals)
            lengths = {key: len(vals) for key, vals in items}
            if len(set(lengths.values())) > 1:
                raise InputError(f"{where}: study.zip", lengths, "zipped lists must have equal lengths")
            if items:
                n = len(items[0][1])
                axes.append([tuple((key, vals[i]) for key, vals in items) for i in range(n)])
        self.swept = [k for axis in axes for k, _ in axis[0]]
        for key, _ in self.overrides:
            if key in self.swept:
                raise InputError("--set", key, "is swept by the study; change the study file instead")

        self.labels = self._labels(st.get("labels", {}), grid, zips)
        self.figures = self._figures(st.get("figures", list(DEFAULT_FIGURES)))

        # points
        shorts = _short_names(self.swept)
        combos = list(itertools.product(*axes)) if axes else [()]
        values_per_point = [tuple(kv for part in combo for kv in part) for combo in combos]
        texts: dict[str, dict] = {}
        for key in self.swept:
            col = [dict(vals)[key] for vals in values_per_point]
            uniq = list(dict.fromkeys((type(v).__name__, v) for v in col))
            padded = _padded([v for _, v in uniq])
            texts[key] = {u: t for u, t in zip(uniq, padded)}
        try:
            RunConfig(merged, self.overrides)
            base_error = None
        except InputError as err:
            base_error = err
        self.points: list[StudyPoint] = []
        for i, vals in enumerate(values_per_point):
            if vals:
                slug = "_".join(f"{shorts[k]}={texts[k][(type(v).__name__, v)]}" for k, v in vals)
            else:
                slug = self.name
            slug = _sanitize(slug)[:120]
            label = self._point_label(vals, shorts) or self.name
            try:
                cfg = RunConfig(merged, [*self.overrides, *vals, ("run.name", f"{self.name}/{slug}")])
            except InputError as err:
                if base_error is not None and base_error.key == err.key and err.key not in dict(vals):
                    raise InputError(f"{where}: {err.key}", err.value, err.rule) from None
                raise InputError(f"{where}: point {i} ({slug}): {err.key}", err.value, err.rule) from None
            self.points.append(StudyPoint(i, vals, label, slug, cfg))
        hashes: dict[str, int] = {}
        for p in self.points:
            if p.hash in hashes:
                q = self.points[hashes[p.hash]]
                raise InputError(f"{where}: point {p.index} ({p.slug})", p.hash,
                                 f"gives the same physics as point {q.index} ({q.slug}): "
                                 "only output/engine settings differ, nothing to compare")
            hashes[p.hash] = p.index
        self._check_figure_options()

    # -- parsing helpers -----------------------------------------------------------------
    def _int(self, st, key, default, minimum):
        v = st.get(key, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise InputError(f"{self._where}: study.{key}", v, f"must be an integer >= {minimum}")
        return v

    def _labels(self, table, grid, zips):
        if not isinstance(table, dict):
            raise InputError(f"{self._where}: study.labels", table, "must be a table")
        lengths = {k: len(v) for k, v in flatten(grid)}
        for z in zips:
            lengths.update({k: len(v) for k, v in flatten(z)})
        names, per_value = {}, {}
        for key, lab in flatten(table):
            if key not in lengths:
                raise InputError(f"{self._where}: study.labels.{key}", lab,
                                 f"is not a swept key (swept: {', '.join(lengths) or 'none'})")
            if isinstance(lab, str):
                names[key] = lab
            elif isinstance(lab, list) and all(isinstance(s, str) for s in lab):
                if len(lab) != lengths[key]:
                    raise InputError(f"{self._where}: study.labels.{key}", lab,
                                     f"needs one label per value ({lengths[key]})")
                per_value[key] = lab
            else:
                raise InputError(f"{self._where}: study.labels.{key}", lab,
                                 "must be a name (string) or a list of one label per value")
        # map value → label through the value lists of the grid/zip
        value_labels = {}
        sources = flatten(grid) + [kv for z in zips for kv in flatten(z)]
        for key, vals in sources:
            if key in per_value:
                value_labels[key] = {(type(v).__name__, v): lab for v, lab in zip(vals, per_value[key])}
        return {"names": names, "values": value_labels}

    def _point_label(self, vals, shorts):
        parts = []
        for k, v in vals:
            vl = self.labels["values"].get(k)
            if vl is not None:
                lab = vl[(type(v).__name__, v)]
                if lab:
                    parts.append(lab)
            else:
                parts.append(f"{self.labels['names'].get(k, shorts[k])}={_format_value(v)}")
        return ", ".join(parts)

    def _reuse(self, spec):
        """Folders of other studies whose runs this study reads where they are (same config
        hash) and never runs itself; relative paths are taken from the current directory,
        as --out is."""
        if not isinstance(spec, list) or not all(isinstance(x, str) and x for x in spec):
            raise InputError(f"{self._where}: study.reuse", spec, "must be a list of study folders (strings)")
        out = []
        for k, x in enumerate(spec):
            path = Path(x)
            if not path.is_dir():
                raise InputError(f"{self._where}: study.reuse[{k}]", x, "is not a folder (a study folder "
                                 "such as results/paper40, relative to the current directory)")
            out.append(path)
        return out

    def _figures(self, spec):
        if not isinstance(spec, list):
            raise InputError(f"{self._where}: study.figures", spec,
                             f"must be a list of figure names or {{name = ..., option = ...}} tables "
                             f"(known: {', '.join(FIGURES)})")
        out = []
        for i, item in enumerate(spec):
            opts = {}
            if isinstance(item, dict):
                opts = dict(item)
                item = opts.pop("name", None)
            if item not in FIGURES:
                raise InputError(f"{self._where}: study.figures[{i}]", item,
                                 f"unknown figure (known: {', '.join(FIGURES)})")
            known = FIGURES[item]
            resolved = {k: d for k, (_, d) in known.items()}
            for k, v in opts.items():
                if k not in known:
                    raise InputError(f"{self._where}: study.figures[{i}].{k}", v,
                                     f"unknown option of {item} (known: {', '.join(known) or 'none'})")
                kind = known[k][0]
                if kind is float and isinstance(v, int) and not isinstance(v, bool):
                    v = float(v)
                if isinstance(v, bool) or not isinstance(v, kind):
                    raise InputError(f"{self._where}: study.figures[{i}].{k}", v, f"must be a {kind.__name__}")
                resolved[k] = v
            out.append((item, resolved))
        return out

    def _check_figure_options(self):
        for i, (name, opts) in enumerate(self.figures):
            if name == "fig4_series":
                try:
                    self.points[0].value(opts["series"])
                except (KeyError, TypeError):
                    raise InputError(f"{self._where}: study.figures[{i}].series", opts["series"],
                                     "must be 'Lambda', 'N', 'Fr' or a config key like drum.L_over_d") from None
            if name == "paper_panels":
                self._check_paper_panels(i, opts)
            if name == "stiffness":
                if opts["error"] not in ("sem", "std"):
                    raise InputError(f"{self._where}: study.figures[{i}].error", opts["error"], "one of sem, std")
                if not 0 <= opts["reference"] < len(self.points):
                    raise InputError(f"{self._where}: study.figures[{i}].reference", opts["reference"],
                                     f"must be a point index 0..{len(self.points) - 1}")

    def _check_paper_panels(self, i, opts):
        where = f"{self._where}: study.figures[{i}]"
        file, panels, captions = opts["file"], opts["panels"], opts["captions"]
        if not file or not file.endswith(".png") or "/" in file or "\\" in file or file.startswith("."):
            raise InputError(f"{where}.file", file, "must be a plain file name ending in .png")
        if not panels:
            raise InputError(f"{where}.panels", panels, "must be a non-empty list of point indices or texts")
        for k, entry in enumerate(panels):
            ok = isinstance(entry, str) or (isinstance(entry, int) and not isinstance(entry, bool)
                                             and 0 <= entry < len(self.points))
            if not ok:
                raise InputError(f"{where}.panels[{k}]", entry,
                                 f"must be a point index 0..{len(self.points) - 1} or a text for a case not run")
        if captions is not None and (len(captions) != len(panels) or not all(isinstance(c, str) for c in captions)):
            raise InputError(f"{where}.captions", captions, f"must be {len(panels)} texts, one per panel")

    @classmethod
    def from_file(cls, path, overrides=()):
        return cls(load_toml(path), path, overrides)

    # -- folders -------------------------------------------------------------------------
    def default_root(self) -> Path:
        """results/<name> for the native engine, results/<name>-<backend> for another one:
        the summaries and figures of two engines never share a folder."""
        backends = {p.config["run"]["backend"] for p in self.points}
        tag = "" if backends == {"native"} else "-" + "-".join(sorted(backends))
        return Path("results") / f"{self.name}{tag}"

    def folder(self, point: StudyPoint, root) -> Path:
        """The point's run folder: <root>/<slug>-<hash>, or an existing folder of another
        slug with the same config hash (a renamed axis or label does not rerun anything), or
        the run of the same hash in a study folder of study.reuse."""
        root = Path(root)
        canonical = root / point.folder_name
        if canonical.exists():
            return canonical
        others = {p.folder_name for p in self.points}
        for cand in sorted(root.glob(f"*-{point.hash}")) if root.is_dir() else ():
            if cand.is_dir() and cand.name not in others and \
                    ((cand / RUN_JSON).exists() or (cand / CHECKPOINT).exists()):
                return cand
        for other in self.reuse:  # the same run made (or being made) by another study
            for cand in sorted(other.glob(f"*-{point.hash}")):
                if cand.is_dir() and ((cand / RUN_JSON).exists() or (cand / CHECKPOINT).exists()):
                    return cand
        return canonical

    @staticmethod
    def reused(folder, root) -> bool:
        """Whether a point's folder belongs to another study (study.reuse): read, never run."""
        return Path(folder).parent.resolve() != Path(root).resolve()

    @staticmethod
    def folder_label(folder, root) -> str:
        """The folder as the summary names it: its name, or its path when it is another study's."""
        return str(folder) if Study.reused(folder, root) else Path(folder).name


# =========================================================================================
