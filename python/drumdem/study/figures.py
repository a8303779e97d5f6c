"""A study's figures (docs/run_folder.md, a study folder), drawn from the numbers
:mod:`drumdem.study.summary` computed (each drawer gets the figure's numbers and its plot
data) and from the runs' saved data (profile.csv, flow.csv, flow_layer.csv): no number of
the summary is computed here, and no picture of a run is reused.
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from ..fileio import number_or_none, read_csv_columns
from ..metrics import _common_grid, _on_grid
from ..output import pyplot, save_png

__all__ = ["DRAWERS", "side_views_figure", "side_view_fields"]

_plt = pyplot


def _savefig(fig, path):
    save_png(fig, path, bbox_inches="tight")
    return str(Path(path).name)


def _reduced_axes(ax):
    """The drum in reduced units: unit circle, equal aspect, x̃ and ỹ labels."""
    _circle(ax)
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_aspect("equal")
    ax.set_xlabel(r"$\tilde x = x/R$")
    ax.set_ylabel(r"$\tilde y = y/R$")


def _circle(ax, **kw):
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(np.cos(t), np.sin(t), **{"color": "0.6", "lw": 0.8, **kw})


def _colours(values):
    """One colour per run from a numeric series (viridis) or categories (tab10)."""
    plt = _plt()
    try:
        v = np.array([float(x) for x in values])
        if np.ptp(v) > 0:
            return [plt.cm.viridis(0.85 * (x - v.min()) / np.ptp(v)) for x in v]
        return [plt.cm.viridis(0.4)] * len(v)
    except (TypeError, ValueError):
        cats = list(dict.fromkeys(map(str, values)))
        return [plt.cm.tab10(cats.index(str(x)) % 10) for x in values]



def side_view_fields(runs):
    """The mean speed field of each run from its flow.csv (velocity averaged over z and
    time, docs/run_folder.md): {point index: (x cell edges /R, y cell edges /R, speed [m/s]
    per cell, NaN where empty)}, and the one colour scale (vmin, vmax) [m/s] shared by all
    of them (0 to the largest 99th percentile of the runs' cell speeds)."""
    fields, tops = {}, []
    for r in runs:
        path = r.folder / "flow.csv"
        if not path.is_file():
            continue
        c = read_csv_columns(path)
        xs, ys = np.unique(c["x_over_R"]), np.unique(c["y_over_R"])
        speed = np.full((ys.size, xs.size), np.nan)
        ix, iy = np.searchsorted(xs, c["x_over_R"]), np.searchsorted(ys, c["y_over_R"])
        v = np.hypot(c["vx"], c["vy"])
        v[~(c["count"] > 0)] = np.nan
        speed[iy, ix] = v
        fields[r.point.index] = (_edges(xs), _edges(ys), speed)
        finite = v[np.isfinite(v)]
        if finite.size:
            tops.append(float(np.percentile(finite, 99)))
    vmax = max(tops) if tops and max(tops) > 0 else 1.0
    return fields, (0.0, vmax)


def _edges(centres):
    if centres.size < 2:
        return np.array([centres[0] - 0.5, centres[0] + 0.5]) if centres.size else centres
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def side_views_figure(ctx, columns=None, panels=None, captions=None, title=None):
    """Fig. 2-like side views side by side, drawn from each run's data: its mean speed
    field (flow.csv) on one colour scale shared by every panel (one colour bar), the
    measured surface (profile.csv) and the joint-fit model; a run without flow.csv shows
    its bed below the surface; runs not complete as empty panels. ``panels`` lays the views
    out as one of the paper's figures: each entry a point index, or a text standing for a
    case not run (an empty panel carrying it); ``captions`` one line per panel (what the
    paper shows there), under the panel letter. Returns (figure, the shared Normalize)."""
    import matplotlib.colors as mcolors

    plt = _plt()
    pts = {p.index: p for p in ctx.study.points}
    entries = list(pts) if panels is None else list(panels)
    byidx = {r.point.index: r for r in ctx.runs}
    fields, (vmin, vmax) = side_view_fields(ctx.runs)
    norm = mcolors.Normalize(vmin=vmin, vmax=vmax)
    n = len(entries)
    ncol = columns or min(n, 3)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 4.3 * nrow), dpi=120, squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    mesh = None
    xs = np.linspace(-1, 1, 401)
    for k, (ax, entry) in enumerate(zip(axes.flat, entries)):
        head = f"{chr(ord('a') + k)}) {captions[k]}\n" if captions else ""
        if isinstance(entry, str):  # a case of the paper not run here
            ax.set_title(head.rstrip(), fontsize=9)
            _empty_panel(ax, entry)
            continue
        p = pts[entry]
        run = byidx.get(p.index)
        ax.set_title(f"{head}{p.label}\nΛ={p.config.lam():.3f}", fontsize=9)
        if run is None:  # not complete: the same empty drum, with the run's state
            status = ctx.rows[p.index]["status"]
            _empty_panel(ax, {"todo": "not started", "partial": "in flight (checkpointed)",
                              "running": "in flight"}.get(status, status))
            continue
        prof = run.profile
        if p.index in fields:
            xe, ye, speed = fields[p.index]
            mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(speed), norm=norm, cmap="viridis",
                                 shading="flat", rasterized=True)
        else:
            wall = np.sqrt(np.clip(1 - prof.x ** 2, 0, 1))
            ax.fill_between(prof.x, -wall, np.minimum(prof.y, wall), color="tan", alpha=0.6, lw=0)
        ax.plot(prof.x, prof.y, "-", color="tab:red", lw=1.2, label="surface (slice)")
        _circle(ax, color="k")
        if ctx.jf is not None:
            ax.plot(xs, ctx.model_y(run, xs), "k--", lw=0.9, label="model")
        if panels is not None:
            ax.text(0.03, 0.97, _shape_text(ctx.rows[p.index]), ha="left", va="top", fontsize=7,
                    transform=ax.transAxes)
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_aspect("equal")
        ax.set_xlabel(r"$x/R$")
        ax.legend(fontsize=7, loc="lower right")
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axes.flat), label="mean speed [m/s] (flow.csv, one scale)", shrink=0.8)
    fig.suptitle(title or f"{ctx.study.name}: side views", fontsize=11)
    return fig, norm


