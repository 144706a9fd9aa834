"""Multi-hop path planning: seed paths (RRT, evolutionary) and their refinement (NLP, SCP)."""

from .plan import PlanResult, plan_path

__all__ = ["PlanResult", "plan_path"]
