"""The compact fired-rule trace: how one firing becomes a few small integers, and back in SQL.

A default run fires ~300 000 rules; at 16 columns and ~43 bytes a row the trace was nearly all of a
database. Most of a row is predictable, so it is stored as codes instead (schema revision 0007):

* **Four firings per row** (two in revisions 0007-0010). A row of ``fired_compact`` holds one HOSV's
  firing ``order_i`` and, as far as it has them, its next firings ``order_i + 1`` to ``+ 3``
  (:func:`rows_of_firings`) — a row's fixed costs (its key, its record header, its cell in the b-tree
  page, and above all SQLite's two seeks of the key on every insert) are paid once for four firings.
* **One integer per firing** (:func:`_encode_chunk`, laid out by the ``*_SHIFT`` constants below): the
  local state's four fields (the state index of :func:`truss_des.sim.rules.state_index`), the action, ``performed``, the position, ``rule_id + 1`` (0
  for none), the id of ``delta`` in the run's dictionary, how ``strength_after`` follows from the
  others (:data:`AFTER_KINDS`) and, in the top bits, ``sim_time - (order_i - 1)`` (0 whenever rules
  fire every step). The first firing's code also carries ``hosv`` and ``order_i`` in its low 16 bits,
  which makes it unique in its iteration: the key is ``(run_id, iteration, code1)``.
* **Strengths exactly, as small ids.** Each run has two dictionaries of the distinct doubles it used,
  ``strength_values`` (for ``strength_before``) and ``delta_values``, with ids 0 and 1 standing for 0.0
  and 1.0 (the saturated strengths of ~3/4 of all rows, and the completion reward) without being
  stored. Values are matched by their bits, so every double comes back exactly (-0.0 included).
  ``strength_after`` is stored as one of four kinds: ``before + delta`` (computed by the view with the
  same IEEE addition the simulation did), unchanged, 1.0, or 0.0.
* **Anything else is stored as it was.** A firing a code cannot hold (a field outside its bit range,
  an after-strength of none of the four kinds, e.g. a first clip to a floor above 0) is a row of
  ``fired_rules_wide``, which has today's sixteen columns.

The view ``fired_rules`` (:func:`view_sql`) decodes all of it with ``>>`` and ``&`` and two indexed
dictionary look-ups, one ``UNION ALL`` branch per slot of a row, with today's column names, types and
values, so every query written against the old table runs unchanged; a filter on ``run_id`` and
``iteration`` reaches the key of both tables.

The encoder works on whole columns with numpy (:func:`encode`): a Python loop per firing would cost
several times the insert it feeds (at four firings a row, in pieces of whole iterations, it costs about
two thirds of what the insert does; converting the trace's tuples into arrays is the biggest part). The
decoder is SQL only, so the schema needs nothing but the database to be read.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import chain, repeat

import numpy as np

from truss_des.sim.records import FIRED_FIELDS, STATES, TRACE_FIELDS, expand_states

# -- the layout of a code, low bit first ------------------------------------------------------------
KIND_SHIFT, KIND_BITS = 0, 2
DELTA_SHIFT, DELTA_BITS = 2, 7
RULE_SHIFT, RULE_BITS = 9, 8  # rule_id + 1; 0 = no rule matched
POSITION_SHIFT, POSITION_BITS = 17, 5
PERFORMED_SHIFT = 22
ACTION_SHIFT = 23
CONNECTED_SHIFT, BEAMS_SHIFT, LOCATION_SHIFT, PREVIOUS_SHIFT = 25, 26, 27, 29
GAP_SHIFT = 31  # sim_time - (order_i - 1), signed, the code's top bits
GAP_LIMIT = 1 << 15  # |gap| below this, so that a first code (code << 16) fits a signed 64-bit integer
# the first firing of a row: code << KEY_BITS | hosv << ORDER_BITS | order_i
ORDER_BITS, HOSV_BITS = 10, 6
KEY_BITS = ORDER_BITS + HOSV_BITS

AFTER_SUM, AFTER_SAME, AFTER_ONE, AFTER_ZERO = 0, 1, 2, 3
AFTER_KINDS = {AFTER_SUM: "strength_before + delta", AFTER_SAME: "strength_before", AFTER_ONE: "1.0",
               AFTER_ZERO: "0.0"}

# the values the ids 0 and 1 stand for in both dictionaries (never stored as rows)
FIXED_VALUES = (0.0, 1.0)
_ZERO_BITS, _ONE_BITS = 0, int(np.array(1.0).view(np.int64))

COMPACT_TABLE, WIDE_TABLE = "fired_compact", "fired_rules_wide"
STRENGTHS_TABLE, DELTAS_TABLE = "strength_values", "delta_values"
# firings a row of fired_compact holds at most: four since schema revision 0011 (two in 0007-0010)
FIRINGS_PER_ROW = 4


def compact_columns(per_row: int = FIRINGS_PER_ROW) -> tuple[str, ...]:
    """``fired_compact``'s columns when a row holds up to ``per_row`` firings: the key, then each firing's
    code and strength id (``code1, before1, code2, before2, ...``)."""
    return ("run_id", "iteration", *(f"{name}{k}" for k in range(1, per_row + 1) for name in ("code", "before")))


COMPACT_COLUMNS = compact_columns()
VALUE_COLUMNS = ("run_id", "id", "value")


@dataclass
class Dictionary:
    """One run's distinct doubles of one kind, by their bits: id -> value, and the ids not yet stored."""

    ids: dict[int, int] = field(default_factory=lambda: {_ZERO_BITS: 0, _ONE_BITS: 1})
    new: list[tuple[int, float]] = field(default_factory=list)  # (id, value) added since the last write

    @property
    def size(self) -> int:
        return len(self.ids)

    def add_stored(self, ident: int, value: float) -> None:
        self.ids[int(np.array(value, dtype=np.float64).view(np.int64))] = ident

    def ids_of(self, values: np.ndarray) -> np.ndarray:
        """The id of every value, new values getting the next ids in order of first occurrence.

        A hash table (pandas' ``factorize``, which lists the distinct values in order of first occurrence)
        finds the distinct bits; only those are looked up in the dictionary. Measured against ``np.unique``
        (a sort): the two dictionaries in half the time, a seventh of the encoder. pandas is imported on first
        use: a process that never stores a fired rule does not load it."""
        import pandas  # noqa: PLC0415 - ~0.3 s, once per writing process

        occurrence, distinct = pandas.factorize(values.view(np.int64))
        known = self.ids
        found = np.fromiter(map(known.get, distinct.tolist(), repeat(-1)), dtype=np.int64, count=len(distinct))
        missing = np.flatnonzero(found < 0)  # in order of first occurrence, as factorize lists them
        if len(missing):
            idents = list(range(len(known), len(known) + len(missing)))
            known.update(zip(distinct[missing].tolist(), idents))
            found[missing] = idents
            self.new.extend(zip(idents, distinct[missing].view(np.float64).tolist()))
        return found[occurrence]