def _empty_panel(ax, text):
    """A panel without a run: the drum's outline and a line saying why, laid out as the
    panels with a run (same limits and aspect, so the titles line up)."""
    _circle(ax, color="0.8")
    ax.text(0.5, 0.5, textwrap.fill(text, 30), ha="center", va="center", fontsize=8,
            transform=ax.transAxes)
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_aspect("equal")
    ax.axis("off")


def _shape_text(row):
    """The shape numbers of a run's summary row, as printed on a paper-layout panel."""
    def pm(key):
        v, e = row.get(key), row.get(f"{key}_err")
        if v is None:
            return "–"
        return f"{v:.3f}" + (f" ± {e:.3f}" if e is not None else "")
    # S with its block error (S_err, the spread of the instantaneous surface, would bury
    # an S of a few 0.001 under ± 0.01); a run recorded without results.shape has only S
    s_key = "S_blocks" if row.get("S_blocks") is not None else "S"
    return f"S = {pm(s_key)}\nfoot slope {pm('slope_foot')}\ntop slope {pm('slope_top')}"


def draw_side_views(ctx, numbers, plot, columns=None):
    fig, _ = side_views_figure(ctx, columns)
    return _savefig(fig, ctx.root / "side_views.png")


def draw_paper_panels(ctx, numbers, plot, file, panels, captions=None, title=None):
    """One of the paper's figures rebuilt from the study's runs: the side views in the
    paper's panel order with the paper's caption of each panel and our shape numbers."""
    fig, _ = side_views_figure(ctx, columns=len(panels), panels=panels, captions=captions, title=title)
    return _savefig(fig, ctx.root / file)


