"""A study: a series of runs expanded from one study file, run locally or on a Dask
cluster, resumable, summarised against the Λ model (docs/commands.md, study;
the study file: docs/config.md; the study folder: docs/run_folder.md).

The config object flows  study file → resolved run config (one per point) → run folder
(``protocol.run``) → run.json, profile.csv, flow.csv, flow_layer.csv → summary → figures.
Each stage reads only what the previous one wrote:

- :mod:`.expansion`: the study file parsed and expanded into validated points, their
  labels, slugs and run folders;
- :mod:`.runner`: each point run (locked, resumable) in local worker processes or on Dask;
- :mod:`.summary`: summary.csv and summary.json, every number (joint fit, β, collapse,
  stiffness, Eq. 1, group comparisons) whether or not figures are drawn;
- :mod:`.figures`: the figures, drawn from the summary's numbers and the runs' data.

A study file is a run config (any schema table: [drum], [time], ...) plus a ``[study]``
table::

    [study]
    name = "fig4"                   # results/<name>/ by default; letters, digits, . _ -
    description = "..."
    base = "default.toml"           # optional run config to start from (relative path)
    jobs = 2                        # parallel runs (default 1)
    threads = 1                     # threads per run (0: the engine's choice)
    figures = ["side_views", {name = "fig4_series", series = "Lambda"}, "s_vs_lambda"]

    [study.grid]                    # cartesian product of these lists
    "walls.plates.mu" = [0.3, 0.0]

    [study.zip]                     # lists of equal length, taken together
    "drum.L_over_d" = [5, 10]       # ([[study.zip]] tables: several zipped groups)
    "drum.omega" = [0.2, 0.8]

    [study.labels]                  # optional display names
    "walls.plates.mu" = ["frictional plates", "frictionless plates"]  # one per value
    "drum.L_over_d" = "L/d"                                            # or a name
"""
from __future__ import annotations

from ..fit import JointFit, joint_fit
from .expansion import (CHECKPOINT, DEFAULT_FIGURES, FIGURES, RUN_JSON, STUDY_KEYS, Study, StudyPoint,
                        _sanitize)  # noqa: F401 (re-exported)
from .runner import LOCK, RUN_LOG, STATUS_EVERY, lock_holder, point_status, run_point, run_study
from .summary import SUMMARY_COLUMNS, current_summary, group_comparison, summarize, summary_inputs

__all__ = ["Study", "StudyPoint", "JointFit", "joint_fit", "run_point", "run_study", "lock_holder",
           "point_status", "summarize", "current_summary", "summary_inputs", "FIGURES", "DEFAULT_FIGURES", "SUMMARY_COLUMNS", "STUDY_KEYS",
           "RUN_JSON", "CHECKPOINT", "LOCK", "RUN_LOG", "STATUS_EVERY", "group_comparison"]
