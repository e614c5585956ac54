"""The physical laws: crank-slider geometry, gas properties, wall heat transfer, Wiebe combustion,
valve flow and the crank-angle conventions.

Laws only: nothing here imports the models, the estimators or anything above them.
"""
