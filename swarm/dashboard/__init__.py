"""The live dashboard of a networked run, its headless twin, and the end-of-run table.

Everything here renders plain dicts (a metrics snapshot, a summary) and imports rich but
nothing of Zenoh: the caller receives the messages and hands them over.

    render_dashboard(snapshot, *, now, width)   the dashboard, a pure function (render.py)
    Dashboard(console, clock, interval)         shows it live, paced by a clock (live.py)
    JsonLines(stream, clock, interval)          the same updates as JSON lines (headless.py)
    summary_table(summary, run_dir)             the table printed when a run ends (summary.py)
"""

from swarm.dashboard.headless import JsonLines
from swarm.dashboard.live import Dashboard
from swarm.dashboard.render import render_dashboard
from swarm.dashboard.summary import summary_table

__all__ = ["Dashboard", "JsonLines", "render_dashboard", "summary_table"]
