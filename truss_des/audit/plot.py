"""The audited iteration as a Gantt chart: one lane per HOSV, what it did, where it got stuck.

A picture of what went wrong: bars are the timeline's spans coloured by action, waits and blocked
moves are hatched, the wait each HOSV was in at detection (``since`` → deadlock) is outlined in
red under its lane, and the deadlock moment is a vertical line. The figure is built on a bare
:class:`matplotlib.figure.Figure` (no pyplot), so it needs no display, leaves no global state and
is safe in a worker process; tests inspect the returned figure rather than pixels.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.patches import Patch

from truss_des.audit.model import ACTIONS, Audit
from truss_des.vocabulary import Action

ACTION_COLOURS = {Action.STAY: "#9e9e9e", Action.BRING_BEAM: "#1f77b4", Action.GO_CONNECT: "#2ca02c",
                  Action.GO_BACK: "#ff7f0e"}
HATCH = {"wait": "//", "blocked": "xx"}
LANE = 0.6


def timeline_figure(audit: Audit) -> Figure:
    """The Gantt chart of the audited iteration (lane k is HOSV k, drawn top to bottom)."""
    lanes = len(audit.timeline)
    figure = Figure(figsize=(10, 1.2 + 0.55 * lanes), layout="constrained")
    axes = figure.add_subplot()
    for hosv, spans in enumerate(audit.timeline):
        for span in spans:
            axes.broken_barh([(span.start, max(span.duration, 0.15))], (hosv - LANE / 2, LANE),
                             facecolors=ACTION_COLOURS.get(span.action, "black"), edgecolor="white",
                             hatch=HATCH.get(span.motion), linewidth=0.5)
    for node in audit.graph.nodes:
        if node.since is not None:
            colour = "#d62728" if node.in_cycle else "#8c564b"
            axes.broken_barh([(node.since, audit.verdict.time - node.since)], (node.hosv + LANE / 2, 0.12),
                             facecolors=colour, edgecolor=colour)
    axes.axvline(audit.verdict.time, color="#d62728", linewidth=2)
    axes.annotate(f"deadlock ({audit.verdict.kind}) at step {audit.verdict.time}", (audit.verdict.time, lanes - 0.4),
                  xytext=(-4, 0), textcoords="offset points", ha="right", color="#d62728", fontsize=9)
    axes.set_yticks(range(lanes), [f"HOSV {k}" for k in range(lanes)])
    axes.set_ylim(lanes - 0.4, -0.6)
    axes.set_xlim(0, max(audit.verdict.time, 1) * 1.02)
    axes.set_xlabel("step")
    axes.set_title(f"run {audit.run.id}, iteration {audit.iteration.number}: {audit.verdict.title}", fontsize=10)
    handles = [Patch(facecolor=c, label=ACTIONS[a]) for a, c in ACTION_COLOURS.items()]
    handles += [Patch(facecolor="white", edgecolor="black", hatch=h, label=m) for m, h in HATCH.items()]
    handles.append(Patch(facecolor="#d62728", label="wait at detection (on a cycle)"))
    handles.append(Patch(facecolor="#8c564b", label="wait at detection"))
    figure.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    return figure


def save_timeline(audit: Audit, path: str | Path) -> Figure:
    """Draw and save the chart; the format follows the file's suffix (png, svg, pdf)."""
    figure = timeline_figure(audit)
    figure.savefig(path, dpi=120)
    return figure