def draw_series(ctx, numbers, plot, series="Lambda"):
    """Fig. 4: ỹ(x̃) of each run coloured by the series value, with the model curve of each
    run's Λ for the study-wide (joint) μ_i, μ_w; right: the departure from the flat ground
    state ỹ0 + μ_i x̃, where the S shape shows."""
    plt = _plt()
    runs = ctx.runs
    vals = [r.point.value(series) for r in runs]
    cols = _colours(vals)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5.2), dpi=120)
    xs = np.linspace(-1, 1, 401)
    order = sorted(range(len(runs)), key=lambda i: (str(type(vals[i])), vals[i]))
    for i in order:
        r, c = runs[i], cols[i]
        pr = r.profile
        lab = f"{r.label} (Λ={r.lam:.3f})"
        ax.errorbar(pr.x, pr.y, yerr=np.nan_to_num(pr.sigma), fmt="o", ms=2.5, lw=0.6, capsize=1, color=c, label=lab)
        if ctx.jf is not None:
            k = ctx.index(r)
            ym = ctx.model_y(r, xs)
            ax.plot(xs, ym, "-", color=c, lw=1.2)
            flat = ctx.jf.y0[k] + ctx.jf.mu_i * pr.x
            ax2.plot(pr.x, pr.y - flat, "o", ms=2.5, color=c, label=lab)
            ax2.plot(xs, ym - (ctx.jf.y0[k] + ctx.jf.mu_i * xs), "-", color=c, lw=1.2)
    _reduced_axes(ax)
    ax.legend(fontsize=7, loc="upper left", title=f"series: {series}", title_fontsize=7)
    ax.set_title(f"{ctx.study.name}: free surface; lines: {ctx.jf_title()}", fontsize=8)
    ax2.axhline(0, color="0.6", lw=0.8)
    ax2.set_xlim(-1.0, 1.0)
    ax2.set_xlabel(r"$\tilde x$")
    ax2.set_ylabel(r"$\tilde y - (\tilde y_0 + \mu_i \tilde x)$")
    ax2.set_title("departure from the flat ground state (joint-fit μ_i, own ỹ0)", fontsize=8)
    return _savefig(fig, ctx.root / "fig4_series.png")


