"""The project's documentation (docs/) covers the code: every config key, every column of
every file the writers emit, every command and option, the Python API; the generated
tables equal what the code generates; no reference to a document users do not have; every
link between the documents resolves. Fast: no simulation (a few measurement calls on
synthetic grains)."""
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drumdem import docs

from _shared import ROOT, TINY_TOML
DOCS = ROOT / "docs"
DOC_FILES = ("physics.md", "config.md", "commands.md", "run_folder.md", "api.md")


def read(name):
    return (DOCS / name).read_text(encoding="utf-8")


def sections(text, level=2):
    """Heading text → section body (up to the next heading of this level or higher)."""
    marks = list(re.finditer(rf"^(#{{1,{level}}}) (.+)$", text, re.M))
    out = {}
    for i, m in enumerate(marks):
        end = marks[i + 1].start() if i + 1 < len(marks) else len(text)
        out[m.group(2).strip()] = text[m.end():end]
    return out


def table_names(text):
    """The backticked names in the first cell of the table rows of ``text``."""
    return set(re.findall(r"^\| `([^`]+)` \|", text, re.M))


def backticked(text):
    return set(re.findall(r"`([^`\n]+)`", text))


def test_docs_exist():
    for name in DOC_FILES:
        assert (DOCS / name).is_file(), name


def test_generated_parts_are_current():
    problems = docs.stale()
    assert not problems, "\n".join(problems) + "\n(run scripts/make_docs.py and commit docs/)"


def test_config_table_is_the_schema():
    from drumdem.config import schema_markdown

    assert docs.blocks(read("config.md"))["config-table"] == schema_markdown()


def test_every_config_key_documented():
    from drumdem.config import CONTACT_KEYS, SCHEMA, SUBTABLES

    names = table_names(read("config.md"))
    for sec, fields in SCHEMA.items():
        for key in fields:
            assert f"{sec}.{key}" in names, f"{sec}.{key} not in docs/config.md"
    text = read("config.md")
    for sec, subs in SUBTABLES.items():
        for sub in subs:
            assert f"[{sec}.{sub}]" in text, f"[{sec}.{sub}] not in docs/config.md"
    for key in CONTACT_KEYS:
        assert f"`{key}`" in text


def test_study_file_documented():
    from drumdem.study import DEFAULT_FIGURES, FIGURES, STUDY_KEYS

    sec = sections(read("config.md"))["Study files"]
    names = table_names(sec)
    for key in STUDY_KEYS:
        assert key in names, f"[study] {key} not in docs/config.md, Study files"
    for fig, opts in FIGURES.items():
        assert fig in names, f"figure {fig} not in docs/config.md"
        row = next(line for line in sec.splitlines() if line.startswith(f"| `{fig}` |"))
        for opt in opts:
            assert f"`{opt}`" in row, f"option {opt} of figure {fig} not documented"
    for fig in DEFAULT_FIGURES:
        assert f"`{fig}`" in sec.split("The default figures are", 1)[1].split(".")[0]


# -- the run folder --------------------------------------------------------------------------------
def _header(path):
    return tuple(Path(path).read_text(encoding="utf-8").splitlines()[0].split(","))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """Headers and VTU arrays of the files the writers emit, from synthetic grains."""
    from drumdem.measure import FlowField, FreeSurfaceProfile, flowing_layer
    from drumdem.output import write_drum_vtu, write_flow_csv, write_profile_csv, write_series_csv, \
        write_surface_xz_csv, write_vtu
    from drumdem.protocol import SERIES_KEYS

    tmp = tmp_path_factory.mktemp("writers")
    d, R, L = 0.008, 0.08, 0.024
    rng = np.random.default_rng(3)
    n = 400
    x = rng.uniform(-R + d, R - d, n)
    y = rng.uniform(-R + d, 0.3 * x, n)
    pos = np.column_stack([x, y, rng.uniform(d / 2, L - d / 2, n)])
    rad = np.full(n, d / 2)
    vel = np.column_stack([-0.1 * (y + R), 0.05 * x, np.zeros(n)])
    prof = FreeSurfaceProfile(R, L, bin_width=d)
    flow = FlowField(R, L, cell_size=d)
    for _ in range(2):
        prof.accumulate(pos, rad)
        flow.accumulate(pos, rad, vel)
    write_profile_csv(tmp / "profile.csv", prof)
    write_surface_xz_csv(tmp / "surface_xz.csv", prof)
    layer = flowing_layer(flow, prof.x, prof.y, L=L)
    write_flow_csv(tmp / "flow.csv", flow, layer)
    write_series_csv(tmp / "timeseries.csv", np.zeros((2, len(SERIES_KEYS))), SERIES_KEYS, 1.0)
    write_vtu(tmp / "grains.vtu", pos, rad, vel, angular_velocities=vel, masses=rad, contact_count=np.ones(n),
              contact_force=vel, field={"TimeValue": 1.0, "drum_angle": 0.5, "rotations": 0.08, "sample": 3})
    write_drum_vtu(tmp / "drum.vtu", R, L, time=1.0)
    heads = {name: _header(tmp / name) for name in
             ("profile.csv", "surface_xz.csv", "flow.csv", "flow_layer.csv", "timeseries.csv")}
    arrays = set()
    for name in ("grains.vtu", "drum.vtu"):
        # the XML head of the file (VTK appends the binary data after it)
        arrays |= set(re.findall(r'Name="([^"]+)"', (tmp / name).read_bytes().decode("latin-1")))
    heads["vtu"] = tuple(sorted(arrays - {"Points", "connectivity", "offsets", "types"}))
    return heads