@dataclass
class RunValues:
    """The two dictionaries of one run, as the writer holds them between batches."""

    strengths: Dictionary = field(default_factory=Dictionary)
    deltas: Dictionary = field(default_factory=Dictionary)


class CompactRows(Sequence):
    """The ``fired_compact`` rows of one batch, held as one ``(rows, columns)`` int64 array in
    :data:`COMPACT_COLUMNS` order and the number of firings each row holds (``held``; its slots past that
    are NULL); a sequence of row tuples (ints and None) to anyone who reads it.

    Why an array: the writer sends rows to the database as multi-row statements, whose parameters are the
    values of ``k`` rows in one flat list, and :meth:`parts` cuts those straight out of the array (a
    reshape and one ``tolist``). The rows holding fewer firings (about one in fourteen) go in statements of
    their own that name only the columns they fill, so no NULL is ever put into a list or bound."""

    def __init__(self, table: np.ndarray, held: np.ndarray | None = None) -> None:
        self.table = table
        self.per_row = (table.shape[1] - 2) // 2
        self.held = np.full(len(table), self.per_row, dtype=np.int64) if held is None else held

    def __len__(self) -> int:
        return len(self.table)

    def _row(self, index: int) -> tuple:
        values = self.table[index].tolist()
        filled = 2 + 2 * int(self.held[index])
        return tuple(values[:filled]) + (None,) * (len(values) - filled)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self._row(k) for k in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(index)
        return self._row(index)

    def __iter__(self) -> Iterator[tuple]:
        return (self._row(k) for k in range(len(self)))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    def __repr__(self) -> str:
        return f"CompactRows({list(self)!r})"

    def parts(self) -> Iterator[tuple[int, np.ndarray]]:
        """``(columns, rows)`` for each number of firings a row holds, most first: the rows (in key order)
        with only their first ``columns`` columns, the ones they fill."""
        for held in range(self.per_row, 0, -1):
            rows = self.table[self.held == held]
            if len(rows):
                yield 2 + 2 * held, rows[:, :2 + 2 * held]