def draw_collapse(ctx, numbers, plot, tolerance=0.005):
    """Fig. 5: runs at equal Λ on one plot with the model curve; titles with the collapse
    numbers (spread against separation)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(plot), figsize=(6 * len(plot), 5.5), dpi=120, squeeze=False)
    markers = ["^", "s", "o", "D", "v", "P", "X"]
    xs = np.linspace(-1, 1, 401)
    for ax, grp in zip(axes.flat, plot):
        for j, r in enumerate(grp.runs):
            pr = r.profile
            # the measured shear constant a beside Λ: the model collapses equal Λ_a = Λ/√a
            sh = r.shear()
            meas = f", a={sh.a:.2f}, Λ_a={sh.lambda_a:.2f}" if sh else ""
            ax.errorbar(pr.x, pr.y, yerr=np.nan_to_num(pr.sigma), fmt=markers[j % len(markers)], ms=3.5,
                        mfc="none", lw=0.6, capsize=1, label=f"{r.label} (Λ={r.lam:.3f}{meas})")
        if grp.model is not None:
            ax.plot(xs, grp.model(xs, 0.0, grp.y0, follow_wall=True), "k-", lw=1.3,
                    label=f"model Λ={grp.lam:.3f}, {_frictions(ctx.jf.mu_i, grp.mu_w)}")
        if grp.flat is not None:
            ax.plot(*grp.flat, color="0.5", ls=":", lw=1.0, label="best flat surface")
        _reduced_axes(ax)
        ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"Λ = {grp.lam:.3f}: spread {grp.spread:.4f} R vs separation {grp.separation:.4f} R\n"
                     f"({grp.ref_text})", fontsize=8)
    return _savefig(fig, ctx.root / "fig5_collapse.png")


def _frictions(mu_i, mu_w) -> str:
    """'μ_i=…, μ_w=…' for a legend, said to be unphysical beside the numbers when either is
    negative (a fit of Eq. 7 that no positive frictions give)."""
    bad = any(v is not None and math.isfinite(v) and v < 0 for v in (mu_i, mu_w))
    return f"μ_i={mu_i:.3f}, μ_w={mu_w:.2f}" + (" (unphysical: μ < 0)" if bad else "")


def draw_s_vs_lambda(ctx, numbers, plot, lambda_max=None):
    """S index of each run against its Λ, with the model's S(Λ) of the joint fit."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    for g, mw, s in plot.curves:
        tag = f" [{g}]" if g else " [μ_w = 0]"
        if min(ctx.jf.mu_i, mw) < 0:   # a fit no positive frictions give: its S(Λ) is no model
            ax.plot([], [], " ", label=f"model not drawn, joint fit {_frictions(ctx.jf.mu_i, mw)}{tag}")
            continue
        ax.plot(plot.grid, s, "-" if g is not None else ":", color="k", lw=1.2,
                label=f"model {_frictions(ctx.jf.mu_i, mw)}{tag}")
    marks = {None: "s"}
    for r in plot.runs:
        si = r.record["results"]["s_index"]
        g = ctx.jf.groups[ctx.index(r)] if ctx.jf is not None else 0
        ax.errorbar([r.lam], [si["value"]], yerr=[number_or_none(si.get("error")) or 0.0], fmt=marks.get(g, "o"), ms=5, capsize=2, label=r.label)
    ax.axhline(0, color="0.7", lw=0.8)
    ax.set_xlabel(r"$\Lambda = (d\Omega^2/g)^{1/4} R/L$")
    ax.set_ylabel(r"S index $s_c/s_e - 1$")
    ax.set_title(f"{ctx.study.name}: S index against Λ", fontsize=10)
    ax.legend(fontsize=7)
    return _savefig(fig, ctx.root / "s_vs_lambda.png")


