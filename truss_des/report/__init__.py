"""Reports on stored sweeps: the summary table, the paper's claims checked, Fig. 9 and learning curves.

``summary`` reads the database and builds one row per method x HOSVs; ``claims`` turns that table
into verdicts; ``figures`` draws Fig. 9 and the learning curves; ``report`` writes everything into a
directory (``truss-des report``); ``sensitivity`` collects the claims over alternative configurations.
"""

from truss_des.report.claims import VERDICTS, ClaimResult, evaluate
from truss_des.report.report import FILES, Report, write_report
from truss_des.report.summary import ReportError, load_selection, post_hoc_convergence, summarize

__all__ = ["VERDICTS", "ClaimResult", "evaluate", "FILES", "Report", "write_report", "ReportError",
           "load_selection", "post_hoc_convergence", "summarize"]