@dataclass
class Encoded:
    """One batch of fired rules as rows of the compact tables."""

    compact: Sequence[tuple]  # a CompactRows from encode()
    wide: list[tuple]
    strengths: list[tuple]
    deltas: list[tuple]


def _ints(columns: list[tuple], count: int) -> np.ndarray:
    """Columns of Python ints as one int64 array (:func:`_small_ints`, widened)."""
    return _small_ints(columns, count).astype(np.int64, copy=False)


def _small_ints(columns: list[tuple], count: int) -> np.ndarray:
    """Columns of Python ints as one array: uint8 when every value fits a byte, which ``bytes`` converts in
    C about four times faster than ``np.fromiter`` (the encoder combines such fields in one byte before it
    shifts them into place); any other value (None, a negative or larger number) falls back to the general
    conversion into int64, which raises on None."""
    try:
        return np.frombuffer(b"".join(map(bytes, columns)), dtype=np.uint8)
    except (TypeError, ValueError):
        return np.fromiter(chain.from_iterable(columns), dtype=np.int64, count=count)


def _rules(columns: list[tuple], count: int) -> np.ndarray:
    """``rule_id + 1`` as int64, 0 where no rule matched (None)."""
    try:
        return _ints(columns, count) + 1
    except TypeError:  # a None among them
        raw = np.fromiter(chain.from_iterable(columns), dtype=np.float64, count=count)  # None -> nan
        return np.where(np.isnan(raw), 0, np.nan_to_num(raw, nan=-1.0).astype(np.int64) + 1)


def _floats(columns: list[tuple], count: int) -> np.ndarray:
    """Columns of Python floats as one float64 array, bit for bit: each tuple packed as C doubles by a
    ``struct`` made once per length, about a quarter faster than ``np.fromiter`` over the chained values."""
    packed = b"".join([_packer(len(column))(*column) for column in columns])
    return np.frombuffer(packed, dtype=np.float64)


@lru_cache(maxsize=1024)
def _packer(length: int):
    return struct.Struct(f"={length}d").pack


