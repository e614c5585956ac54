"""Calibrations of an engine description: the reduced wall-loss constants k1, k0 against Woschni
(:mod:`.wall_loss`), the description against bench reference masses (:mod:`.reference`, with the
bench reference itself in :mod:`.bench_reference`) and TDC from motored data (:mod:`.tdc`).
"""