def test_writers_emit_their_column_tuples(written):
    from drumdem.output import FLOW_CSV_COLUMNS, LAYER_CSV_COLUMNS, PROFILE_CSV_COLUMNS, \
        SURFACE_XZ_CSV_COLUMNS
    from drumdem.protocol import SERIES_KEYS

    assert written["profile.csv"] == PROFILE_CSV_COLUMNS
    assert written["surface_xz.csv"] == SURFACE_XZ_CSV_COLUMNS
    assert written["flow.csv"] == FLOW_CSV_COLUMNS
    assert written["flow_layer.csv"] == LAYER_CSV_COLUMNS
    assert written["timeseries.csv"] == ("t", "rotations") + SERIES_KEYS[1:]


@pytest.mark.parametrize("name", ["profile.csv", "surface_xz.csv", "flow.csv", "flow_layer.csv",
                                  "timeseries.csv"])
def test_every_csv_column_documented(written, name):
    sec = sections(read("run_folder.md"))[name]
    missing = [c for c in written[name] if c not in table_names(sec)]
    assert not missing, f"columns of {name} not in docs/run_folder.md ({name}): {missing}"


def test_every_vtu_array_documented(written):
    sec = sections(read("run_folder.md"))["Snapshots"]
    missing = [a for a in written["vtu"] if a not in table_names(sec)]
    assert not missing, f"VTU arrays not in docs/run_folder.md (Snapshots): {missing}"


def test_every_summary_column_documented(tmp_path):
    from drumdem.study import SUMMARY_COLUMNS, Study, summarize

    sec = sections(read("run_folder.md"), level=3)["summary.csv"]
    names = table_names(sec)
    missing = [c for c in SUMMARY_COLUMNS if c not in names]
    assert not missing, f"summary.csv columns not in docs/run_folder.md: {missing}"
    # what summarize writes: SUMMARY_COLUMNS with the swept keys after the first three
    raw = tomllib.loads(TINY_TOML.read_text())
    raw["study"] = {"name": "docs", "grid": {"run.seed": [1, 2]}, "figures": []}
    summarize(Study(raw), tmp_path, log=lambda m: None)
    header = _header(tmp_path / "summary.csv")
    assert header == SUMMARY_COLUMNS[:3] + ("run.seed",) + SUMMARY_COLUMNS[3:]


def test_every_run_folder_file_listed():
    files = sections(read("run_folder.md"))["Files"]
    for f in ("run.json", "config.json", "profile.csv", "surface_xz.csv", "flow.csv", "flow_layer.csv",
              "timeseries.csv", "snapshots.pvd", "drum.pvd", "side_view.png", "profile.png",
              "steady_state.png", "checkpoint.npz", ".lock", "study.log"):
        assert f in backticked(files), f