def encode(run_id: int, blocks: list[tuple[int, tuple[tuple, ...]]], values: RunValues,
           per_row: int = FIRINGS_PER_ROW) -> Encoded:
    """The fired rules of some iterations of one run (``(number, columns)`` each) as compact, wide and
    dictionary rows; the columns are the simulation's (:attr:`IterationRecord.trace`, in
    :data:`~truss_des.sim.records.TRACE_FIELDS` order: the state as one index, the writer's case) or
    :class:`FiredRule`'s (the state's four fields, migration 0007 converting stored rows), the same form
    in every iteration of a call; both give the same rows,
    up to ``per_row`` firings a compact row (revision 0007's migration asks for its two).

    New dictionary values are added to ``values`` and returned in ``strengths``/``deltas`` (their rows).

    The iterations are encoded :data:`CHUNK_FIRINGS` firings at a time (whole iterations: a row never
    spans two) and the rows joined at the end: the same rows in the same order as in one piece, since
    the chunks follow each other in trace order and the dictionaries give ids in order of first
    occurrence either way. Both callers (the writer's buffer, migration 0007) give the iterations in
    ascending order; given in another, the rows are the same but each piece is in key order on its own."""
    blocks = [(number, columns) for number, columns in blocks if columns and columns[0]]
    if not blocks:
        return Encoded([], [], [], [])
    widths = {len(columns) for _, columns in blocks}
    if len(widths) > 1 or not widths <= {len(TRACE_FIELDS), len(FIRED_FIELDS)}:
        raise ValueError(f"fired-rule columns: {len(TRACE_FIELDS)} (IterationRecord.trace) or {len(FIRED_FIELDS)} "
                         f"(FiredRule's fields) in every iteration; got {sorted(widths)}")
    tables, held, wide = [], [], []
    for chunk in _chunks(blocks, CHUNK_FIRINGS):
        rows, chunk_wide = _encode_chunk(run_id, chunk, values, per_row)
        tables.append(rows.table)
        held.append(rows.held)
        wide += chunk_wide
    compact = CompactRows(np.concatenate(tables), np.concatenate(held))
    strengths = [(run_id, ident, value) for ident, value in values.strengths.new]
    deltas = [(run_id, ident, value) for ident, value in values.deltas.new]
    values.strengths.new, values.deltas.new = [], []
    return Encoded(compact, wide, strengths, deltas)


# firings encoded together: each of the encoder's whole-column temporaries is then ~128 kB of int64, reused
# from one chunk to the next in the processor's cache, where one piece of a whole run's ~300 000 firings
# makes dozens of 2.4 MB arrays, each mapped and faulted in afresh (measured: about a fifth of the encoder's
# time, and more of its cache misses, in one batch of a whole run)
CHUNK_FIRINGS = 16_384


def _chunks(blocks: list[tuple[int, tuple[tuple, ...]]], size: int) -> Iterator[list[tuple[int, tuple[tuple, ...]]]]:
    """``blocks`` in runs of whole iterations of about ``size`` firings (an iteration larger alone)."""
    chunk, firings = [], 0
    for block in blocks:
        chunk.append(block)
        firings += len(block[1][0])
        if firings >= size:
            yield chunk
            chunk, firings = [], 0
    if chunk:
        yield chunk


# the state's four fields and the action are one byte of a code, from ACTION_SHIFT up: built in one byte first
assert (ACTION_SHIFT + 2 == CONNECTED_SHIFT and CONNECTED_SHIFT + 1 == BEAMS_SHIFT and BEAMS_SHIFT + 1 == LOCATION_SHIFT
        and LOCATION_SHIFT + 2 == PREVIOUS_SHIFT and PREVIOUS_SHIFT + 2 == ACTION_SHIFT + 8)
assert POSITION_SHIFT + POSITION_BITS == PERFORMED_SHIFT and PERFORMED_SHIFT + 1 == ACTION_SHIFT


