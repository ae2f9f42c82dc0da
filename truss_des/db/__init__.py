"""The experiment database: schema, migrations, the run store, bulk trace writer, loaders, safe queries.

Nothing in the simulation imports this package. A database is named by one value,
:class:`truss_des.db.database.Database` (``--db`` resolved once), and opened only by its ``connect``:
no module outside this package makes an engine or a connection. Rows are written only here: the runner
hands the simulation's records to :class:`truss_des.db.store.RunStore`, and a sweep's worker files are
copied in by :mod:`truss_des.db.merge`.
"""
