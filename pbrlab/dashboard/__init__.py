"""The live dashboard: a web page on loopback that follows a run's historian as the runtime writes it.

``pbrlab dashboard RUN.sqlite`` serves it (:func:`serve_dashboard`): X, y, y_ref, D asked and
applied, q0, the alarms, the last samples with the quality gate's verdicts and the audit log,
updated through server-sent events. It is read-only unless started with writes allowed and a
password; a mode or reference change is then inserted as a request into the historian's file
(:mod:`pbrlab.live.requests`), which the runtime applies and writes to its audit log. The page's
scripts, styles and its charting library (uPlot, MIT) ship in ``static/``: nothing is fetched
from elsewhere.
"""

from .app import create_app
from .auth import PASSWORD_ENV, hash_password, read_password, verify_password
from .server import RunningDashboard, serve_dashboard, start_dashboard

__all__ = ["PASSWORD_ENV", "RunningDashboard", "create_app", "hash_password", "read_password", "serve_dashboard",
           "start_dashboard", "verify_password"]