def _encode_chunk(run_id: int, blocks: list[tuple[int, tuple[tuple, ...]]], values: RunValues,
                  per_row: int) -> tuple[CompactRows, list[tuple]]:
    """:func:`encode` of some whole iterations: their compact rows and the wide rows of what no code holds."""
    sizes = [len(columns[0]) for _, columns in blocks]
    n = sum(sizes)
    width = len(blocks[0][1])
    field_of = [[columns[k] for _, columns in blocks] for k in range(width)]
    hosv, order, time = (_ints(field_of[k], n) for k in range(3))
    # the small fields stay one byte each where they fit one (uint8 from bytes; else int64, and then the
    # range test below rejects them); the state's four fields are made one byte, as in the code
    if width == len(TRACE_FIELDS):  # the simulation's trace (IterationRecord.trace): the state as one index
        state_byte, state_outside = _state_byte_of_index(_small_ints(field_of[3], n))
        rest = field_of[4:]
    else:  # FiredRule's columns (migration 0007 converting stored rows): the four fields as they are
        state_byte, state_outside = _state_byte_of_fields(*(_small_ints(field_of[k], n) for k in range(3, 7)))
        rest = field_of[7:]
    action, performed, position = (_small_ints(rest[k], n) for k in (1, 2, 3))
    rule = _rules(rest[0], n)
    before, delta, after = (_floats(rest[k], n) for k in (4, 5, 6))
    iteration = np.repeat(np.fromiter((number for number, _ in blocks), dtype=np.int64, count=len(blocks)), sizes)

    before_id = values.strengths.ids_of(before)
    delta_id = values.deltas.ids_of(delta)
    after_bits = after.view(np.int64)
    kind = np.full(n, -1, dtype=np.int64)
    # the cheapest kind to decode wins: a constant, then a copy, then the sum
    kind[after_bits == (before + delta).view(np.int64)] = AFTER_SUM
    kind[after_bits == before.view(np.int64)] = AFTER_SAME
    kind[after_bits == _ONE_BITS] = AFTER_ONE
    kind[after_bits == _ZERO_BITS] = AFTER_ZERO
    gap = time - (order - 1)

    # every field in [0, 2**bits): shifted right by its bits it is 0 (a negative one stays negative), so one
    # OR of the shifted fields tests them all at once
    small_outside = (action >> 2) | (performed >> 1) | (position >> POSITION_BITS)
    outside = (rule >> RULE_BITS) | (hosv >> HOSV_BITS) | (order >> ORDER_BITS) | (delta_id >> DELTA_BITS)
    fits = (small_outside == 0) & ~state_outside & (outside == 0) & (kind >= 0) & (np.abs(gap) < GAP_LIMIT)
    state_action = action | state_byte
    where = position | (performed << (PERFORMED_SHIFT - POSITION_SHIFT))
    code = ((gap << GAP_SHIFT) | (state_action.astype(np.int64) << ACTION_SHIFT)
            | (where.astype(np.int64) << POSITION_SHIFT) | (rule << RULE_SHIFT) | (delta_id << DELTA_SHIFT)
            | (kind << KIND_SHIFT))

    compact = rows_of_firings(run_id, iteration, hosv, order, code, before_id, fits, per_row)
    wide: list[tuple] = []
    if not fits.all():
        as_fired = expand_states if width == len(TRACE_FIELDS) else (lambda columns: columns)
        rows = [(run_id, number, *row) for number, columns in blocks for row in zip(*as_fired(columns))]
        wide = [rows[k] for k in np.flatnonzero(~fits).tolist()]
    return compact, wide


def _state_byte_of_fields(previous: np.ndarray, location: np.ndarray, beams: np.ndarray,
                          connected: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The four state fields as their bits of a code's state/action byte (the action's bits left 0), and
    where any of them is outside its bits."""
    outside = ((previous | location) >> 2) | ((beams | connected) >> 1)
    byte = ((connected << (CONNECTED_SHIFT - ACTION_SHIFT)) | (beams << (BEAMS_SHIFT - ACTION_SHIFT))
            | (location << (LOCATION_SHIFT - ACTION_SHIFT)) | (previous << (PREVIOUS_SHIFT - ACTION_SHIFT)))
    return byte, outside != 0


def _state_byte_of_index(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_state_byte_of_fields` of states given by their index in :data:`STATES`: one look-up."""
    known = (state >= 0) & (state < len(STATES))
    index = np.where(known, state, 0)
    return _STATE_BYTES[index], ~known | _STATE_OUTSIDE[index]


_STATE_BYTES, _STATE_OUTSIDE = _state_byte_of_fields(*np.array(STATES, dtype=np.uint8).T)