def draw_eq1(ctx, numbers, plot):
    """Eq. 1 tested on the measured flow: tan φ against h/L of every run, the pooled
    straight-line fit and, dashed, the line of the joint profile fit."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    for r, t, q in plot.points:
        ax.plot(q, t, "o", ms=3, label=r.label)
    qq = np.linspace(0.0, max(plot.q_max, 1e-9) * 1.05, 50)
    fe = plot.fit
    if fe is not None:
        ax.plot(qq, fe.mu_i + fe.mu_w * qq, "k-", lw=1.3,
                label=f"Eq. 1 fit: μ_i={fe.mu_i:.3f}±{fe.mu_i_error:.3f}, μ_w={fe.mu_w:.2f}±{fe.mu_w_error:.2f}"
                + (" (unphysical: μ < 0)" if fe.unphysical else ""))
    mw, _ = ctx.jf.single_mu_w if ctx.jf is not None else (None, None)
    if mw is not None:
        ax.plot(qq, ctx.jf.mu_i + mw * qq, "k--", lw=1.0,
                label=f"profile joint fit: {_frictions(ctx.jf.mu_i, mw)}")
    ax.set_xlabel("h / L")
    ax.set_ylabel(r"tan $\varphi$")
    ax.set_title(f"{ctx.study.name}: Eq. 1, tan φ = μ_i + μ_w h/L", fontsize=10)
    ax.legend(fontsize=7)
    name = _savefig(fig, ctx.root / "eq1.png")
    numbers["eq1"]["file"] = name
    return name


def draw_stiffness(ctx, numbers, plot, reference=0, error="sem"):
    """Stiffness check: the runs' profiles overlaid with error bars, and per bin the z of
    each run against the reference."""
    plt = _plt()
    ref = plot.reference
    fig, (ax, axz) = plt.subplots(2, 1, figsize=(7, 8), dpi=120, gridspec_kw={"height_ratios": [3, 1.4]})
    for r, e in plot.yerr:
        pr = r.profile
        s = r.point.config["time"]["stiffness"]
        ax.errorbar(pr.x, pr.y, yerr=np.nan_to_num(e), fmt="o" if r is ref else "s", ms=3, mfc="none",
                    lw=0.7, capsize=1.5, label=f"{r.label} (s = {s:g})")
    for r, common, z in plot.z:
        axz.plot(common, z, "o-", ms=3, lw=0.8, label=f"{r.label} vs {ref.label}")
    _circle(ax)
    ax.set_xlim(-1.05, 1.05)
    ax.set_aspect("equal")
    ax.set_ylabel(r"$\tilde y$")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"{ctx.study.name}: profiles at different stiffness (error bars: {error})", fontsize=10)
    for v in (-2, 2):
        axz.axhline(v, color="0.6", ls="--", lw=0.8)
    axz.axhline(0, color="0.6", lw=0.8)
    axz.set_xlim(-1.05, 1.05)
    axz.set_xlabel(r"$\tilde x$")
    axz.set_ylabel("z per bin")
    axz.legend(fontsize=7)
    return _savefig(fig, ctx.root / "stiffness.png")


def draw_groups(ctx, numbers, plot, by="time.stiffness", within=None, reference=None):
    """Groups of realisations against the reference group: the mean profile of each group
    minus the reference's, beside the seed-to-seed differences, and the scalars per run."""
    plt = _plt()
    summaries, table = plot.summaries, plot.table
    ws = sorted({k[0] for k in summaries}, key=lambda v: (v is None, v))
    fig, axes = plt.subplots(2, len(ws), figsize=(6 * len(ws), 7), dpi=120, squeeze=False)
    for col, w in enumerate(ws):
        ax, axs = axes[0][col], axes[1][col]
        groups = {v: g for (ww, v), g in summaries.items() if ww == w}
        ref = table[0]["reference"]
        grid = _common_grid([(m.x, m.y) for g in groups.values() for m in g], 0.8, 161)
        base = np.mean([_on_grid((m.x, m.y), grid) for m in groups.get(ref, [])], axis=0)
        for v, g in groups.items():
            for k, m in enumerate(g):
                ax.plot(grid, _on_grid((m.x, m.y), grid) - base, lw=1.0, color=f"C{list(groups).index(v)}",
                        ls="-" if k == 0 else "--", label=f"{by.split('.')[-1]} = {v}" if k == 0 else None)
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_xlabel(r"$\tilde x$")
        ax.set_ylabel(r"$\tilde y - \langle\tilde y\rangle_{ref}$")
        ax.set_title(f"{within} = {w}" if within else ctx.study.name, fontsize=9)
        ax.legend(fontsize=7)
        names = ["S", "slope_foot", "slope_top", "mean_slope"]
        for i, v in enumerate(groups):
            for k, m in enumerate(groups[v]):
                axs.plot(np.arange(len(names)) + 0.12 * i, [m.scalars[n] for n in names], "o",
                         color=f"C{i}", mfc="none" if k else None, ms=5)
        axs.set_xticks(range(len(names)))
        axs.set_xticklabels(names, fontsize=8)
        axs.set_title("per run (filled: first seed)", fontsize=8)
    fig.tight_layout()
    return _savefig(fig, ctx.root / "groups.png")


# figure name → drawer(ctx, numbers, plot data, **options) → file name in the study folder
DRAWERS = {"side_views": draw_side_views, "paper_panels": draw_paper_panels, "fig4_series": draw_series, "fig5_collapse": draw_collapse,
           "s_vs_lambda": draw_s_vs_lambda, "eq1": draw_eq1, "stiffness": draw_stiffness,
           "groups": draw_groups}
