"""enclosed-mass: cycle-by-cycle trapped-mass estimation from cylinder pressure.

SI units inside (Pa, K, m, m3, kg, s, rad); crank angle in rad with firing TDC at 0.
"""

__version__ = "0.1.0"
