"""Plotly figures as plain data: ``{"data": [...traces], "layout": {...}}`` for ``Plotly.newPlot``.

Figures are built here, in Python, from the same values the command line prints (the report's
:func:`~truss_des.report.figures.curves` and summary table, the audit's JSON), so the server tests
can count traces and read values without a browser, and the page's script only hands each
specification to Plotly. Nothing here formats HTML: names from the database go into trace names
and hover texts, which Plotly sets as text. NaN (pandas' missing value) becomes ``None`` (JSON null,
a gap in a line), so the specification is strict JSON.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from truss_des.report.figures import COLORS, CROSS_COLOR
from truss_des.vocabulary import ACTION_LABELS, DEADLOCK_KINDS, KIND_TITLES, METHODS, Outcome

ACTION_COLOURS = {0: "#9e9e9e", 1: "#1f77b4", 2: "#2ca02c", 3: "#ff7f0e"}  # as truss_des.audit.plot
KIND_COLOURS = {"a": "#8172b3", "b": "#937860", "c": "#c44e52", "other": "#64b5cd"}
PATTERNS = {"wait": "/", "blocked": "x"}
CURVE_WINDOW = 25  # the report's default moving-average window (truss-des report --curve-window)
BASE_LAYOUT = {"margin": {"l": 60, "r": 20, "t": 40, "b": 50}, "hovermode": "closest",
               "legend": {"orientation": "h", "y": -0.2}, "paper_bgcolor": "white", "plot_bgcolor": "#fafafa"}


def clean(value: Any) -> Any:
    """The value with NaN and infinities as None and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and (math.isnan(value) or math.isinf(value)):
        return None
    return value


def _figure(data: list[dict[str, Any]], layout: Mapping[str, Any], *, from_pandas: bool = False) -> dict[str, Any]:
    """A figure; values that come from pandas (NaN, numpy numbers) are cleaned, the others are plain already."""
    figure = {"data": data, "layout": {**BASE_LAYOUT, **layout}}
    return clean(figure) if from_pandas else figure


# -- one run ---------------------------------------------------------------------------------------

def moving_curves(iterations: Sequence[tuple], window: int = CURVE_WINDOW) -> tuple[list, list, list]:
    """(iteration numbers, steps moving average, deadlock-rate moving average) of one run: the report's
    :func:`~truss_des.report.figures.curves` for a single run (a trailing window of ``window`` iterations,
    steps averaged over the completed iterations in it, None where it has none), in plain Python, because
    building pandas frames costs more than the whole page (tests/test_ui_queries.py checks they agree)."""
    numbers: list[int] = []
    steps_ma: list[float | None] = []
    rate_ma: list[float] = []
    done: list[float | None] = []
    deadlocked: list[float] = []
    steps_sum = rate_sum = 0.0
    steps_count = 0
    for k, (number, outcome, steps, *_) in enumerate(iterations):  # running sums over the trailing window
        numbers.append(int(number))
        done.append(float(steps) if outcome == Outcome.COMPLETE.value else None)
        deadlocked.append(1.0 if outcome == Outcome.DEADLOCK.value else 0.0)
        if done[k] is not None:
            steps_sum, steps_count = steps_sum + done[k], steps_count + 1
        rate_sum += deadlocked[k]
        if k >= window:
            leaving = done[k - window]
            if leaving is not None:
                steps_sum, steps_count = steps_sum - leaving, steps_count - 1
            rate_sum -= deadlocked[k - window]
        steps_ma.append(steps_sum / steps_count if steps_count else None)
        rate_ma.append(rate_sum / min(k + 1, window))
    return numbers, steps_ma, rate_ma


