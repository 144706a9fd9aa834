"""Multi-hop path planning: seed paths (RRT, evolutionary) and their refinement (NLP, SCP)."""
