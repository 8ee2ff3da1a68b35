"""Physical constants (SI)."""

MU_EARTH = 3.986004418e14  # m^3/s^2, Earth's gravitational parameter (WGS 84)
R_EARTH = 6378137.0  # m, equatorial radius (WGS 84)
NAUTICAL_MILE = 1852.0  # m