def learning_curve(run: Mapping[str, Any], iterations: Sequence[tuple], window: int = CURVE_WINDOW) -> dict:
    """Steps of the completed iterations (dots and their moving average) and the deadlock rate (moving
    average, right axis), per iteration: the report's learning curve for this one run."""
    del run  # one run's curve depends on its iterations only
    numbers, steps_ma, rate_ma = moving_curves(iterations, window)
    done = [(int(row[0]), int(row[2])) for row in iterations if row[1] == Outcome.COMPLETE.value]
    traces = [
        {"type": "scatter", "mode": "markers", "name": "steps (completed iteration)",
         "x": [n for n, _ in done], "y": [v for _, v in done], "marker": {"size": 4, "color": "#4c72b0"}},
        {"type": "scatter", "mode": "lines", "name": f"steps, moving average of {window}",
         "x": numbers, "y": steps_ma, "line": {"color": "#1b3f7a"}},
        {"type": "scatter", "mode": "lines", "name": f"deadlock rate, moving average of {window}", "yaxis": "y2",
         "x": numbers, "y": rate_ma, "line": {"color": "#c44e52"}},
    ]
    layout = {"title": {"text": "Learning curve"}, "xaxis": {"title": {"text": "iteration"}},
              "yaxis": {"title": {"text": "steps"}, "rangemode": "tozero"},
              "yaxis2": {"title": {"text": "deadlock rate"}, "overlaying": "y", "side": "right",
                         "range": [-0.02, 1.02]}, "height": 380,
              "margin": {"l": 60, "r": 60, "t": 40, "b": 50}, "legend": {"orientation": "h", "y": -0.25}}
    return _figure(traces, layout)


def bin_width(iterations: int, bins: int = 50) -> int:
    return max(1, math.ceil(iterations / bins))


