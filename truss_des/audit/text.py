"""Rich renderings of an audit and of a run's deadlock list, for the terminal.

Text output is for a person reading one deadlock, so it compresses: consecutive firings of the
same rule in the same state are one row (``×36``), the timeline shows each HOSV's last few spans,
and only states with a real choice (more than one matching rule) appear under "choices". The JSON
form keeps everything.
"""

from __future__ import annotations

from collections.abc import Iterator
from itertools import groupby

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from truss_des.audit.explain import hosv_ids
from truss_des.audit.model import ACTIONS, KIND_TITLES, LOCATIONS, Audit, DeadlockList, Firing
from truss_des.vocabulary import DEADLOCK_KINDS

SHOWN_CYCLES = 5
WHERE = {"travel": "moving", "blocked": "blocked", "wait": "waiting", "stay": "staying"}


def render_audit(audit: Audit, last_spans: int = 6) -> RenderableType:
    parts: list[RenderableType] = [_header(audit), _verdict(audit), _graph(audit), _timeline(audit, last_spans),
                                   _fired(audit)]
    choices = _choices(audit)
    if choices is not None:
        parts.append(choices)
    parts += [Text(f"note: {note}", style="yellow") for note in audit.notes]
    return Group(*parts)


def _header(audit: Audit) -> Text:
    run, it = audit.run, audit.iteration
    return Text.assemble(
        (f"run {run.id}", "bold"), f" (method {run.method}, {run.hosv} HOSVs, seed {run.seed}, {run.firing}, "
        f"deadlock period {run.deadlock_period}) — ", (f"iteration {it.number}", "bold"),
        f": deadlock at step {audit.verdict.time}, detected by HOSV {audit.verdict.detected_by}; "
        f"beams placed {it.beams_placed}, vertices connected {it.vertices_connected}, rules fired {it.fired_count}")


def _verdict(audit: Audit) -> Panel:
    v = audit.verdict
    body = Text()
    for note in v.faults:  # faults first: a failed HOSV is the cause the kind below does not name
        body.append(f"fault: {note.sentence}\n", style="bold magenta")
    body.append(v.reason)
    if v.subkind is not None:
        body.append(f"\nsub-kind {v.subkind}" + ("" if v.subkind_recorded else " (derived from the stored waits)"),
                    style="bold")
        if v.subkind_text:
            body.append(f": {v.subkind_text}")
    if not v.consistent:
        body.append("\nwarning: re-classifying the stored waits gives another kind than the stored one",
                    style="bold yellow")
    return Panel(body, title=Text(f"verdict: {v.title}", style="bold"), title_align="left", border_style="red")


def _graph(audit: Audit) -> RenderableType:
    table = Table(title="wait-for graph at detection", title_justify="left", title_style="bold")
    for name in ("HOSV", "at", "holds", "task", "waits for", "since", "held by"):
        table.add_column(name, justify="right" if name in ("HOSV", "since") else "left")
    on_cycle = {(e.waiter, e.holder) for e in audit.graph.edges if e.in_cycle}
    for node in audit.graph.nodes:
        holds = "—" if node.holding is None else ("a beam (taking it back)" if node.holding < 0 else f"beam {node.holding}")
        waits = f"{node.waiting_for} ({node.target})" if node.waiting_for else "—"
        since = "—" if node.since is None else f"{node.since} ({node.waited} steps)"
        held = Text()
        if node.waiting_for and not node.blocked_by:
            held.append("nobody", style="yellow")
        for k, holder in enumerate(node.blocked_by):
            held.append(", " if k else "")
            held.append(f"HOSV {holder}", style="bold red" if (node.hosv, holder) in on_cycle else "")
        table.add_row(Text(str(node.hosv), style="bold red" if node.in_cycle else ""), node.place, holds,
                      node.task or "—", waits, since, held)
    if audit.graph.cycles:
        listed = audit.graph.cycles[:SHOWN_CYCLES]
        cycles = Text("cycles: ", style="bold red")
        cycles.append(", ".join(" → ".join(f"HOSV {h}" for h in (*c, c[0])) for c in listed), style="red")
        more = len(audit.graph.cycles) - len(listed)
        if more or audit.graph.cycles_truncated:
            members = sorted({h for c in audit.graph.cycles for h in c})
            count = f"{more}+" if audit.graph.cycles_truncated else str(more)
            cycles.append(f" and {count} more, through {hosv_ids(members)} (all in --format json)", style="red")
    else:
        cycles = Text("no cycle: every wait points at nobody or at an HOSV that is not waiting for it in turn",
                      style="dim")
    return Group(table, cycles)


def _timeline(audit: Audit, last: int) -> Table:
    table = Table(title=f"timeline: each HOSV's last {last} spans before the deadlock", title_justify="left",
                  title_style="bold")
    for name in ("HOSV", "steps", "duration", "action", "location", "doing"):
        table.add_column(name, justify="right" if name in ("HOSV", "duration") else "left")
    for hosv, spans in enumerate(audit.timeline):
        for k, span in enumerate(spans[-last:]):
            cells = f"cell {span.from_position}" + (f" → {span.to_position}" if span.to_position != span.from_position
                                                    else "")
            style = "red" if span.motion in ("wait", "blocked") else ""
            table.add_row(str(hosv) if k == 0 else "", f"{span.start}–{span.end}", str(span.duration),
                          ACTIONS[span.action], LOCATIONS.get(span.location, str(span.location)),
                          Text(f"{WHERE[span.motion]}, {cells}", style=style),
                          end_section=k == len(spans[-last:]) - 1)
    return table


