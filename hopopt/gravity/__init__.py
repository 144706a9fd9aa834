"""Gravity models: exact polyhedral, point mass, and their CasADi forms."""

from .fast import GravityComparison, compare

__all__ = ["GravityComparison", "compare"]