def rows_of_firings(run_id: int, iteration: np.ndarray, hosv: np.ndarray, order: np.ndarray, code: np.ndarray,
                    before: np.ndarray, fits: np.ndarray, per_row: int = FIRINGS_PER_ROW) -> CompactRows:
    """The ``fired_compact`` rows of firings given in trace order (by iteration, HOSV, ``order_i``), as
    int64 arrays: each firing's code, ``strength_before`` id and whether a code holds it at all (``fits``).

    A row holds up to ``per_row`` consecutive firings of one HOSV in one iteration (``order_i``, ``+ 1``,
    ...): a chain of such firings that all fit is cut into rows of ``per_row``, its last row holding the
    rest (its empty slots 0 in the array, NULL in the database). The first firing's code carries its HOSV
    and ``order_i``, which makes it the row's key. The rows are returned in key order, so inserting them
    appends to the b-tree (the writer inserts the rows holding fewer firings, about one in fourteen, after
    the others: those land between them); measured: about a sixth fewer instructions for SQLite's insert
    than the trace's own order. Every step is a whole-column operation (no Python loop per firing or row)."""
    n = len(code)
    follows = np.zeros(n + per_row, dtype=bool)  # the firing goes on the chain of the one before it; padded,
    follows[1:n] = (fits[1:] & fits[:-1] & (order[1:] == order[:-1] + 1) & (hosv[1:] == hosv[:-1])  # so that
                    & (iteration[1:] == iteration[:-1]))  # a row's slots past the last firing never follow
    index = np.arange(n)
    chain_start = np.maximum.accumulate(np.where(follows[:n], 0, index))  # a firing no code holds: a chain alone
    first = np.flatnonzero(fits & ((index - chain_start) % per_row == 0))  # the firings rows start with
    key = (code[first] << KEY_BITS) | (hosv[first] << ORDER_BITS) | order[first]
    in_key_order = _key_order(iteration[first], key)
    first = first[in_key_order]
    table = np.empty((len(first), 2 + 2 * per_row), dtype=np.int64)
    table[:, 0] = run_id
    table[:, 1] = iteration[first]
    table[:, 2] = key[in_key_order]
    table[:, 3] = before[first]
    held = np.ones(len(first), dtype=np.int64)  # the firings each row holds: first, first + 1, ...
    on = np.ones(len(first), dtype=bool)  # the row holds its firing first + k
    for k in range(1, per_row):
        at = first + k
        on &= follows[at]
        held += on
        table[:, 2 + 2 * k] = code.take(at, mode="clip") * on
        table[:, 3 + 2 * k] = before.take(at, mode="clip") * on
    return CompactRows(table, held)


def _key_order(iteration: np.ndarray, key: np.ndarray) -> np.ndarray:
    """The permutation that sorts rows by ``(iteration, key)``: one sort of a single int64 key where both fit
    in one (always for runs of the paper's world: ``key`` spans far less than 2**63 / iterations), about
    twice as fast as ``np.lexsort`` of the two."""
    if not len(key):
        return np.zeros(0, dtype=np.int64)
    low, span = int(key.min()), int(key.max()) - int(key.min()) + 1
    first_iteration, iterations = int(iteration.min()), int(iteration.max()) - int(iteration.min()) + 1
    if iterations * span < 1 << 63:
        return np.argsort((iteration - first_iteration) * span + (key - low))
    return np.lexsort((key, iteration))


def regroup(rows: Sequence[Sequence[int | None]], from_per_row: int, to_per_row: int) -> CompactRows:
    """``fired_compact`` rows of one run written ``from_per_row`` firings a row, as ``to_per_row`` a row
    (the migrations between layouts): the firings are read back from the codes, never decoded further."""
    if not rows:
        return CompactRows(np.zeros((0, 2 + 2 * to_per_row), dtype=np.int64))
    cells = np.array([[-1 if v is None else v for v in r] for r in rows], dtype=np.int64)
    present = np.array([[v is not None for v in r] for r in rows], dtype=bool)
    key = cells[:, 2]
    parts = []  # (iteration, hosv, order, code, before) of the firings in each slot
    for k in range(from_per_row):
        here = present[:, 2 + 2 * k]
        code = (key >> KEY_BITS) if k == 0 else cells[:, 2 + 2 * k]
        parts.append(np.stack([cells[:, 1], (key >> ORDER_BITS) & ((1 << HOSV_BITS) - 1),
                               (key & ((1 << ORDER_BITS) - 1)) + k, code, cells[:, 3 + 2 * k]])[:, here])
    iteration, hosv, order, code, before = np.concatenate(parts, axis=1)
    trace_order = np.lexsort((order, hosv, iteration))
    iteration, hosv, order, code, before = (a[trace_order] for a in (iteration, hosv, order, code, before))
    return rows_of_firings(int(cells[0, 0]), iteration, hosv, order, code, before,
                           np.ones(len(code), dtype=bool), to_per_row)


