"""Fig. 9 and the learning curves, drawn from the summary table and the stored iterations.

Figures are built as :class:`matplotlib.figure.Figure` objects (no pyplot, no global figure state)
so tests can inspect panels, axes, labels and legend directly. Saving is deterministic: the SVG
hash salt is fixed, the date is left out of the metadata, and every input is sorted before it is
drawn, so the same database always gives byte-identical files.

Fig. 9 (section 4.2): panel (i) steps after learning and panel (ii) iterations until learning, per
number of HOSVs, one bar per method (a)-(e). A bar is the mean over the converged runs, the error
bar their sample standard deviation, the dots the runs themselves; ``k/n`` above a bar says only k of
n runs converged; a cross on the axis marks a method with no converged run at that team size (the
paper's "could not get out of their deadlock situations").

The baselines study (:mod:`truss_des.report.baselines`) draws the same figure with two more bars per team
size, :data:`BASELINES` (untrained play and Q-learning), and the optimum of each team size, when one is
stored, as a line across its group on panel (i). A table of methods (a)-(e) only draws exactly as before.
"""

from __future__ import annotations

import textwrap

from collections.abc import Iterable
from pathlib import Path

import matplotlib
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from truss_des.vocabulary import METHODS, Outcome

COLORS = {"a": "#8172b3", "b": "#937860", "c": "#4c72b0", "d": "#dd8452", "e": "#55a868",
          "untrained": "#a5a5a5", "q-learning": "#da8bc3"}
# the bars of the baselines study beside methods (a)-(e), in this order, with their legend labels
BASELINES = ("untrained", "q-learning")
LABELS = {**{m: f"({m})" for m in METHODS}, "untrained": "untrained play", "q-learning": "Q-learning"}
OPTIMUM_COLOR = "#111111"
CROSS_TEXT = {"untrained": "u", "q-learning": "Q"}  # the letter under a cross
CROSS_COLOR = "#c0392b"
RC = {"svg.hashsalt": "truss-des", "svg.fonttype": "path", "font.size": 9, "axes.titlesize": 10,
      "figure.dpi": 100, "savefig.dpi": 150}
METADATA = {"svg": {"Date": None}, "png": {"Software": None}}
STEPS_LABEL = "steps after learning"
ITERATIONS_LABEL = "iterations until learning"
HOSV_LABEL = "number of HOSVs"
CROSS_LABEL = "no run converged (where the paper draws its cross)"
RUNS_LABEL = "one run (bar: mean ± std over converged runs; k/n: runs converged)"


def _methods(table: pd.DataFrame) -> list[str]:
    present = set(table["method"])
    return [m for m in (*METHODS, *BASELINES) if m in present]


def _bar_panel(ax, table: pd.DataFrame, runs: pd.DataFrame | None, mean: str, std: str, per_run: str,
               label: str) -> None:
    methods = _methods(table)
    sizes = sorted(int(h) for h in table["hosv"].unique())
    width = 0.8 / max(len(methods), 1)
    cross_at = ax.get_xaxis_transform()  # x in data, y in axes fraction
    for j, method in enumerate(methods):
        offset = (j - (len(methods) - 1) / 2) * width
        for k, hosv in enumerate(sizes):
            found = table[(table["method"] == method) & (table["hosv"] == hosv)]
            if found.empty:
                continue
            row = found.iloc[0]
            x = k + offset
            if int(row.converged) == 0:
                ax.plot([x], [0.04], marker="x", markersize=8, mew=2.2, color=CROSS_COLOR, transform=cross_at,
                        linestyle="none", gid=f"cross-{method}-{hosv}")
                ax.text(x, 0.075, CROSS_TEXT.get(method, method), transform=cross_at, ha="center", va="bottom",
                        fontsize=6, color=COLORS[method])
                continue
            err = None if pd.isna(row[std]) else [row[std]]
            ax.bar([x], [row[mean]], width=width * 0.92, color=COLORS[method], yerr=err, capsize=2,
                   error_kw={"elinewidth": 0.8, "ecolor": "#333333"}, gid=f"bar-{method}-{hosv}")
            top = float(row[mean]) + (0.0 if err is None else float(row[std]))
            if runs is not None:
                values = runs[(runs["method"] == method) & (runs["hosv"] == hosv) & runs["converged"].astype(bool)]
                ys = sorted(float(v) for v in values[per_run])
                ax.plot([x] * len(ys), ys, marker="o", markersize=2.2, color="#222222", linestyle="none",
                        alpha=0.7)
                top = max([top, *ys])
            if int(row.converged) < int(row.runs):
                ax.annotate(f"{int(row.converged)}/{int(row.runs)}", (x, top), xytext=(0, 2),
                            textcoords="offset points", ha="center", va="bottom", fontsize=6)
    ax.set_xticks(range(len(sizes)), [str(s) for s in sizes])
    ax.set_xlim(-0.6, len(sizes) - 0.4)
    ax.set_ylim(bottom=0)
    ax.set_ylabel(label)
    ax.set_xlabel(HOSV_LABEL)
    ax.grid(axis="y", linewidth=0.4, alpha=0.5)


