"""Gravity models: exact polyhedral, point mass, and their CasADi forms."""
