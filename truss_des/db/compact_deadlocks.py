"""The compact deadlock records: a deadlock and every HOSV's wait in one row of small integers, and back in SQL.

A run stored at trace level ``iterations`` keeps every deadlock with a snapshot of every HOSV (where it
was, what it held, what it waited for, for whom) and a sentence of evidence. As readable text, one row per
HOSV, these were nearly all of such a database (the paper preset: 59.6 of its 69.7 MB, ~0.4 MB a run;
``deadlock_waits`` ~84 bytes per HOSV and deadlock with its index, ``deadlocks`` ~270 bytes, mostly the
sentence). Most of it repeats within a run, so from schema revision 0010 a deadlock is stored as one row
of ``deadlock_snapshots`` (~160 bytes with its share of the texts):

* **One integer per HOSV** (:func:`wait_code`), in columns ``w0`` .. ``w9`` (the HOSV is the column):
  position, location, the beam held, what it waits for, since when, its fault, and the four text fields
  (place, task, target, blocked_by) as ids in the run's dictionary ``deadlock_texts``.
* **The sentence as clauses.** ``reason`` is split at ``"; "`` (so the join gives it back exactly) and
  each clause stored once per run in ``deadlock_texts``; ``r0`` .. ``r9`` are the clauses' ids. Clauses
  repeat far more than whole sentences ("HOSV 2 waits for beams (beams 5) since step 9").
* **Fixed vocabularies as codes**: kind, sub-kind, ``waiting_for`` and fault by their position in
  the lists frozen here (revision 0010's, which are :mod:`truss_des.vocabulary`'s).
* **Anything else is stored as it was.** A deadlock a row cannot hold (more than ten HOSVs or clauses, a
  value outside a code's bit range, a word outside a vocabulary) goes whole into ``deadlocks_wide`` and
  ``deadlock_waits_wide``, which have today's columns.

The views ``deadlocks`` and ``deadlock_waits`` (:func:`deadlocks_view_sql`, :func:`waits_view_sql`)
decode it with ``>>``, ``&``, ``CASE`` and indexed dictionary look-ups, with the columns, names and values
of the tables of revisions 0001-0009, on SQLite and PostgreSQL alike, so every query, ``audit`` and the
report read them unchanged.

A dictionary id is ``local * TAGS + tag``: each text field (and the clauses) counts its own local ids
from 1 in a run, so a field's id fits its few bits in a code, and 0 stands for NULL.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

SNAPSHOTS_TABLE = "deadlock_snapshots"
TEXTS_TABLE = "deadlock_texts"
WIDE_HEADS_TABLE = "deadlocks_wide"
WIDE_WAITS_TABLE = "deadlock_waits_wide"

# today's columns of the views (and of the wide tables), in order
HEAD_COLUMNS = ("run_id", "iteration", "time", "kind", "detected_by", "reason", "subkind")
WAIT_COLUMNS = ("run_id", "iteration", "hosv", "position", "location", "place", "holding", "task",
                "waiting_for", "target", "since", "blocked_by", "fault")

WAIT_FIELDS = len(WAIT_COLUMNS) - 3  # a wait's own fields: all but run_id, iteration and hosv
SLOTS = 10  # HOSVs a row holds (w0 .. w9): the paper's teams are 5 to 10
CLAUSES = 10  # reason clauses a row holds (r0 .. r9): at most one per HOSV, plus a tail
WAIT_SLOTS = tuple(f"w{k}" for k in range(SLOTS))
CLAUSE_SLOTS = tuple(f"r{k}" for k in range(CLAUSES))
SNAPSHOT_COLUMNS = ("run_id", "iteration", "time", "kind", "detected_by", "subkind", *WAIT_SLOTS, *CLAUSE_SLOTS)
TEXT_COLUMNS = ("run_id", "id", "value")

# The fixed vocabularies, frozen as revision 0010's views decode them (the views' CASE lists are in the
# database, not in this code): a word not listed here is stored wide, never as a code the views would not
# know. tests/test_db_compact_deadlocks.py checks they are truss_des.vocabulary's; when that changes, a new
# migration recreates the views with the new lists.
KINDS = ("a", "b", "c", "other")  # code = position
SUBKINDS = ("all_hold", "all_connect", "jam", "waiting_bay", "idle_bay", "b_one_holder", "late_arrival",
            "no_beam_coming", "no_connector", "unexplained")  # code = position + 1; 0 = NULL
WAITING_FOR = ("connection", "beams", "passage")  # code = position + 1; 0 = NULL
FAULTS = ("stop", "leave", "slow", "sensor")  # code = position + 1; 0 = healthy (NULL)

# dictionary tags: which field a text of deadlock_texts belongs to
PLACE, TASK, TARGET, BLOCKED_BY, CLAUSE = range(5)
TAGS = 8

# -- the layout of a wait code, low bit first (62 bits: a code is a non-negative signed 64-bit integer) --
LOCATION_SHIFT, LOCATION_BITS = 0, 2
WAITING_SHIFT, WAITING_BITS = 2, 2
FAULT_SHIFT, FAULT_BITS = 4, 3
POSITION_SHIFT, POSITION_BITS = 7, 7
HOLDING_SHIFT, HOLDING_BITS = 14, 7  # holding + 2: 0 = none, 1 = a beam taken back (-1)
SINCE_SHIFT, SINCE_BITS = 21, 14  # since + 1: 0 = not waiting
PLACE_SHIFT, PLACE_BITS = 35, 6
TASK_SHIFT, TASK_BITS = 41, 6
TARGET_SHIFT, TARGET_BITS = 47, 7
BLOCKED_SHIFT, BLOCKED_BITS = 54, 8
TEXT_FIELDS = ((PLACE, PLACE_SHIFT, PLACE_BITS), (TASK, TASK_SHIFT, TASK_BITS),
               (TARGET, TARGET_SHIFT, TARGET_BITS), (BLOCKED_BY, BLOCKED_SHIFT, BLOCKED_BITS))
assert BLOCKED_SHIFT + BLOCKED_BITS <= 63
assert len(WAITING_FOR) < 1 << WAITING_BITS and len(FAULTS) < 1 << FAULT_BITS
CLAUSE_LIMIT = 1 << 24  # local clause ids of a run (a column each, no packing)
# the lengths the columns of revisions 0001-0009 allowed (VARCHAR(n)); a longer text is stored wide, where the
# database judges it as it always did (the views cast to these types, and PostgreSQL's cast would truncate)
TEXT_LENGTHS = {PLACE: 64, TASK: 64, BLOCKED_BY: 400}
SEPARATOR = "; "


class DoesNotFit(Exception):
    """A deadlock no compact row can hold exactly: it is stored in the wide tables."""


@dataclass
class RunTexts:
    """One run's dictionary: (tag, text) -> local id, and the next local id of each tag."""

    ids: dict[tuple[int, str], int] = field(default_factory=dict)
    next_local: list[int] = field(default_factory=lambda: [1] * TAGS)
    # a wait's fields (all but run, iteration and HOSV) -> its code, for waits of committed rows: four in five
    # waits of a run repeat one seen before, and a look-up is far cheaper than encoding. Only a wait whose
    # numbers are ints is looked up (_cacheable): 1.0 == 1 == True, but only an int comes back as it was; a
    # code is only ever made for such a wait, and its texts are str, which equal nothing but a str
    codes: dict[tuple, int] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.ids)

    def add_stored(self, ident: int, text: str) -> None:
        local, tag = divmod(ident, TAGS)
        self.ids[(tag, text)] = local
        self.next_local[tag] = max(self.next_local[tag], local + 1)