def fig9(table: pd.DataFrame, runs: pd.DataFrame | None = None, title: str | None = None,
         optimum: pd.DataFrame | None = None) -> Figure:
    """The paper's Fig. 9 from a summary table (and, for the per-run dots, the runs).

    ``optimum``: rows ``hosv, steps, kind`` (``exact``: the fewest steps with global information; ``lower`` or
    ``upper``: a bound on it), drawn on panel (i) as a line across each team size's bars."""
    with matplotlib.rc_context(RC):
        return _fig9(table, runs, title, optimum)


OPTIMUM_STYLES = {"exact": ("solid", "optimum, global information"),
                  "lower": ("dashed", "proven lower bound on the optimum"),
                  "upper": ("dotted", "best schedule found (upper bound on the optimum)")}


def _optimum_lines(ax, table: pd.DataFrame, optimum: pd.DataFrame) -> list[Line2D]:
    """The optimum of each team size as a line across its group of bars (``kind``: exact, lower or upper bound)."""
    sizes = sorted(int(h) for h in table["hosv"].unique())
    kinds = []
    for row in optimum.itertuples(index=False):
        if int(row.hosv) not in sizes:
            continue
        k = sizes.index(int(row.hosv))
        style, _ = OPTIMUM_STYLES[row.kind]
        if row.kind not in kinds:
            kinds.append(row.kind)
        ax.hlines(float(row.steps), k - 0.45, k + 0.45, colors=OPTIMUM_COLOR, linewidth=1.4, linestyles=style,
                  gid=f"optimum-{row.kind}-{int(row.hosv)}", zorder=3)
    return [Line2D([], [], color=OPTIMUM_COLOR, linewidth=1.4, linestyle=OPTIMUM_STYLES[kind][0],
                   label=OPTIMUM_STYLES[kind][1]) for kind in OPTIMUM_STYLES if kind in kinds]