# -- decoding, in SQL -----------------------------------------------------------------------------

WIDE_COLUMNS = ("run_id", "iteration", "hosv", "order_i", "sim_time", "previous_action", "location",
                "beams_remain", "connected", "rule_id", "action", "performed", "position", "strength_before",
                "delta", "strength_after")  # today's fired_rules columns, in order


def _bits(code: str, shift: int, bits: int) -> str:
    return f"(({code} >> {shift}) & {(1 << bits) - 1})"


def _value(table: str, ident: str) -> str:
    """The double with id ``ident`` in the run's dictionary ``table`` (ids 0 and 1: 0.0 and 1.0)."""
    return (f"CASE {ident} WHEN 0 THEN CAST(0.0 AS DOUBLE PRECISION) WHEN 1 THEN CAST(1.0 AS DOUBLE PRECISION) "
            f"ELSE (SELECT v.value FROM {table} v WHERE v.run_id = c.run_id AND v.id = {ident}) END")


def _firing(code: str, before: str, order: str) -> str:
    """The select list of one firing whose code is the SQL expression ``code``."""
    strength = _value(STRENGTHS_TABLE, before)
    delta = _value(DELTAS_TABLE, _bits(code, DELTA_SHIFT, DELTA_BITS))
    rule = _bits(code, RULE_SHIFT, RULE_BITS)
    kind = _bits(code, KIND_SHIFT, KIND_BITS)
    return ",\n           ".join([
        "c.run_id", "c.iteration",
        f"CAST({_bits('c.code1', ORDER_BITS, HOSV_BITS)} AS SMALLINT) AS hosv",
        f"CAST({order} AS INTEGER) AS order_i",
        f"CAST({order} - 1 + ({code} >> {GAP_SHIFT}) AS INTEGER) AS sim_time",
        f"CAST({_bits(code, PREVIOUS_SHIFT, 2)} AS SMALLINT) AS previous_action",
        f"CAST({_bits(code, LOCATION_SHIFT, 2)} AS SMALLINT) AS location",
        f"CAST({_bits(code, BEAMS_SHIFT, 1)} AS SMALLINT) AS beams_remain",
        f"CAST({_bits(code, CONNECTED_SHIFT, 1)} AS SMALLINT) AS connected",
        f"CAST(NULLIF({rule}, 0) - 1 AS INTEGER) AS rule_id",
        f"CAST({_bits(code, ACTION_SHIFT, 2)} AS SMALLINT) AS action",
        f"({_bits(code, PERFORMED_SHIFT, 1)} = 1) AS performed",
        f"CAST({_bits(code, POSITION_SHIFT, POSITION_BITS)} AS INTEGER) AS position",
        f"{strength} AS strength_before",
        f"{delta} AS delta",
        f"CASE {kind} WHEN {AFTER_SUM} THEN ({strength}) + ({delta}) WHEN {AFTER_SAME} THEN {strength} "
        f"WHEN {AFTER_ONE} THEN CAST(1.0 AS DOUBLE PRECISION) ELSE CAST(0.0 AS DOUBLE PRECISION) END "
        "AS strength_after",
    ])


def view_sql(per_row: int = FIRINGS_PER_ROW) -> str:
    """The body of the view ``fired_rules``: today's sixteen columns over the compact and the wide table,
    one branch for each of a compact row's ``per_row`` firings."""
    order1 = f"(c.code1 & {(1 << ORDER_BITS) - 1})"
    branches = [f"SELECT {', '.join(WIDE_COLUMNS)} FROM {WIDE_TABLE}",
                f"SELECT {_firing(f'(c.code1 >> {KEY_BITS})', 'c.before1', order1)}\n    FROM {COMPACT_TABLE} c"]
    branches += [f"SELECT {_firing(f'c.code{k}', f'c.before{k}', f'{order1} + {k - 1}')}\n"
                 f"    FROM {COMPACT_TABLE} c WHERE c.code{k} IS NOT NULL" for k in range(2, per_row + 1)]
    return "\nUNION ALL\n".join(branches)