def deadlock_kinds(iterations: Sequence[tuple]) -> dict:
    """How many iterations of each bin ended in each kind of deadlock (Fig. 7), stacked."""
    width = bin_width(len(iterations))
    counts: dict[str, dict[int, int]] = {kind: {} for kind in DEADLOCK_KINDS}
    for number, outcome, _steps, kind, *_ in iterations:
        if outcome == Outcome.DEADLOCK.value and kind in counts:
            start = (int(number) - 1) // width * width + 1
            counts[kind][start] = counts[kind].get(start, 0) + 1
    starts = sorted({(int(row[0]) - 1) // width * width + 1 for row in iterations})
    traces = [{"type": "bar", "name": KIND_TITLES.get(kind, kind),
               "x": starts, "y": [counts[kind].get(s, 0) for s in starts], "width": width * 0.9,
               "offset": 0, "marker": {"color": KIND_COLOURS[kind]}}
              for kind in DEADLOCK_KINDS if counts[kind]]
    label = "iteration" if width == 1 else f"iteration (bins of {width})"
    layout = {"title": {"text": "Deadlock kinds over time"}, "barmode": "stack", "height": 340,
              "legend": {"orientation": "h", "y": -0.3},
              "xaxis": {"title": {"text": label}}, "yaxis": {"title": {"text": "deadlocked iterations"}}}
    return _figure(traces, layout)


def rule_label(rule: Mapping[str, Any]) -> str:
    return f"rule {rule['rule_id']}: {rule['condition']} → {ACTION_LABELS.get(int(rule['action']), rule['action'])}"


MAX_POINTS = 300  # points per line of the strengths chart; a longer run is drawn at every k-th iteration


def sampled(count: int, most: int = MAX_POINTS) -> list[int]:
    """Iterations 1..count, or every k-th of them (the first and the last always) when there are more than ``most``."""
    step = max(1, math.ceil(count / most))
    chosen = list(range(1, count + 1, step))
    if chosen and chosen[-1] != count:
        chosen.append(count)
    return chosen


def strengths(series: Mapping[int, Sequence[float | None]], labels: Mapping[int, str]) -> dict:
    """Strength (mean over the HOSVs) of each rule learning chooses between, at the start of each iteration
    (every k-th iteration past :data:`MAX_POINTS` of them)."""
    count = max((len(v) for v in series.values()), default=0)
    xs = sampled(count)
    traces = [{"type": "scatter", "mode": "lines", "name": labels.get(rule_id, f"rule {rule_id}"),
               "x": xs, "y": [values[x - 1] for x in xs]} for rule_id, values in series.items()]
    every = "" if len(xs) == count else f" (every {xs[1] - xs[0]}th)"
    layout = {"title": {"text": f"Strength of the rules HOSVs choose between (mean over HOSVs), at the start of "
                                f"each iteration{every}"}, "height": 460,
              "legend": {"orientation": "v", "x": 1.02, "y": 1, "font": {"size": 10}},
              "margin": {"l": 60, "r": 20, "t": 40, "b": 50},
              "xaxis": {"title": {"text": "iteration"}}, "yaxis": {"title": {"text": "strength"},
                                                                   "range": [-0.02, 1.02]}}
    return _figure(traces, layout)


# -- one iteration (from the audit's JSON) ---------------------------------------------------------

def gantt(audit: Mapping[str, Any]) -> dict:
    """The audit's timeline: one bar trace per HOSV (a lane), a bar per span coloured by action, waits and
    blocked moves patterned, the deadlock moment a red line, each HOSV's wait at detection a red strip."""
    verdict = audit["verdict"]
    traces = []
    for lane in audit["timeline"]:
        spans = lane["spans"]
        name = f"HOSV {lane['hosv']}"
        traces.append({
            "type": "bar", "orientation": "h", "name": name, "showlegend": False,
            "y": [name] * len(spans), "base": [s["start"] for s in spans],
            "x": [max(s["duration"], 0.15) for s in spans],
            "marker": {"color": [ACTION_COLOURS.get(s["action"], "black") for s in spans],
                       "pattern": {"shape": [PATTERNS.get(s["motion"], "") for s in spans]},
                       "line": {"color": "white", "width": 0.5}},
            "hovertext": [f"{name}: {ACTION_LABELS.get(s['action'], s['action'])} ({s['motion']}), steps "
                          f"{s['start']}–{s['end']}, {s['firings']} firings (orders {s['first_order']}–"
                          f"{s['last_order']})" for s in spans],
            "hoverinfo": "text",
        })
    shapes = [{"type": "line", "x0": verdict["time"], "x1": verdict["time"], "y0": 0, "y1": 1, "yref": "paper",
               "line": {"color": "#d62728", "width": 2}}]
    for node in audit["wait_for"]["nodes"]:
        if node["since"] is not None:
            shapes.append({"type": "rect", "x0": node["since"], "x1": verdict["time"],
                           "y0": node["hosv"] + 0.32, "y1": node["hosv"] + 0.42, "yref": "y",
                           "fillcolor": "#d62728" if node["in_cycle"] else "#8c564b", "line": {"width": 0}})
    lanes = [f"HOSV {lane['hosv']}" for lane in audit["timeline"]]
    layout = {"title": {"text": f"Timeline: deadlock ({verdict['kind']}) at step {verdict['time']}"},
              "barmode": "overlay", "height": 120 + 45 * len(lanes), "shapes": shapes,
              "xaxis": {"title": {"text": "step"}, "range": [0, max(verdict["time"], 1) * 1.02]},
              "yaxis": {"categoryorder": "array", "categoryarray": lanes, "autorange": "reversed",
                        "type": "category"}}
    return _figure(traces, layout)


def wait_graph(audit: Mapping[str, Any]) -> dict:
    """The wait-for graph at detection: HOSVs on a circle, an arrow from each waiter to each holder
    (red when on a cycle), hover giving where each HOSV was and what it waited for."""
    nodes = audit["wait_for"]["nodes"]
    count = max(len(nodes), 1)
    place = {n["hosv"]: (math.cos(2 * math.pi * i / count + math.pi / 2), math.sin(2 * math.pi * i / count + math.pi / 2))
             for i, n in enumerate(nodes)}
    node_trace = {
        "type": "scatter", "mode": "markers+text", "name": "HOSVs", "showlegend": False,
        "x": [place[n["hosv"]][0] for n in nodes], "y": [place[n["hosv"]][1] for n in nodes],
        "text": [f"HOSV {n['hosv']}" for n in nodes], "textposition": "top center",
        "marker": {"size": 26, "color": ["#d62728" if n["in_cycle"] else ("#ff7f0e" if n["waiting_for"] else "#9e9e9e")
                                          for n in nodes]},
        "hovertext": [f"HOSV {n['hosv']} at {n['place']}" + (f", holding beam {n['holding']}" if n["holding"] is not None
                                                             else "")
                      + (f", waiting for {n['waiting_for']} {n['target'] or ''} since step {n['since']}"
                         if n["waiting_for"] else ", not waiting") for n in nodes],
        "hoverinfo": "text",
    }
    arrows = []
    for edge in audit["wait_for"]["edges"]:
        (x0, y0), (x1, y1) = place[edge["waiter"]], place[edge["holder"]]
        arrows.append({"x": x1, "y": y1, "ax": x0, "ay": y0, "xref": "x", "yref": "y", "axref": "x", "ayref": "y",
                       "showarrow": True, "arrowhead": 3, "arrowwidth": 2, "standoff": 14, "startstandoff": 14,
                       "arrowcolor": "#d62728" if edge["in_cycle"] else "#555555", "text": ""})
    hidden = {"visible": False, "range": [-1.5, 1.5]}
    layout = {"title": {"text": "Wait-for graph at detection"}, "height": 360, "annotations": arrows,
              "xaxis": hidden, "yaxis": {**hidden, "scaleanchor": "x"}, "plot_bgcolor": "white"}
    return _figure([node_trace], layout)


# -- a sweep ---------------------------------------------------------------------------------------

def fig9(table: pd.DataFrame) -> dict:
    """The paper's Fig. 9 from the report's summary table: (i) steps after learning and (ii) iterations
    until learning per team size, one bar per method (mean ± std over converged runs), a cross where
    no run converged."""
    sizes = sorted(int(h) for h in table["hosv"].unique())
    methods = [m for m in METHODS if m in set(table["method"])]
    traces: list[dict[str, Any]] = []
    for axis, (mean, std) in enumerate((("steps_mean", "steps_std"), ("iterations_mean", "iterations_std"))):
        suffix = "" if axis == 0 else "2"
        crosses_x, crosses_text = [], []
        for method in methods:
            part = table[table["method"] == method].set_index("hosv")
            ys, errors, hover = [], [], []
            for hosv in sizes:
                row = part.loc[hosv] if hosv in part.index else None
                converged = 0 if row is None else int(row["converged"])
                ys.append(None if row is None or converged == 0 else row[mean])
                errors.append(None if row is None or converged == 0 else row[std])
                hover.append("" if row is None else f"({method}), {hosv} HOSVs: {converged}/{int(row['runs'])} "
                             f"runs converged")
                if row is not None and converged == 0:
                    crosses_x.append([str(hosv), f"({method})"])
                    crosses_text.append(f"({method}), {hosv} HOSVs: no run converged")
            traces.append({"type": "bar", "name": f"({method})", "legendgroup": method, "showlegend": axis == 0,
                           "x": [str(h) for h in sizes], "y": ys, "hovertext": hover,
                           "error_y": {"type": "data", "array": errors, "visible": True},
                           "marker": {"color": COLORS[method]}, "xaxis": f"x{suffix}", "yaxis": f"y{suffix}"})
        if crosses_x:
            traces.append({"type": "scatter", "mode": "markers", "name": "no run converged",
                           "showlegend": axis == 0, "legendgroup": "cross", "xaxis": f"x{suffix}",
                           "yaxis": f"y{suffix}", "x": [c[0] for c in crosses_x], "y": [0] * len(crosses_x),
                           "hovertext": crosses_text, "hoverinfo": "text",
                           "marker": {"symbol": "x", "size": 12, "color": CROSS_COLOR}})
    layout = {"title": {"text": "Fig. 9: (i) steps after learning, (ii) iterations until learning"},
              "barmode": "group", "height": 620, "grid": {"rows": 2, "columns": 1, "pattern": "independent"},
              "xaxis": {"title": {"text": "number of HOSVs"}, "type": "category"},
              "xaxis2": {"title": {"text": "number of HOSVs"}, "type": "category"},
              "yaxis": {"title": {"text": "(i) steps after learning"}, "rangemode": "tozero"},
              "yaxis2": {"title": {"text": "(ii) iterations until learning"}, "rangemode": "tozero"}}
    return _figure(traces, layout, from_pandas=True)


def compare_curves(runs: Sequence[Mapping[str, Any]], iterations: Sequence[tuple],
                   window: int = CURVE_WINDOW) -> dict:
    """Steps of completed iterations (moving average) of several runs on one axis."""
    by_run: dict[int, list[tuple]] = {}
    for run_id, number, outcome, steps in iterations:
        by_run.setdefault(int(run_id), []).append((number, outcome, steps, None))
    traces = []
    for run in runs:
        spec = learning_curve(run, by_run.get(int(run["id"]), []), window)
        line = spec["data"][1]
        traces.append({**line, "name": f"run {run['id']} ({run['method']}, {run['hosv']} HOSVs, seed {run['seed']})",
                       "line": {}})
    layout = {"title": {"text": f"Steps of completed iterations, moving average of {window}"}, "height": 380,
              "xaxis": {"title": {"text": "iteration"}}, "yaxis": {"title": {"text": "steps"}, "rangemode": "tozero"}}
    return _figure(traces, layout)