def _fig9(table: pd.DataFrame, runs: pd.DataFrame | None, title: str | None,
          optimum: pd.DataFrame | None = None) -> Figure:
    fig = Figure(figsize=(8.0, 7.0), layout="constrained")
    ax_steps, ax_iters = fig.subplots(2, 1)
    _bar_panel(ax_steps, table, runs, "steps_mean", "steps_std", "learned_steps", STEPS_LABEL)
    _bar_panel(ax_iters, table, runs, "iterations_mean", "iterations_std", "convergence_iteration",
               ITERATIONS_LABEL)
    budget = int(table["budget"].max()) if len(table) else None
    if budget:
        ax_iters.axhline(budget, color="#555555", linestyle="--", linewidth=0.8)
        ax_iters.set_ylim(0, budget * 1.08)
    ax_steps.set_title("(i) Solution: steps after learning")
    ax_iters.set_title("(ii) Computational cost: iterations until learning")
    optimum_marks = [] if optimum is None or optimum.empty else _optimum_lines(ax_steps, table, optimum)
    low, high = ax_steps.get_ylim()
    ax_steps.set_ylim(0, max(high, 1.0) * 1.18)  # room for the method legend above the bars
    shown = _methods(table)
    methods = [Patch(facecolor=COLORS[m], label=LABELS[m]) for m in shown]
    baselines = any(m in BASELINES for m in shown)
    ax_steps.legend(handles=methods, loc="upper center", ncol=len(methods) or 1, frameon=False,
                    title="method (Fig. 3) and baselines" if baselines else "method (Fig. 3)", title_fontsize=8)
    marks = [*optimum_marks, Line2D([], [], marker="x", color=CROSS_COLOR, mew=2.2, linestyle="none", label=CROSS_LABEL),
             Line2D([], [], marker="o", markersize=2.2, color="#222222", linestyle="none", label=RUNS_LABEL)]
    if budget:
        marks.append(Line2D([], [], color="#555555", linestyle="--", linewidth=0.8,
                            label=f"iteration budget ({budget})"))
    fig.legend(handles=marks, loc="outside lower center", ncol=2, frameon=False, fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def curves(runs: pd.DataFrame, iterations: pd.DataFrame, window: int = 25) -> pd.DataFrame:
    """Per method x HOSVs x iteration: mean steps of completed iterations and deadlock rate, over the
    runs still learning at that iteration, then a trailing moving average over ``window`` iterations.

    Runs stop when they converge, so late iterations would average ever fewer runs: a curve is cut
    at the first iteration at which fewer than half of its runs are still learning."""
    keyed = iterations.merge(runs[["id", "method", "hosv"]], left_on="run_id", right_on="id", how="inner")
    keyed = keyed.assign(deadlock=(keyed["outcome"] == Outcome.DEADLOCK.value).astype(float),
                         done_steps=keyed["steps"].where(keyed["outcome"] == Outcome.COMPLETE.value))
    grouped = keyed.groupby(["method", "hosv", "number"], sort=True).agg(
        steps=("done_steps", "mean"), deadlock_rate=("deadlock", "mean"), runs=("run_id", "nunique"))
    grouped = grouped.reset_index()
    sizes = runs.groupby(["method", "hosv"])["id"].nunique()
    parts = []
    for key, part in grouped.groupby(["method", "hosv"], sort=True):
        part = part.sort_values("number")
        part = part[2 * part["runs"] >= sizes[key]]  # at least half of the runs still learning
        parts.append(part.assign(
            steps_ma=part["steps"].rolling(window, min_periods=1).mean(),
            deadlock_rate_ma=part["deadlock_rate"].rolling(window, min_periods=1).mean()))
    columns = ["method", "hosv", "number", "runs", "steps", "deadlock_rate", "steps_ma", "deadlock_rate_ma"]
    return pd.concat(parts, ignore_index=True)[columns] if parts else pd.DataFrame(columns=columns)


def learning_curves(data: pd.DataFrame, window: int = 25) -> Figure:
    """Steps (top row) and deadlock rate (bottom row) per iteration, one column per team size, one line
    per method, from :func:`curves`."""
    with matplotlib.rc_context(RC):
        return _learning_curves(data, window)


def _learning_curves(data: pd.DataFrame, window: int) -> Figure:
    sizes = sorted(int(h) for h in data["hosv"].unique()) or [0]
    width = max(2.6 * len(sizes) + 0.6, 4.8)  # one team size still leaves room for the labels and the title
    fig = Figure(figsize=(width, 5.4), layout="constrained")
    axes = fig.subplots(2, len(sizes), sharex=True, sharey="row", squeeze=False)
    methods = [m for m in (*METHODS, *BASELINES) if m in set(data["method"])]
    for k, hosv in enumerate(sizes):
        top, bottom = axes[0][k], axes[1][k]
        for method in methods:
            part = data[(data["method"] == method) & (data["hosv"] == hosv)]
            top.plot(part["number"], part["steps_ma"], color=COLORS[method], linewidth=0.9, label=LABELS[method])
            bottom.plot(part["number"], part["deadlock_rate_ma"], color=COLORS[method], linewidth=0.9)
        top.set_title(f"{hosv} HOSVs")
        bottom.set_xlabel("iteration")
        bottom.set_ylim(-0.02, 1.02)
        for ax in (top, bottom):
            ax.grid(linewidth=0.4, alpha=0.5)
    axes[0][0].set_ylabel(f"steps (completed iterations,\nmoving average of {window})")
    axes[1][0].set_ylabel(f"deadlock rate\n(moving average of {window})")
    handles = [Line2D([], [], color=COLORS[m], label=LABELS[m]) for m in methods]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(methods) or 1, frameon=False)
    title = ("Learning curves: mean over the runs still learning at each iteration "
             "(drawn while at least half of them are)")
    # wrapped to the figure's width (about 9 characters of the title's size per inch), never cut off
    fig.suptitle("\n".join(textwrap.wrap(title, width=int(9 * width))))
    return fig


def save(fig: Figure, stem: Path, formats: Iterable[str] = ("png", "svg")) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg`` byte-for-byte reproducibly; return the paths."""
    written = []
    with matplotlib.rc_context(RC):
        for fmt in formats:
            path = stem.with_suffix(f".{fmt}")
            fig.savefig(path, format=fmt, metadata=METADATA.get(fmt))
            written.append(path)
    return written