@dataclass
class Encoded:
    """A batch's deadlocks as rows: compact rows, new dictionary rows, and the wide rows of the rest."""

    snapshots: list[tuple] = field(default_factory=list)
    texts: list[tuple] = field(default_factory=list)
    wide_heads: list[tuple] = field(default_factory=list)
    wide_waits: list[tuple] = field(default_factory=list)


class _Pending:
    """The dictionary ids one deadlock needs, assigned tentatively: committed only if the whole row fits."""

    def __init__(self, texts: RunTexts) -> None:
        self.texts = texts
        self.new: dict[tuple[int, str], int] = {}
        self.next_local = list(texts.next_local)
        self.codes: dict[tuple, int] = {}

    def local(self, tag: int, text: str | None, limit: int) -> int:
        if text is None:
            return 0
        if not isinstance(text, str) or len(text) > TEXT_LENGTHS.get(tag, len(text)):
            raise DoesNotFit
        key = (tag, text)
        local = self.texts.ids.get(key) or self.new.get(key)
        if local is None:
            local = self.next_local[tag]
            self.next_local[tag] += 1
            self.new[key] = local
        if local >= limit:
            raise DoesNotFit
        return local

    def commit(self, run_id: int, out: list[tuple]) -> None:
        for (tag, text), local in self.new.items():
            self.texts.ids[(tag, text)] = local
            out.append((run_id, local * TAGS + tag, text))
        self.texts.next_local = self.next_local
        self.texts.codes.update(self.codes)


