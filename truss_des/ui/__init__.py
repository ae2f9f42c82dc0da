"""``truss-des ui``: a read-only web dashboard over an experiment database.

Researchers look before they read: this serves the runs table (filtered, sorted and paged in SQL),
one run's learning curve, an iteration's audit, a sweep's Fig. 9 and claims, and a SQL box, on the
loopback interface. Everything it shows comes from the library's own code: the audit
(:mod:`truss_des.audit`), the report's summary, claims and curves (:mod:`truss_des.report`) and the
query guard (:mod:`truss_des.db.query`); this package only reads rows and lays them out.

It is read-only by construction: every connection comes from :func:`truss_des.db.database.reading` (the database
opened read-only, at this version's schema) and no route accepts anything but GET. Modules:
:mod:`~truss_des.ui.queries` (the SQL the pages need), :mod:`~truss_des.ui.charts` (Plotly figure
specifications as plain data), :mod:`~truss_des.ui.routes` (one function per page),
:mod:`~truss_des.ui.app` (the Starlette application and the server). The web stack is the optional
extra ``pip install 'truss-des[ui]'``; nothing here is imported by the rest of the package.
"""

from truss_des.ui.app import create_app, serve

__all__ = ["create_app", "serve"]
