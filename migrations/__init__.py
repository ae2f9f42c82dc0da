"""Alembic migrations of the experiment database, installed as ``truss_des.migrations``.

They ship inside the package (not next to the working directory) so ``truss-des db upgrade`` works
from any installed wheel; :mod:`truss_des.db.migrate` configures alembic in code to find them here.
"""