def _runs(firings: tuple[Firing, ...]) -> Iterator[list[Firing]]:
    for _, group in groupby(firings, key=lambda f: (f.hosv, f.rule_id, f.state, f.action, f.performed)):
        yield list(group)


def _p(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def _fired(audit: Audit) -> Table:
    table = Table(title="fired rules in order (i = order; repeated firings of one rule in one state merged)",
                  title_justify="left", title_style="bold")
    for name in ("HOSV", "i", "steps", "state", "rule", "action", "strength", "Σ delta", "P(rule | state)"):
        table.add_column(name, justify="left" if name in ("state", "action", "strength", "P(rule | state)") else "right")
    previous = None
    for run in _runs(audit.firings):
        first, last = run[0], run[-1]
        times = f"{first.time}" if first.time == last.time else f"{first.time}–{last.time}"
        orders = f"{first.order}" if len(run) == 1 else f"{first.order}–{last.order} ×{len(run)}"
        action = ACTIONS[first.action] + ("" if first.performed else " (could not: stayed)")
        delta = sum(f.delta for f in run)
        strength = f"{first.strength_before:.3f} → {last.strength_after:.3f}"
        p = Text(f"{_p(first.p_before)} → {_p(first.p_after)}")
        if first.p_before is not None and first.p_after is not None and abs(first.p_after - first.p_before) > 1e-9:
            p.stylize("green" if first.p_after > first.p_before else "red")
        rule = "none matched" if first.rule_id is None else str(first.rule_id)
        table.add_row(str(first.hosv) if first.hosv != previous else "", orders, times, first.state, rule, action,
                      strength, Text(f"{delta:+.3f}", style="red" if delta < 0 else "green" if delta > 0 else ""), p,
                      end_section=False)
        previous = first.hosv
    return table


def _choices(audit: Audit) -> Table | None:
    real = [c for c in audit.choices if c.is_choice]
    if not real:
        return None
    chooser = "epsilon-greedy choice (Q values)" if audit.run.learner == "q-learning" else "roulette"
    table = Table(title=f"choices: what this iteration's update does to the next iteration's {chooser}",
                  title_justify="left", title_style="bold")
    for name in ("HOSV", "state", "rule", "condition → action", "fired", "strength", "P before → after"):
        table.add_column(name, justify="right" if name in ("HOSV", "rule", "fired") else "left")
    for choice in real:
        for k, c in enumerate(choice.candidates):
            change = c.p_after - c.p_before
            p = Text(f"{c.p_before:.2f} → {c.p_after:.2f}",
                     style="green" if change > 1e-9 else "red" if change < -1e-9 else "")
            table.add_row(str(choice.hosv) if k == 0 else "", choice.state if k == 0 else "", str(c.rule_id),
                          f"{c.condition} → {ACTIONS[c.action]}", str(c.fired),
                          f"{c.strength_before:.3f} → {c.strength_after:.3f}", p,
                          end_section=k == len(choice.candidates) - 1)
    return table


def render_list(listing: DeadlockList) -> RenderableType:
    run = listing.run
    outcomes = ", ".join(f"{count} {outcome.replace('_', ' ')}" for outcome, count in sorted(listing.outcomes.items()))
    header = Text.assemble((f"run {run.id}", "bold"), f" (method {run.method}, {run.hosv} HOSVs, seed {run.seed}, "
                           f"status {run.status}): {run.iterations} iterations — {outcomes or 'none stored'}")
    total = sum(listing.distribution.values())
    kinds = Table(title="deadlocks by kind (whole run)", title_justify="left", title_style="bold")
    for name in ("kind", "count", "share"):
        kinds.add_column(name, justify="left" if name == "kind" else "right")
    for kind in DEADLOCK_KINDS:
        count = listing.distribution.get(kind, 0)
        kinds.add_row(KIND_TITLES[kind], str(count), f"{count / total:.0%}" if total else "—")
    shown = f" of kind {listing.kind_filter}" if listing.kind_filter else ""
    rows = Table(title=f"{len(listing.deadlocks)} deadlocks{shown}", title_justify="left", title_style="bold")
    for name in ("iteration", "step", "kind", "sub-kind", "detected by", "HOSVs waiting", "reason"):
        rows.add_column(name, justify="right" if name in ("iteration", "step", "detected by") else "left")
    for d in listing.deadlocks:
        rows.add_row(str(d.iteration), str(d.time), d.kind, d.subkind or "—", str(d.detected_by),
                     hosv_ids(d.involved), d.reason)
    hint = Text(f"audit one with: truss-des audit --run {run.id} --iteration N (or --last)", style="dim")
    notes = [Text(f"note: {note}", style="yellow") for note in listing.notes]
    return Group(header, kinds, rows if listing.deadlocks else Text(f"no deadlocks{shown} in this run"), hint, *notes)
