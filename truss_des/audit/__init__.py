"""``truss-des audit``: why an iteration deadlocked, explained from the experiment database alone.

:func:`audit_iteration` builds an :class:`~truss_des.audit.model.Audit` (verdict, wait-for graph,
timeline, fired rules and their effect on the next iteration's choices); :func:`list_deadlocks`
lists a run's deadlocks; :mod:`truss_des.audit.plot` draws the iteration as a Gantt chart. The JSON
shape of both results is documented in ``docs/audit.md``.
"""

from truss_des.audit.explain import audit_iteration, audit_last, list_deadlocks
from truss_des.audit.model import Audit, AuditError, DeadlockList

__all__ = ["Audit", "AuditError", "DeadlockList", "audit_iteration", "audit_last", "list_deadlocks"]
