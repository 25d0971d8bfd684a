"""Physical constants used across the package, one home each (SI units)."""

#: vacuum permittivity epsilon_0 [F/m] (CODATA 2018)
EPS0 = 8.8541878128e-12
