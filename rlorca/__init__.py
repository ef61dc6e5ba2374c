"""rlorca: reciprocal collision avoidance for kinematic bicycles with RL and ORCA.

The algorithm of Li, Weng, Gupta, Pan, Zhang (arXiv 1910.10887) as pure numpy: no network,
no UI, no torch at import. Start with :func:`rlorca.decision.decide` (one agent) or
:class:`rlorca.simulator.Simulator` (a whole scenario in one process).
"""

from rlorca.dynamics.bicycle import DT, BicycleParams
from rlorca.decision import Decision, DecisionBatch, DecisionParams, Method, decide, decide_batch, decide_crowd
from rlorca.metrics import MetricParams, RunMetrics
from rlorca.orca import Lines, orca_lines
from rlorca.policy import Policy, load_policy
from rlorca.recovery import Recovery, RecoveryParams
from rlorca.safety import Status
from rlorca.scenarios import SCENARIOS, Scenario, make_scenario
from rlorca.simulator import Simulator, TickRecord

__version__ = "0.1.0"

__all__ = [
    "DT", "BicycleParams", "Decision", "DecisionBatch", "DecisionParams", "Method", "decide", "decide_batch",
    "decide_crowd",
    "MetricParams", "RunMetrics", "Lines", "orca_lines", "Policy", "load_policy", "Recovery",
    "RecoveryParams", "Status",
    "SCENARIOS", "Scenario", "make_scenario", "Simulator", "TickRecord",
]