def _code(values: Sequence, value, offset: int = 1) -> int:
    """``value``'s code in a vocabulary: its position + ``offset``; None is 0 (when ``offset`` is 1)."""
    if value is None and offset == 1:
        return 0
    try:
        return values.index(value) + offset
    except ValueError:
        raise DoesNotFit from None


def _small(value, offset: int, bits: int, nullable: bool) -> int:
    """``value + offset`` in ``bits`` bits (None as 0 when ``nullable``)."""
    if value is None:
        if nullable:
            return 0
        raise DoesNotFit
    if type(value) is not int:  # a bool or a float would not come back as it was
        raise DoesNotFit
    stored = value + offset
    if not 0 <= stored < (1 << bits) or (nullable and stored == 0):
        raise DoesNotFit
    return stored


def _cacheable(fields: tuple) -> bool:
    """The wait's numbers (position, location, holding, since) are ints or, where allowed, None: then an
    equal wait is the same wait, and its code may be looked up (see :attr:`RunTexts.codes`)."""
    holding, since = fields[3], fields[7]
    return (type(fields[0]) is int and type(fields[1]) is int and (holding is None or type(holding) is int)
            and (since is None or type(since) is int))


def wait_code(wait: Sequence, pending: _Pending) -> int:
    """The code of one ``deadlock_waits`` row (``WAIT_COLUMNS`` order); raises :class:`DoesNotFit`."""
    fields = tuple(wait[3:])
    known = pending.texts.codes.get(fields) if len(fields) == WAIT_FIELDS and _cacheable(fields) else None
    if known is not None:
        return known
    position, location, place, holding, task, waiting_for, target, since, blocked_by, fault = fields
    if place is None:
        raise DoesNotFit
    code = (_small(location, 0, LOCATION_BITS, False) << LOCATION_SHIFT
            | _code(WAITING_FOR, waiting_for) << WAITING_SHIFT
            | _code(FAULTS, fault) << FAULT_SHIFT
            | _small(position, 0, POSITION_BITS, False) << POSITION_SHIFT
            | _small(holding, 2, HOLDING_BITS, True) << HOLDING_SHIFT
            | _small(since, 1, SINCE_BITS, True) << SINCE_SHIFT)
    for (tag, shift, bits), text in zip(TEXT_FIELDS, (place, task, target, blocked_by)):
        code |= pending.local(tag, text, 1 << bits) << shift
    pending.codes[fields] = code  # its numbers are ints: _small refused anything else
    return code


def snapshot_row(head: Sequence, waits: Sequence[Sequence], pending: _Pending) -> tuple:
    """The ``deadlock_snapshots`` row of one deadlock (``HEAD_COLUMNS`` order) and its waits (by HOSV)."""
    _, _, time, kind, detected_by, reason, subkind = head  # run_id, iteration: the row's key, by _row
    if (len(waits) > SLOTS or [w[2] for w in waits] != list(range(len(waits))) or not isinstance(reason, str)
            or any(type(v) is not int for v in (time, detected_by))):
        raise DoesNotFit
    clauses = reason.split(SEPARATOR)
    if len(clauses) > CLAUSES:
        raise DoesNotFit
    codes = [wait_code(w, pending) for w in waits]
    locals_ = [pending.local(CLAUSE, c, CLAUSE_LIMIT) for c in clauses]
    return _row(head, _code(KINDS, kind, offset=0), _code(SUBKINDS, subkind), codes, locals_)


