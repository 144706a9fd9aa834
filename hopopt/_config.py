"""Physical constants, defaults and tolerances in one place (SI units)."""

from __future__ import annotations

#: Newtonian constant of gravitation [m^3 kg^-1 s^-2] (CODATA 2018).
G = 6.67430e-11

#: Long-double direct sum beyond this many circumscribing radii (cancellation
#: in the edge and facet sums grows as distance^2).
GRAVITY_LONG_DOUBLE_FACTOR = 20.0
#: Exterior multipole (mass, dipole, quadrupole) beyond this many radii; its
#: truncation error there is below (1/1000)^3 relative.
GRAVITY_MULTIPOLE_FACTOR = 1.0e3

#: A mesh is suspected to be in km when its largest extent is below this [m]
#: although units="m" was given (real small bodies are metres to tens of km).
KM_SUSPECT_EXTENT = 100.0