# -- commands --------------------------------------------------------------------------------------
def test_every_command_and_option_documented():
    text = read("commands.md")
    have = docs.blocks(text)
    heads = sections(text, level=3)
    for name, (parser, _) in docs.commands().items():
        key = ("command " + name).strip()
        assert key in have, f"./drumdem {name}: no generated part in docs/commands.md"
        if name:
            assert f"`./drumdem {name}`" in heads, f"no section `./drumdem {name}` in docs/commands.md"
        block = have[key]
        for a in docs.options(parser):
            for s in a.option_strings or [a.dest]:
                assert re.search(rf"`{re.escape(s)}[ `]", block), f"./drumdem {name} {s} not documented"


def test_help_texts_cite_no_external_document():
    from drumdem.config import SCHEMA

    for name, (parser, _) in docs.commands().items():
        text = parser.format_help()
        assert "SPEC" not in text and "§" not in text, f"./drumdem {name} --help cites SPEC"
    for sec, fields in SCHEMA.items():
        for key, f in fields.items():
            assert "SPEC" not in f.doc + f.rule and "§" not in f.doc, f"{sec}.{key}"


def test_status_columns_documented():
    from drumdem.status import COLUMNS

    sec = sections(read("commands.md"))["`./drumdem run`"]
    missing = [c for c in COLUMNS if c not in table_names(sec)]
    assert not missing, missing


def test_validate_checks_documented():
    from drumdem.validate import CHECKS

    sec = sections(read("commands.md"))["`./drumdem validate`"]
    patterns = [re.compile(re.escape(t).replace(re.escape("<pair>"), r"\w+") + "$") for t in backticked(sec)]
    missing = [n for n, _ in CHECKS if not any(p.match(n) for p in patterns)]
    assert not missing, f"checks not in docs/commands.md (validate): {missing}"


# -- the Python API --------------------------------------------------------------------------------
def test_api_documented():
    import drumdem
    from drumdem.api import Profile, RunResult, Table

    text = read("api.md")
    names = backticked(text)
    for name in drumdem.__all__:
        assert f"drumdem.{name}" in names, f"drumdem.{name} not in docs/api.md"
    for cls in (RunResult, Profile, Table):
        for attr in dir(cls):
            if attr.startswith("_") or attr in ("get", "items", "keys", "values"):  # Mapping's own
                continue
            assert re.search(rf"`(\w+\.)?{attr}[`(]", text), f"{cls.__name__}.{attr} not in docs/api.md"


def test_top_level_names_resolve():
    import drumdem

    for name in drumdem.__all__:
        assert getattr(drumdem, name) is not None
    assert set(drumdem.__all__) <= set(dir(drumdem))
    with pytest.raises(AttributeError):
        drumdem.no_such_name  # noqa: B018


# -- the documents themselves ---------------------------------------------------------------------
ALL_DOCS = sorted(p.name for p in DOCS.glob("*.md"))


@pytest.mark.parametrize("name", ALL_DOCS)
def test_docs_cite_no_external_document(name):
    text = read(name)
    for bad in (r"\bSPEC\b", "§", r"\b[Ii]ssue \d", r"shared/"):
        assert not re.search(bad, text), f"docs/{name} cites a document users do not have ({bad})"


def test_readme_cites_no_spec():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "SPEC" not in text and "§" not in text
    assert "## Documentation" in text


def test_results_readmes_cite_no_external_document():
    for path in sorted((ROOT / "results").rglob("README.md")):
        text = path.read_text(encoding="utf-8")
        for bad in (r"\bSPEC\b", "§", r"\b[Ii]ssue \d", r"shared/"):
            assert not re.search(bad, text), f"{path.relative_to(ROOT)} cites a document users do not have ({bad})"


def _slug(heading):
    """The anchor GitHub gives a heading."""
    h = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return h.replace(" ", "-")


def test_links_resolve():
    files = {name: read(name) for name in ALL_DOCS}
    files["../README.md"] = (ROOT / "README.md").read_text(encoding="utf-8")
    anchors = {name: {_slug(m) for m in re.findall(r"^#+ (.+)$", text, re.M)} for name, text in files.items()}
    for name, text in files.items():
        here = ROOT if name == "../README.md" else DOCS
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (here / path).resolve() if path else (DOCS / name).resolve()
            assert dest.exists(), f"{name}: link to {target}: no such file"
            if anchor and dest.suffix == ".md":
                key = "../README.md" if dest == (ROOT / "README.md").resolve() else dest.name
                assert anchor in anchors.get(key, set()), f"{name}: link to {target}: no such heading"