def _row(head: Sequence, kind: int, subkind: int, codes: list[int], locals_: list[int]) -> tuple:
    """A ``deadlock_snapshots`` row (``SNAPSHOT_COLUMNS`` order): the head's key, time and detector, the
    vocabulary codes, the waits' codes and the clauses' ids, unused slots NULL."""
    return (head[0], head[1], head[2], kind, head[4], subkind,
            *codes, *_NONES[SLOTS - len(codes)], *locals_, *_NONES[CLAUSES - len(locals_)])


_NONES = tuple((None,) * k for k in range(max(SLOTS, CLAUSES) + 1))  # the padding of a row's unused slots


def known_row(head: Sequence, waits: Sequence[Sequence], texts: RunTexts) -> tuple | None:
    """:func:`snapshot_row` for a deadlock made only of what the run has stored before: every wait's code
    and every clause already in ``texts`` (so nothing new to assign or commit); None for any other, which
    :func:`snapshot_row` then encodes or refuses. Most deadlocks of a run are such (four waits in five
    repeat one seen before, and the clauses repeat more), and a few look-ups cost far less than encoding."""
    _, _, time, kind, detected_by, reason, subkind = head  # run_id, iteration: the row's key, by _row
    if len(waits) > SLOTS or type(time) is not int or type(detected_by) is not int or type(reason) is not str:
        return None
    known_codes, known_ids = texts.codes, texts.ids
    codes = []
    try:
        for hosv, wait in enumerate(waits):
            fields = tuple(wait[3:])
            cacheable = wait[2] == hosv and len(fields) == WAIT_FIELDS and _cacheable(fields)
            code = known_codes.get(fields) if cacheable else None
            if code is None:
                return None
            codes.append(code)
    except TypeError:  # an unhashable field: snapshot_row refuses (or raises) as it always did
        return None
    clauses = reason.split(SEPARATOR)
    if len(clauses) > CLAUSES:
        return None
    locals_ = []
    for clause in clauses:
        local = known_ids.get((CLAUSE, clause))
        if local is None or local >= CLAUSE_LIMIT:
            return None
        locals_.append(local)
    try:
        return _row(head, _code(KINDS, kind, offset=0), _code(SUBKINDS, subkind), codes, locals_)
    except DoesNotFit:  # a word of no vocabulary
        return None


def encode(heads: Iterable[Sequence], waits: Iterable[Sequence], texts_of) -> Encoded:
    """Deadlock rows and their wait rows (today's columns; in any order) as compact rows.

    ``texts_of(run_id)`` gives the run's :class:`RunTexts` as stored; it is asked once per run and then
    updated here, so the caller must store ``texts`` with the rows."""
    by_deadlock: dict[tuple[int, int], list[Sequence]] = {}
    for wait in waits:
        by_deadlock.setdefault((wait[0], wait[1]), []).append(wait)
    dictionaries: dict[int, RunTexts] = {}
    out = Encoded()
    for head in heads:
        run_id = head[0]
        own = by_deadlock.pop((run_id, head[1]), [])
        own.sort(key=_hosv)
        texts = dictionaries.get(run_id)
        if texts is None:
            texts = dictionaries[run_id] = texts_of(run_id)
        row = known_row(head, own, texts)
        if row is None:
            pending = _Pending(texts)
            try:
                row = snapshot_row(head, own, pending)
            except DoesNotFit:
                out.wide_heads.append(tuple(head))
                out.wide_waits.extend(tuple(w) for w in own)
                continue
            pending.commit(run_id, out.texts)
        out.snapshots.append(row)
    if by_deadlock:  # a wait whose deadlock is not in this batch: the caller's rows are inconsistent
        raise ValueError(f"waits without their deadlock: {sorted(by_deadlock)[:3]}")
    return out


def _hosv(wait: Sequence) -> int:
    return wait[2]


