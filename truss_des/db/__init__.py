"""The experiment database: schema, migrations, the run store, bulk trace writer, loaders, safe queries.

Nothing in the simulation imports this package; the runner hands the simulation's records to
:class:`truss_des.db.store.RunStore`, which is the only way rows get written.
"""