# -- decoding, in SQL -----------------------------------------------------------------------------

def _bits(code: str, shift: int, bits: int) -> str:
    return f"(({code} >> {shift}) & {(1 << bits) - 1})"


def _join(alias: str, local: str, tag: int) -> str:
    """The run's text with local id ``local`` of ``tag`` as ``<alias>.value`` (NULL for local id 0, never stored)."""
    return (f"LEFT JOIN {TEXTS_TABLE} {alias} ON {alias}.run_id = s.run_id "
            f"AND {alias}.id = {local} * {TAGS} + {tag}")


def _case(code: str, values: Sequence[str], offset: int, cast: str) -> str:
    whens = " ".join(f"WHEN {i + offset} THEN '{v}'" for i, v in enumerate(values))
    return f"CAST(CASE {code} {whens} END AS {cast})"


def _wait(slot: int) -> str:
    """The SELECT of the HOSV in column ``w<slot>``."""
    code = f"s.{WAIT_SLOTS[slot]}"
    joins = [_join(f"t{tag}", _bits(code, shift, bits), tag) for tag, shift, bits in TEXT_FIELDS]
    columns = ",\n           ".join([
        "s.run_id", "s.iteration", f"CAST({slot} AS SMALLINT) AS hosv",
        f"CAST({_bits(code, POSITION_SHIFT, POSITION_BITS)} AS INTEGER) AS position",
        f"CAST({_bits(code, LOCATION_SHIFT, LOCATION_BITS)} AS SMALLINT) AS location",
        f"CAST(t{PLACE}.value AS VARCHAR(64)) AS place",
        f"CAST(NULLIF({_bits(code, HOLDING_SHIFT, HOLDING_BITS)}, 0) - 2 AS INTEGER) AS holding",
        f"CAST(t{TASK}.value AS VARCHAR(64)) AS task",
        f"{_case(_bits(code, WAITING_SHIFT, WAITING_BITS), WAITING_FOR, 1, 'VARCHAR(32)')} AS waiting_for",
        f"t{TARGET}.value AS target",
        f"CAST(NULLIF({_bits(code, SINCE_SHIFT, SINCE_BITS)}, 0) - 1 AS INTEGER) AS since",
        f"CAST(t{BLOCKED_BY}.value AS VARCHAR(400)) AS blocked_by",
        f"{_case(_bits(code, FAULT_SHIFT, FAULT_BITS), FAULTS, 1, 'VARCHAR(16)')} AS fault",
    ])
    return (f"SELECT {columns}\n    FROM {SNAPSHOTS_TABLE} s\n    " + "\n    ".join(joins)
            + f"\n    WHERE {code} IS NOT NULL")


def waits_view_sql() -> str:
    """The body of the view ``deadlock_waits``: today's thirteen columns over the snapshots and the wide table."""
    parts = [f"SELECT {', '.join(WAIT_COLUMNS)} FROM {WIDE_WAITS_TABLE}"] + [_wait(k) for k in range(SLOTS)]
    return "\nUNION ALL\n".join(parts)


def deadlocks_view_sql() -> str:
    """The body of the view ``deadlocks``: today's seven columns over the snapshots and the wide table."""
    joins = [_join(f"c{k}", f"s.{r}", CLAUSE) for k, r in enumerate(CLAUSE_SLOTS)]
    reason = " || ".join(["c0.value"] + [f"COALESCE('{SEPARATOR}' || c{k}.value, '')" for k in range(1, CLAUSES)])
    columns = ",\n           ".join([
        "s.run_id", "s.iteration", "s.time",
        f"{_case('s.kind', KINDS, 0, 'VARCHAR(8)')} AS kind",
        "s.detected_by",
        f"CAST({reason} AS TEXT) AS reason",
        f"{_case('s.subkind', SUBKINDS, 1, 'VARCHAR(16)')} AS subkind",
    ])
    return (f"SELECT {', '.join(HEAD_COLUMNS)} FROM {WIDE_HEADS_TABLE}\n"
            f"UNION ALL\nSELECT {columns}\n    FROM {SNAPSHOTS_TABLE} s\n    " + "\n    ".join(joins))
